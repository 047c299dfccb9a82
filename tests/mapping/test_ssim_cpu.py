"""The numba SSIM against the torch version: the map and the gradient w.r.t. the render."""

from __future__ import annotations

import pytest
import torch

from rgs_edge.errors import ShapeError
from rgs_edge.mapping.losses import _window_np, masked_mean, ssim, ssim_map, ssim_map_torch
from rgs_edge.mapping.ssim_cpu import ssim_map_cpu

GRAD_TOL = 1e-3  # relative L2 norm
MAP_TOL = 1e-5


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def _images(seed: int, h: int, w: int, c: int = 3):
    """A smooth target and a render near it with noise (the regime of an optimised map), plus
    flat and saturated patches where the variances vanish."""
    gen = torch.Generator().manual_seed(seed)
    base = torch.nn.functional.interpolate(torch.rand(1, c, h // 8 + 1, w // 8 + 1, generator=gen),
                                           size=(h, w), mode="bilinear", align_corners=False)[0].permute(1, 2, 0)
    target = base.contiguous()
    render = (base + 0.05 * torch.randn(h, w, c, generator=gen)).clamp(0, 1)
    target[: h // 4, : w // 4] = 0.5
    render[: h // 4, : w // 4] = 0.5
    target[-h // 5:, -w // 5:] = 1.0
    return render.contiguous(), target


@pytest.mark.parametrize("seed,h,w,c", [(0, 48, 64, 3), (1, 37, 53, 3), (2, 30, 20, 1), (3, 120, 160, 3)])
def test_map_and_gradient_match_torch(seed, h, w, c):
    render, target = _images(seed, h, w, c)
    weight = torch.rand(h, w, generator=torch.Generator().manual_seed(seed))
    grads = []
    maps = []
    for fn in (ssim_map_torch, lambda a, b: ssim_map_cpu(a, b, _window_np(11, 1.5))):
        r = render.clone().requires_grad_(True)
        s = fn(r, target)
        masked_mean(s, weight).backward()
        maps.append(s.detach())
        grads.append(r.grad)
    assert _rel(maps[1], maps[0]) < MAP_TOL
    assert _rel(grads[1], grads[0]) < GRAD_TOL


def test_a_wrong_gradient_is_caught():
    render, target = _images(4, 40, 40)
    r = render.clone().requires_grad_(True)
    ssim_map_torch(r, target).mean().backward()
    r2 = render.clone().requires_grad_(True)
    (-ssim_map_cpu(r2, target, _window_np(11, 1.5))).mean().backward()
    assert _rel(r2.grad, r.grad) > GRAD_TOL


def test_dispatch_keeps_torch_where_the_target_needs_gradients():
    render, target = _images(5, 24, 32)
    t = target.clone().requires_grad_(True)
    ssim_map(render, t).mean().backward()
    assert t.grad is not None and t.grad.abs().sum() > 0
    assert ssim(render, target) == pytest.approx(float(ssim_map_torch(render, target).mean()), abs=1e-5)


def test_shape_mismatch_is_a_shape_error():
    with pytest.raises(ShapeError, match="ssim_map_cpu"):
        ssim_map_cpu(torch.zeros(8, 8, 3), torch.zeros(8, 9, 3), _window_np(11, 1.5))


def test_a_window_wider_than_the_band_padding_is_refused():
    from rgs_edge.mapping.ssim_cpu import PAD

    render, target = _images(5, 24, 32)
    with pytest.raises(ShapeError, match="pad pixels"):
        ssim_map_cpu(render, target, _window_np(2 * PAD + 3, 1.5))
