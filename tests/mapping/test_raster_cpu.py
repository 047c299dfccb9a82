"""The cpu backend (numba kernels) against the torch reference: images, depth, alpha and the
gradients of every parameter on random scenes with awkward Gaussians."""

from __future__ import annotations

import math

import pytest
import torch

from rgs_edge.mapping.gaussians import Gaussians, random_gaussians
from rgs_edge.mapping.camera import Camera, RasterSettings
from rgs_edge.mapping.rasterizer import rasterize, resolve_backend

IMG_TOL = 1e-4  # relative L2 norm
GRAD_TOL = 1e-3


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    a, b = a.detach(), b.detach()
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def awkward_scene(seed: int, n: int = 400, sh_degree: int = 0) -> Gaussians:
    """Random Gaussians, a tenth of them each behind the camera, far off-screen or half
    off-screen, very large (close and wide) and very small (sub-pixel)."""
    g = random_gaussians(n, sh_degree=sh_degree, seed=seed, spread=0.8, center_z=2.0)
    gen = torch.Generator().manual_seed(1000 + seed)
    idx = torch.randperm(n, generator=gen)
    k = n // 10
    behind, far_off, edge, large, small = (idx[i * k:(i + 1) * k] for i in range(5))
    g.means[behind, 2] = -0.5 - torch.rand(k, generator=gen)
    g.means[far_off, 0] = 6.0 + torch.rand(k, generator=gen)
    g.means[edge, 0] = 1.1 * torch.sign(torch.randn(k, generator=gen)) * g.means[edge, 2] * 0.55
    g.log_scales[large] = math.log(0.5) + 0.3 * torch.randn(k, 3, generator=gen)
    g.means[large, 2] = 0.6 + 0.4 * torch.rand(k, generator=gen)
    g.log_scales[small] = math.log(2e-4) + 0.3 * torch.randn(k, 3, generator=gen)
    return g


def _render_and_grads(g0: Gaussians, cam: Camera, settings: RasterSettings, w: dict[str, torch.Tensor]):
    g = Gaussians(**{k: v.clone().requires_grad_(True) for k, v in g0.tensors().items()})
    out = rasterize(g, cam, settings)
    out.retain_means2d_grad()
    loss = (out.rgb * w["rgb"]).sum() + (out.depth * w["depth"]).sum() + (out.alpha * w["alpha"]).sum()
    loss.backward()
    return out, {k: v.grad for k, v in g.tensors().items()}


def _weights(cam: Camera, seed: int) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    h, w = cam.height, cam.width
    return {"rgb": torch.randn(h, w, 3, generator=gen), "depth": torch.randn(h, w, generator=gen),
            "alpha": torch.randn(h, w, generator=gen)}


CAM = Camera(torch.eye(4), 55.0, 52.0, 31.5, 23.5, 64, 48)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("tile_size", [8, 16])
def test_cpu_matches_torch_reference(seed, tile_size):
    g = awkward_scene(seed)
    w = _weights(CAM, seed)
    ref, g_ref = _render_and_grads(g, CAM, RasterSettings(backend="torch", tile_size=tile_size), w)
    out, g_out = _render_and_grads(g, CAM, RasterSettings(backend="cpu", tile_size=tile_size, threads=2), w)
    assert torch.equal(out.radii, ref.radii)
    for name in ("rgb", "depth", "alpha"):
        assert _rel(getattr(out, name), getattr(ref, name)) < IMG_TOL, name
    for name in ("means", "log_scales", "quats_wxyz", "logit_opacities", "sh_dc"):
        assert float(g_ref[name].norm()) > 0, name
        assert _rel(g_out[name], g_ref[name]) < GRAD_TOL, name
    assert _rel(out.means2d_grad(), ref.means2d_grad()) < GRAD_TOL


@pytest.mark.parametrize("min_transmittance", [0.0, 1e-4, 1e-2])
def test_transmittance_cutoff_matches_reference(min_transmittance):
    # A dense stack of opaque Gaussians, so the cut-off decides what the back ones add.
    g = random_gaussians(600, seed=7, spread=0.4, center_z=2.0)
    g.logit_opacities = torch.full((600,), 3.0)
    w = _weights(CAM, 7)
    settings = {"min_transmittance": min_transmittance, "tile_size": 8}
    ref, g_ref = _render_and_grads(g, CAM, RasterSettings(backend="torch", **settings), w)
    out, g_out = _render_and_grads(g, CAM, RasterSettings(backend="cpu", threads=1, **settings), w)
    assert _rel(out.rgb, ref.rgb) < IMG_TOL and _rel(out.alpha, ref.alpha) < IMG_TOL
    assert _rel(g_out["means"], g_ref["means"]) < GRAD_TOL
    assert _rel(g_out["logit_opacities"], g_ref["logit_opacities"]) < GRAD_TOL


def test_cutoff_stops_compositing():
    g = random_gaussians(600, seed=7, spread=0.4, center_z=2.0)
    g.logit_opacities = torch.full((600,), 3.0)
    with torch.no_grad():
        full = rasterize(g, CAM, RasterSettings(backend="cpu", min_transmittance=0.0))
        cut = rasterize(g, CAM, RasterSettings(backend="cpu", min_transmittance=1e-2))
    # Where the full stack is nearly opaque, the cut-off leaves T >= 1e-2 behind.
    dense = full.alpha > 0.999
    assert bool(dense.any())
    assert float((1.0 - cut.alpha[dense]).min()) >= 1e-2 - 1e-6


def test_sh_degree_and_background_match_reference():
    g = awkward_scene(5, n=200, sh_degree=1)
    w = _weights(CAM, 5)
    s = {"tile_size": 8, "background": (0.2, 0.5, 0.9)}
    ref, g_ref = _render_and_grads(g, CAM, RasterSettings(backend="torch", **s), w)
    out, g_out = _render_and_grads(g, CAM, RasterSettings(backend="cpu", **s), w)
    assert _rel(out.rgb, ref.rgb) < IMG_TOL
    assert _rel(g_out["sh_rest"], g_ref["sh_rest"]) < GRAD_TOL
    assert _rel(g_out["means"], g_ref["means"]) < GRAD_TOL


def test_thread_count_does_not_change_the_result():
    g = awkward_scene(9)
    w = _weights(CAM, 9)
    one, g1 = _render_and_grads(g, CAM, RasterSettings(backend="cpu", threads=1), w)
    three, g3 = _render_and_grads(g, CAM, RasterSettings(backend="cpu", threads=3), w)
    assert torch.equal(one.rgb, three.rgb)
    # One thread adds into each Gaussian's gradient directly, several sum per-pair rows: the
    # same terms in another order, equal to float rounding.
    for name in ("means", "log_scales", "quats_wxyz", "logit_opacities", "sh_dc"):
        assert _rel(g1[name], g3[name]) < 1e-6, name
    three_again, g3b = _render_and_grads(g, CAM, RasterSettings(backend="cpu", threads=3), w)
    assert torch.equal(g3["means"], g3b["means"])  # and each thread count is deterministic


def test_empty_and_all_culled_scenes_render_background():
    s = RasterSettings(backend="cpu", background=(0.1, 0.2, 0.3))
    empty = Gaussians.empty(0)
    out = rasterize(empty, CAM, s)
    assert float(out.alpha.abs().max()) == 0.0
    torch.testing.assert_close(out.rgb[3, 4], torch.tensor([0.1, 0.2, 0.3]))
    g = random_gaussians(5, seed=0)
    g.means[:, 2] = -1.0
    assert int(rasterize(g, CAM, s).radii.sum()) == 0


def test_auto_picks_cpu_backend_on_the_cpu():
    assert resolve_backend("auto", "cpu") == "cpu"
    assert resolve_backend("cpu", "cpu") == "cpu"
