"""The numba EWA projection against the torch reference's autograd: outputs and the gradients
of means, log-scales and quaternions, on scenes with Gaussians behind the camera, off-screen,
huge and tiny, under rotated cameras."""

from __future__ import annotations

import math

import pytest
import torch

from rgs_edge.errors import ShapeError
from rgs_edge.mapping.camera import Camera, RasterSettings
from rgs_edge.mapping.raster_cpu_project import project_ewa_cpu
from rgs_edge.mapping.raster_torch import project_ewa
from tests.mapping.test_raster_cpu import awkward_scene

GRAD_TOL = 1e-3  # relative L2 norm
OUT_TOL = 1e-5


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).detach().norm() / b.detach().norm().clamp_min(1e-30))


def _camera(seed: int) -> Camera:
    """A camera rotated a little about a random axis and moved off the origin."""
    gen = torch.Generator().manual_seed(50 + seed)
    axis = torch.randn(3, generator=gen, dtype=torch.float64)
    axis = axis / axis.norm()
    ang = 0.3 * float(torch.rand(1, generator=gen))
    K = torch.tensor([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = torch.eye(3, dtype=torch.float64) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = R
    T[:3, 3] = 0.1 * torch.randn(3, generator=gen, dtype=torch.float64)
    return Camera(T.float(), 55.0, 52.0, 31.5, 23.5, 64, 48)


def _run(fn, g, cam, seed):
    means = g.means.clone().requires_grad_(True)
    ls = g.log_scales.clone().requires_grad_(True)
    q = g.quats_wxyz.clone().requires_grad_(True)
    m2d, z, con, radii = fn(means, ls, q, cam)
    gen = torch.Generator().manual_seed(seed)
    # Upstream gradients only where a Gaussian is rendered (the compositor gives 0 elsewhere) ...
    vis = (radii > 0).float()
    loss = ((m2d * torch.randn(m2d.shape, generator=gen)).sum(1) * vis).sum() \
        + (z * torch.randn(z.shape, generator=gen) * vis).sum() \
        + ((con * torch.randn(con.shape, generator=gen)).sum(1) * vis).sum()
    # ... and a little everywhere, so the culled branches are exercised too.
    loss = loss + 1e-3 * (m2d.sum() + z.sum() + con.sum())
    loss.backward()
    return (m2d, z, con, radii), (means.grad, ls.grad, q.grad)


def _ref(means, ls, q, cam):
    from rgs_edge.mapping.gaussians import Gaussians

    n = means.shape[0]
    g = Gaussians(means, ls, q, torch.zeros(n), torch.zeros(n, 3), torch.zeros(n, 0, 3))
    return project_ewa(g, cam, RasterSettings())


def _cpu(means, ls, q, cam):
    return project_ewa_cpu(means, ls, q, cam, RasterSettings())


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_projection_matches_reference_outputs_and_gradients(seed):
    g = awkward_scene(seed, n=600)
    cam = _camera(seed)
    (m_r, z_r, c_r, r_r), grads_r = _run(_ref, g, cam, seed)
    (m_c, z_c, c_c, r_c), grads_c = _run(_cpu, g, cam, seed)
    # A radius may round the other way only when 3 sqrt(lambda) sits on an integer.
    assert float((r_r != r_c).float().mean()) <= 2.0 / len(g)
    assert int((r_r > 0).sum()) > len(g) // 3
    assert _rel(m_c, m_r) < OUT_TOL
    assert _rel(z_c, z_r) < OUT_TOL
    assert _rel(c_c, c_r) < OUT_TOL
    for name, a, b in zip(("means", "log_scales", "quats"), grads_c, grads_r):
        assert _rel(a, b) < GRAD_TOL, name


def test_unnormalised_quaternions_and_clamped_lever_arm():
    """Quaternions far from unit norm and Gaussians beyond the clamp of the Jacobian's lever arm."""
    g = awkward_scene(7, n=300)
    g.quats_wxyz.mul_(torch.linspace(0.05, 20.0, len(g))[:, None])
    g.means[:60, 0] = 1.6 * g.means[:60, 2]  # beyond (W - cx)/fx + 0.3 tan_x at z
    cam = _camera(7)
    _, grads_r = _run(_ref, g, cam, 7)
    _, grads_c = _run(_cpu, g, cam, 7)
    for name, a, b in zip(("means", "log_scales", "quats"), grads_c, grads_r):
        assert _rel(a, b) < GRAD_TOL, name


def test_a_wrong_gradient_is_caught():
    """The comparison can fail: a flipped upstream sign gives a different gradient."""
    g = awkward_scene(1, n=300)
    cam = _camera(1)
    _, grads_r = _run(_ref, g, cam, 1)
    _, grads_c = _run(_cpu, g, cam, 2)
    assert _rel(grads_c[0], grads_r[0]) > GRAD_TOL


def test_shape_error_names_the_tensor():
    g = awkward_scene(0, n=10)
    with pytest.raises(ShapeError, match="log_scales"):
        project_ewa_cpu(g.means, g.log_scales[:, :2], g.quats_wxyz, _camera(0), RasterSettings())
