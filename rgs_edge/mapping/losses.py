"""Photometric and depth losses and image metrics (pure functions over HWC tensors)."""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F


def _gauss_1d(size: int, sigma: float, device, dtype) -> torch.Tensor:
    x = torch.arange(size, device=device, dtype=dtype) - (size - 1) / 2
    g = torch.exp(-(x * x) / (2 * sigma * sigma))
    return g / g.sum()


def ssim_map(a: torch.Tensor, b: torch.Tensor, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """SSIM per pixel of two (H,W,C) images in [0,1] -> (H,W), mean over channels.

    Gaussian 11x11 window (sigma 1.5), zero padding, C1 = 0.01^2, C2 = 0.03^2 (3DGS's loss).
    CPU float32 images with a constant second image (a render against its target) take the
    numba kernels of ssim_cpu.py (same sums, written-out backward); anything else ssim_map_torch."""
    if (a.device.type == "cpu" and b.device.type == "cpu" and a.dtype == torch.float32
            and b.dtype == torch.float32 and not b.requires_grad and a.dim() == 3):
        from rgs_edge.mapping.ssim_cpu import ssim_map_cpu

        return ssim_map_cpu(a, b, _window_np(window, sigma))
    return ssim_map_torch(a, b, window, sigma)


@functools.lru_cache(maxsize=4)
def _window_np(window: int, sigma: float) -> np.ndarray:
    return _gauss_1d(window, sigma, "cpu", torch.float32).numpy()


def ssim_map_torch(a: torch.Tensor, b: torch.Tensor, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """ssim_map in torch ops (any device and dtype; autograd in both images).

    The window is separable: one vertical and one horizontal pass over the five local moments
    stacked as channels (the same sums as the 2D window, a fraction of the work)."""
    C = a.shape[-1]
    x = a.permute(2, 0, 1)
    y = b.permute(2, 0, 1)
    stack = torch.cat([x, y, x * x, y * y, x * y], 0)[None]  # (1,5C,H,W)
    g = _gauss_1d(window, sigma, a.device, a.dtype)
    n = stack.shape[1]
    pad = window // 2
    m = F.conv2d(stack, g.reshape(1, 1, window, 1).expand(n, 1, window, 1), padding=(pad, 0), groups=n)
    m = F.conv2d(m, g.reshape(1, 1, 1, window).expand(n, 1, 1, window), padding=(0, pad), groups=n)
    mu_x, mu_y, exx, eyy, exy = m[0].split(C, 0)
    sxx = exx - mu_x * mu_x
    syy = eyy - mu_y * mu_y
    sxy = exy - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x * mu_x + mu_y * mu_y + c1) * (sxx + syy + c2))
    return s.mean(0)


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of x (H,W) or (H,W,C) over pixels where mask (H,W) bool is True (all if None);
    a float mask (H,W) gives the weighted mean sum(w x) / sum(w)."""
    if mask is None:
        return x.mean()
    m = mask.to(x.dtype)
    if x.dim() == 3:
        return (x * m[..., None]).sum() / (m.sum() * x.shape[-1]).clamp_min(1.0)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def photometric_loss(render: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None,
                     ssim_lambda: float) -> torch.Tensor:
    """(1 - l) L1 + l (1 - SSIM) over mask (H,W) bool, or weighted by it (H,W) float;
    render/target (H,W,3) in [0,1]. CPU float32 images with a constant target take the fused
    numba loss of photometric_cpu.py (same value and gradient); anything else torch ops."""
    if (ssim_lambda != 0.0 and render.device.type == "cpu" and target.device.type == "cpu"
            and render.dtype == torch.float32 and target.dtype == torch.float32 and not target.requires_grad
            and render.dim() == 3 and (mask is None or mask.device.type == "cpu")):
        from rgs_edge.mapping.photometric_cpu import photometric_loss_cpu

        return photometric_loss_cpu(render, target, mask, ssim_lambda, _window_np(11, 1.5))
    return photometric_loss_torch(render, target, mask, ssim_lambda)


def photometric_loss_torch(render: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None,
                           ssim_lambda: float) -> torch.Tensor:
    """photometric_loss in torch ops (any device; the SSIM term through ssim_map)."""
    l1 = masked_mean((render - target).abs(), mask)
    if ssim_lambda == 0.0:
        return l1
    return (1.0 - ssim_lambda) * l1 + ssim_lambda * (1.0 - masked_mean(ssim_map(render, target), mask))


def depth_l1(depth_render: torch.Tensor, depth_m: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean |rendered - measured| depth (m) over pixels with depth > 0 (and mask (H,W) bool).
    CPU float32 takes the fused numba pass of photometric_cpu.py (same value and gradient)."""
    if (depth_render.device.type == "cpu" and depth_m.device.type == "cpu" and depth_render.dtype == torch.float32
            and depth_m.dtype == torch.float32 and not depth_m.requires_grad and depth_render.dim() == 2
            and (mask is None or (mask.device.type == "cpu" and mask.dtype == torch.bool))):
        from rgs_edge.mapping.photometric_cpu import depth_l1_cpu

        return depth_l1_cpu(depth_render, depth_m, mask)
    valid = depth_m > 0
    if mask is not None:
        valid = valid & mask
    return masked_mean((depth_render - depth_m).abs(), valid)


def psnr(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor | None = None) -> float:
    """PSNR in dB of images in [0,1] (over mask pixels when given)."""
    mse = float(masked_mean((a - b) ** 2, mask))
    return float("inf") if mse <= 0 else -10.0 * math.log10(mse)


def ssim(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor | None = None) -> float:
    """Mean SSIM of two (H,W,3) images in [0,1] (over mask pixels when given)."""
    return float(masked_mean(ssim_map(a, b), mask))
