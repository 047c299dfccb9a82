"""The fused CPU photometric loss against the same loss in torch ops: value and render gradient."""

from __future__ import annotations

import pytest
import torch

from rgs_edge.errors import ShapeError
from rgs_edge.mapping.losses import _window_np, depth_l1, masked_mean, photometric_loss, ssim_map_torch
from rgs_edge.mapping.photometric_cpu import depth_l1_cpu, photometric_loss_cpu

GRAD_TOL = 1e-3  # relative L2 norm
LOSS_TOL = 1e-5  # relative


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def _oracle(render, target, mask, lam):
    """(1 - l) L1 + l (1 - SSIM) written with torch ops only (the reference SSIM)."""
    l1 = masked_mean((render - target).abs(), mask)
    return (1.0 - lam) * l1 + lam * (1.0 - masked_mean(ssim_map_torch(render, target), mask))


def _images(seed: int, h: int, w: int):
    gen = torch.Generator().manual_seed(seed)
    base = torch.nn.functional.interpolate(torch.rand(1, 3, h // 8 + 1, w // 8 + 1, generator=gen),
                                           size=(h, w), mode="bilinear", align_corners=False)[0].permute(1, 2, 0)
    target = base.contiguous()
    render = (base + 0.05 * torch.randn(h, w, 3, generator=gen)).clamp(0, 1)
    render[: h // 4, : w // 4] = target[: h // 4, : w // 4]  # |r - t| = 0: abs's gradient is 0 there
    target[-h // 5:, -w // 5:] = 1.0
    return render.contiguous(), target


def _masks(kind: str, h: int, w: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    if kind == "none":
        return None
    if kind == "bool":
        return torch.rand(h, w, generator=gen) > 0.3
    return torch.rand(h, w, generator=gen)


@pytest.mark.parametrize("seed,h,w", [(0, 48, 64), (1, 37, 53), (2, 120, 160)])
@pytest.mark.parametrize("mask_kind", ["none", "bool", "float"])
@pytest.mark.parametrize("lam", [0.2, 1.0])
def test_loss_and_gradient_match_torch_ops(seed, h, w, mask_kind, lam):
    render, target = _images(seed, h, w)
    mask = _masks(mask_kind, h, w, seed)
    values, grads = [], []
    for fn in (_oracle, lambda r, t, m, l: photometric_loss_cpu(r, t, m, l, _window_np(11, 1.5))):
        r = render.clone().requires_grad_(True)
        loss = fn(r, target, mask, lam)
        (2.5 * loss).backward()  # the upstream gradient scales the stored one
        values.append(float(loss.detach()))
        grads.append(r.grad)
    assert values[1] == pytest.approx(values[0], rel=LOSS_TOL)
    assert _rel(grads[1], grads[0]) < GRAD_TOL


def test_the_mapper_loss_dispatches_to_the_fused_kernel_on_cpu_float32():
    render, target = _images(3, 40, 48)
    r = render.clone().requires_grad_(True)
    loss = photometric_loss(r, target, None, 0.2)
    assert loss.grad_fn is not None and "PhotometricLoss" in type(loss.grad_fn).__name__
    assert float(loss.detach()) == pytest.approx(float(_oracle(render, target, None, 0.2)), rel=LOSS_TOL)


def test_a_wrong_gradient_is_caught():
    render, target = _images(4, 40, 40)
    r = render.clone().requires_grad_(True)
    _oracle(r, target, None, 0.2).backward()
    r2 = render.clone().requires_grad_(True)
    photometric_loss_cpu(r2, target, None, 0.8, _window_np(11, 1.5)).backward()  # another lambda
    assert _rel(r2.grad, r.grad) > GRAD_TOL


def test_without_gradient_the_value_is_the_same():
    render, target = _images(5, 32, 32)
    with torch.no_grad():
        v = photometric_loss_cpu(render, target, None, 0.2, _window_np(11, 1.5))
    assert float(v) == pytest.approx(float(_oracle(render, target, None, 0.2)), rel=LOSS_TOL)


def test_shape_mismatches_are_shape_errors():
    w = _window_np(11, 1.5)
    with pytest.raises(ShapeError, match="render and target"):
        photometric_loss_cpu(torch.zeros(8, 8, 3), torch.zeros(8, 9, 3), None, 0.2, w)
    with pytest.raises(ShapeError, match="mask must be"):
        photometric_loss_cpu(torch.zeros(8, 8, 3), torch.zeros(8, 8, 3), torch.ones(8, 9), 0.2, w)


def _depth_oracle(render, depth_m, mask):
    """losses.depth_l1 in torch ops."""
    valid = depth_m > 0
    if mask is not None:
        valid = valid & mask
    return masked_mean((render - depth_m).abs(), valid)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("with_mask", [False, True])
def test_fused_depth_l1_matches_torch_ops(seed, with_mask):
    gen = torch.Generator().manual_seed(seed)
    depth = 0.5 + 3.0 * torch.rand(37, 53, generator=gen)
    depth[torch.rand(37, 53, generator=gen) < 0.2] = 0.0  # no depth: not scored
    render = depth + 0.1 * torch.randn(37, 53, generator=gen)
    render[:5, :5] = depth[:5, :5]  # |r - d| = 0: abs's gradient is 0 there
    mask = torch.rand(37, 53, generator=gen) > 0.4 if with_mask else None
    values, grads = [], []
    for fn in (_depth_oracle, depth_l1_cpu):
        r = render.clone().requires_grad_(True)
        loss = fn(r, depth, mask)
        (1.7 * loss).backward()
        values.append(float(loss.detach()))
        grads.append(r.grad)
    assert values[1] == pytest.approx(values[0], rel=LOSS_TOL)
    assert _rel(grads[1], grads[0]) < GRAD_TOL
    r = render.clone().requires_grad_(True)
    loss = depth_l1(r, depth, mask)  # the mapper's call takes the fused pass
    assert "DepthL1" in type(loss.grad_fn).__name__
    # nothing valid: 0, as masked_mean's clamp gives
    assert float(depth_l1_cpu(render, torch.zeros_like(depth), mask)) == 0.0
    with pytest.raises(ShapeError, match="render and depth_m"):
        depth_l1_cpu(render, depth[:-1], None)
