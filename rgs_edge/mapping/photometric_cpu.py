"""losses.photometric_loss on the CPU in one pass: loss and gradient from numba kernels.

The mapper's loss, (1 - l) L1 + l (1 - SSIM) averaged over a per-pixel weight, reduces an image
to a scalar, so the gradient of the loss with respect to the render is known as soon as the
forward pass has the blurred moments: dL/dssim at a pixel is -l w / sum(w), dL/d|r - t| is
(1 - l) w / (3 sum(w)). The forward therefore computes the loss and that gradient together
(SSIM from the moments and its moment gradients in one pass over the pixels, the L1 term folded
into the final image gradient) and backward only scales it: torch's graph of ~15 elementwise
ops, the SSIM map and its weighted means cost as much again as the SSIM kernels themselves.
The sums are those of ssim_cpu (same moments, same separable blur, zero padding). The depth
term, losses.depth_l1, is fused the same way (depth_l1_cpu): its value and gradient in one pass
instead of five image-sized torch ops and their backward.
"""

from __future__ import annotations

import numba
import numpy as np
import torch

from rgs_edge.errors import ShapeError
from rgs_edge.mapping.ssim_cpu import _blur, grad_image, render_moments, ssim_rows, target_moments

_JIT = dict(nogil=True, cache=True, fastmath=False, error_model="numpy")


@numba.njit(**_JIT)
def _l1_sum(x, y, wgt):
    """sum over pixels and channels of wgt * |x - y|; x, y (H,W,C), wgt (H,W)."""
    h, w, c = x.shape
    total = 0.0
    for i in range(h):
        for j in range(w):
            acc = np.float32(0.0)
            for ch in range(c):
                acc += abs(x[i, j, ch] - y[i, j, ch])
            total += wgt[i, j] * acc
    return total


def photometric_loss_np(x: np.ndarray, y: np.ndarray, wgt: np.ndarray, ssim_lambda: float, window: np.ndarray,
                        need_grad: bool = True) -> tuple[float, np.ndarray | None]:
    """x render, y target (H,W,C) f32, wgt (H,W) f32 >= 0, window (size,) f32 -> (loss, dL/dx (H,W,C)
    or None): loss = (1 - l) sum(w |x - y|) / (C sum(w)) + l (1 - sum(w SSIM) / sum(w)), the
    denominators clamped at 1 as losses.masked_mean does."""
    h, w, c = x.shape
    sw = float(wgt.sum(dtype=np.float64))
    den_l1 = max(sw * c, 1.0)
    den_ssim = max(sw, 1.0)
    w_q = np.repeat(wgt, c, axis=1)  # (H, W*C): the pixel's weight for each of its channels
    # SSIM term l (1 - sum_px w mean_ch SSIM / den): d/dSSIM of a pixel's channel is -l w / (C den)
    s, gm = ssim_rows(render_moments(x, y, window), target_moments(y, window), h, w * c, c,
                      w_q * np.float32(-ssim_lambda / (den_ssim * c)), need_grad)
    ssim_sum = float(np.dot(w_q.ravel(), s.ravel())) / c  # float32 BLAS dot: ~1e-6 relative, a loss value
    loss = (1.0 - ssim_lambda) * _l1_sum(x, y, wgt) / den_l1 + ssim_lambda * (1.0 - ssim_sum / den_ssim)
    if not need_grad:
        return float(loss), None
    dx = grad_image(x.reshape(h, w * c), y.reshape(h, w * c), _blur(gm, window, c), c, w_q,
                    np.float32((1.0 - ssim_lambda) / den_l1))
    return float(loss), dx.reshape(h, w, c)


class _PhotometricLoss(torch.autograd.Function):
    @staticmethod
    def forward(ctx, render, target, wgt, ssim_lambda: float, window):
        x = np.ascontiguousarray(render.detach().numpy(), dtype=np.float32)
        y = np.ascontiguousarray(target.numpy(), dtype=np.float32)
        loss, dx = photometric_loss_np(x, y, wgt, ssim_lambda, window, need_grad=render.requires_grad)
        ctx.dx = dx
        return torch.tensor(loss, dtype=render.dtype)

    @staticmethod
    def backward(ctx, g):
        return torch.from_numpy(ctx.dx) * g, None, None, None, None


def photometric_loss_cpu(render: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None,
                         ssim_lambda: float, window: np.ndarray) -> torch.Tensor:
    """losses.photometric_loss for CPU float32 (H,W,C) images, differentiable in `render` only;
    mask (H,W) bool or float weight, None = all pixels; window (size,) f32 normalised Gaussian."""
    if render.dim() != 3 or tuple(render.shape) != tuple(target.shape):
        raise ShapeError(f"photometric_loss_cpu: render and target must both be (H,W,C), got "
                         f"{tuple(render.shape)} and {tuple(target.shape)}")
    if target.requires_grad:
        raise ShapeError("photometric_loss_cpu: the target takes no gradient")
    h, w = render.shape[:2]
    if mask is None:
        wgt = np.ones((h, w), np.float32)
    else:
        if tuple(mask.shape) != (h, w):
            raise ShapeError(f"photometric_loss_cpu: mask must be ({h}, {w}), got {tuple(mask.shape)}")
        wgt = np.ascontiguousarray(mask.detach().numpy(), dtype=np.float32)
    return _PhotometricLoss.apply(render, target.detach(), wgt, float(ssim_lambda),
                                  np.ascontiguousarray(window, dtype=np.float32))


@numba.njit(**_JIT)
def _depth_l1_sum_and_grad(r, d, valid_in, has_mask):
    """r rendered, d measured depth (H,W) f32, valid_in (H,W) bool (read when has_mask) ->
    (sum |r - d| over pixels with d > 0 (and valid_in), their count, sign(r - d) there (H,W))."""
    h, w = r.shape
    g = np.zeros((h, w), np.float32)
    total = 0.0
    n = 0
    for i in range(h):
        for j in range(w):
            if d[i, j] > 0 and (not has_mask or valid_in[i, j]):
                e = r[i, j] - d[i, j]
                total += abs(e)
                n += 1
                g[i, j] = np.float32(1.0) if e > 0 else (np.float32(-1.0) if e < 0 else np.float32(0.0))
    return total, n, g


class _DepthL1(torch.autograd.Function):
    @staticmethod
    def forward(ctx, render, depth_m, valid, has_mask: bool):
        r = np.ascontiguousarray(render.detach().numpy(), dtype=np.float32)
        d = np.ascontiguousarray(depth_m.numpy(), dtype=np.float32)
        total, n, g = _depth_l1_sum_and_grad(r, d, valid, has_mask)
        den = max(float(n), 1.0)  # masked_mean's clamp_min(1)
        ctx.grad = g / np.float32(den)
        return torch.tensor(total / den, dtype=render.dtype)

    @staticmethod
    def backward(ctx, grad_out):
        return torch.from_numpy(ctx.grad) * grad_out, None, None, None


def depth_l1_cpu(render: torch.Tensor, depth_m: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """losses.depth_l1 for CPU float32 (H,W) depth images, differentiable in `render` only;
    mask (H,W) bool or None."""
    if render.dim() != 2 or tuple(render.shape) != tuple(depth_m.shape):
        raise ShapeError(f"depth_l1_cpu: render and depth_m must both be (H,W), got {tuple(render.shape)} "
                         f"and {tuple(depth_m.shape)}")
    if mask is not None and tuple(mask.shape) != tuple(render.shape):
        raise ShapeError(f"depth_l1_cpu: mask must be {tuple(render.shape)}, got {tuple(mask.shape)}")
    valid = np.ones((1, 1), np.bool_) if mask is None else np.ascontiguousarray(mask.numpy(), dtype=np.bool_)
    return _DepthL1.apply(render, depth_m.detach(), valid, mask is not None)
