"""gsplat backend vs the torch reference (CUDA only; skipped cleanly elsewhere)."""

from __future__ import annotations

import pytest
import torch

from rgs_edge.errors import ConfigError
from rgs_edge.mapping.gaussians import random_gaussians
from rgs_edge.mapping.camera import Camera, RasterSettings
from rgs_edge.mapping.rasterizer import gsplat_available, rasterize, resolve_backend


def test_gsplat_backend_is_refused_clearly_without_cuda():
    if gsplat_available():
        pytest.skip("gsplat and CUDA present")
    with pytest.raises(ConfigError, match="mapper.backend"):
        resolve_backend("gsplat", "cpu")
    assert resolve_backend("auto", "cpu") == "cpu"


@pytest.mark.gpu
@pytest.mark.parametrize("sh_degree", [0, 3])
def test_parity_with_torch_reference(sh_degree):
    if not gsplat_available():
        pytest.skip("needs CUDA and gsplat")
    dev = torch.device("cuda")
    g = random_gaussians(500, sh_degree=sh_degree, seed=0).to(dev)
    for t in g.tensors().values():
        t.requires_grad_(True)
    cam = Camera(torch.eye(4, device=dev), 60.0, 60.0, 31.5, 23.5, 64, 48)
    ref = rasterize(g, cam, RasterSettings(backend="torch", tile_size=8))
    out = rasterize(g, cam, RasterSettings(backend="gsplat"))
    # gsplat stops a pixel once its transmittance falls below 1e-4; the reference does not.
    torch.testing.assert_close(out.rgb, ref.rgb, atol=2e-3, rtol=0)
    torch.testing.assert_close(out.alpha, ref.alpha, atol=2e-3, rtol=0)
    torch.testing.assert_close(out.depth, ref.depth, atol=1e-2, rtol=0)
    assert torch.equal(out.radii > 0, ref.radii > 0)
    target = torch.rand_like(ref.rgb)
    grads = []
    for r in (ref, out):
        for t in g.tensors().values():
            t.grad = None
        ((r.rgb - target) ** 2).sum().backward(retain_graph=True)
        grads.append(g.means.grad.clone())
    cos = torch.nn.functional.cosine_similarity(grads[0].flatten(), grads[1].flatten(), dim=0)
    assert float(cos) > 0.99


@pytest.mark.gpu
def test_torch_reference_runs_on_cuda():
    if not torch.cuda.is_available():
        pytest.skip("needs CUDA")
    g = random_gaussians(200, seed=1)
    cam_cpu = Camera(torch.eye(4), 60.0, 60.0, 31.5, 23.5, 64, 48)
    cam_gpu = Camera(torch.eye(4, device="cuda"), 60.0, 60.0, 31.5, 23.5, 64, 48)
    a = rasterize(g, cam_cpu)
    b = rasterize(g.to("cuda"), cam_gpu)
    torch.testing.assert_close(b.rgb.cpu(), a.rgb, atol=1e-4, rtol=0)


# --- gsplat's call contract with a stand-in module (runs without CUDA) ---------------------------
class _FakeGsplat:
    """A stand-in `gsplat` module recording the call; it renders nothing, but keeps the
    autograd links so warm-up's backward runs."""

    def __init__(self, version: str):
        self.__version__ = version
        self.calls: list[dict] = []

    def rasterization(self, **kw):
        self.calls.append(kw)
        C, H, W = kw["viewmats"].shape[0], kw["height"], kw["width"]
        n = kw["means"].shape[0]
        link = 0 * (kw["means"].sum() + kw["colors"].sum() + kw["opacities"].sum() + kw["scales"].sum())
        renders = torch.zeros(C, H, W, 4) + link
        alphas = torch.zeros(C, H, W, 1) + link
        means2d = torch.zeros(C, n, 2, requires_grad=True)
        return renders, alphas, {"radii": torch.ones(C, n, 2, dtype=torch.int32), "means2d": means2d}


@pytest.fixture()
def fake_gsplat(monkeypatch):
    import sys

    mod = _FakeGsplat("1.5.3")
    monkeypatch.setitem(sys.modules, "gsplat", mod)
    return mod


def test_gsplat_gets_a_3_channel_background_with_rgb_d(fake_gsplat):
    from rgs_edge.mapping.raster_gsplat import rasterize_gsplat

    g = random_gaussians(50, seed=0)
    cam = Camera(torch.eye(4), 60.0, 60.0, 31.5, 23.5, 64, 48)
    out = rasterize_gsplat(g, cam, RasterSettings(backend="gsplat", background=(0.1, 0.2, 0.3)))
    (kw,) = fake_gsplat.calls
    assert kw["render_mode"] == "RGB+D"
    assert tuple(kw["backgrounds"].shape) == (1, 3)  # gsplat >= 1.1 appends the depth channel
    torch.testing.assert_close(kw["Ks"][0, :2, 2], torch.tensor([32.0, 24.0]))  # pixel centres +0.5
    assert out.rgb.shape == (48, 64, 3) and out.depth.shape == (48, 64) and out.radii.shape == (50,)


@pytest.mark.parametrize("version,ok", [("1.0.0", False), ("0.1.13", False), ("1.1.0", True),
                                        ("1.5.3+cu124", True), ("2.0.0", True), ("", False)])
def test_gsplat_older_than_1_1_is_refused(fake_gsplat, version, ok):
    from rgs_edge.mapping.raster_gsplat import gsplat_version_ok, rasterize_gsplat

    assert gsplat_version_ok(version) is ok
    fake_gsplat.__version__ = version
    cam = Camera(torch.eye(4), 60.0, 60.0, 31.5, 23.5, 64, 48)
    if ok:
        rasterize_gsplat(random_gaussians(10), cam, RasterSettings(backend="gsplat"))
    else:
        with pytest.raises(ConfigError, match=r"gsplat>=1\.1"):
            rasterize_gsplat(random_gaussians(10), cam, RasterSettings(backend="gsplat"))


def test_mapper_warmup_renders_and_backpropagates_with_its_backend(fake_gsplat):
    """The warm-up the service runs before READY calls the configured backend once, with a
    backward pass (gsplat compiles its forward and backward kernels on first use)."""
    from rgs_edge.mapping.warmup import warm_rasterizer

    s = warm_rasterizer(RasterSettings(backend="gsplat"), "cpu", sh_degree=3)
    assert s >= 0 and len(fake_gsplat.calls) == 1
    assert fake_gsplat.calls[0]["means"].requires_grad and fake_gsplat.calls[0]["sh_degree"] == 3


def test_gaussian_mapper_warmup_on_cpu():
    from rgs_edge.mapping.config import MapperConfig
    from rgs_edge.mapping.mapper import GaussianMapper

    m = GaussianMapper(MapperConfig(enabled=True, backend="torch", device="cpu"))
    m.warmup()
    assert len(m.gaussians()) == 0 and m.total_iterations == 0  # the map itself is untouched


def test_cpu_warmup_compiles_the_fused_losses_too():
    """The first keyframe's budget is CPU time: a loss kernel compiled (or loaded from numba's
    cache) in its first step would take it. A fresh interpreter: nothing compiled before."""
    import subprocess
    import sys

    code = (
        "from rgs_edge.mapping.camera import RasterSettings\n"
        "from rgs_edge.mapping.warmup import warm_rasterizer\n"
        "from rgs_edge.mapping import photometric_cpu as p, ssim_cpu as s\n"
        "warm_rasterizer(RasterSettings(backend='cpu'), 'cpu')\n"
        "fns = {'l1': p._l1_sum, 'depth': p._depth_l1_sum_and_grad, 'ssim': s.ssim_rows, 'grad': s.grad_image}\n"
        "missing = [k for k, f in fns.items() if not f.signatures]\n"
        "assert not missing, missing\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
