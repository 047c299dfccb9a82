"""SSIM map of losses.ssim_map on the CPU: numba forward and hand-written backward.

The same sums as the torch version (a separable Gaussian window, vertical pass then horizontal
pass, zero padding, over the five local moments of every channel), with the moments interleaved
per pixel so one separable filter call blurs all channels of a group: the render's (x, x^2, xy)
and the target's (y, y^2), which depend on the target alone, so a loss that scores many renders
against one target can keep them (photometric_cpu). Backward: SSIM depends on the image only
through the blurred moments
mu_x = G x, E[x^2] = G x^2, E[xy] = G xy, so dL/dx = G dL/dmu_x + 2 x G dL/dE[x^2] + y G dL/dE[xy]
(the zero-padded symmetric window is its own adjoint): three blurred maps per channel instead
of autograd's graph through two grouped convolutions and the elementwise formula.
Gradients flow to the first image only (the render); the target is a constant.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np
import torch

from rgs_edge.errors import ShapeError

_JIT = dict(nogil=True, cache=True, fastmath=False, error_model="numpy")
C1 = np.float32(0.01**2)
C2 = np.float32(0.03**2)


def _blur(src: np.ndarray, g: np.ndarray, k: int) -> np.ndarray:
    """src (H, W*k) f32: k interleaved channels per pixel -> (H, W*k), each channel filtered with
    g (size odd) along rows and along columns, zero padding ('same' size). OpenCV's separable
    filter (SIMD rows, the caller's thread; cv2.setNumThreads is the profile's): a written-out
    numba blur did not vectorise its tap loops and cost ~1.4x as much."""
    h, wk = src.shape
    out = cv2.sepFilter2D(src.reshape(h, wk // k, k), cv2.CV_32F, g, g, borderType=cv2.BORDER_CONSTANT)
    return out.reshape(h, wk)


@numba.njit(**_JIT)
def render_moments_in(x, y):
    """x render, y target (H,W,C) f32 -> (H, W*3C): per pixel x, x^2, xy of every channel."""
    h, w, c = x.shape
    k = 3 * c
    st = np.empty((h, w * k), np.float32)
    for i in range(h):
        for j in range(w):
            o = j * k
            for ch in range(c):
                a = x[i, j, ch]
                st[i, o + ch] = a
                st[i, o + c + ch] = a * a
                st[i, o + 2 * c + ch] = a * y[i, j, ch]
    return st


@numba.njit(**_JIT)
def target_moments_in(y):
    """y target (H,W,C) f32 -> (H, W*2C): per pixel y, y^2 of every channel."""
    h, w, c = y.shape
    k = 2 * c
    st = np.empty((h, w * k), np.float32)
    for i in range(h):
        for j in range(w):
            o = j * k
            for ch in range(c):
                b = y[i, j, ch]
                st[i, o + ch] = b
                st[i, o + c + ch] = b * b
    return st


def target_moments(y: np.ndarray, g: np.ndarray) -> np.ndarray:
    """y target (H,W,C) f32, g window (size,) f32 -> blurred (H, W*2C): mu_y, E[y^2] per channel.
    Depends on the target alone: a caller that scores many renders against one target may keep it."""
    return _blur(target_moments_in(y), g, 2 * y.shape[2])


@numba.njit(inline="always", **_JIT)
def ssim_and_moment_grads(mr, mt, i, j, c, ch):
    """SSIM of channel ch at pixel (i, j) from the blurred render moments mr (H, W*3C) and target
    moments mt (H, W*2C), and its derivatives with respect to mu_x, E[x^2] and E[xy] (sxx and sxy
    depend on mu_x too)."""
    o3 = j * 3 * c
    o2 = j * 2 * c
    mx = mr[i, o3 + ch]
    my = mt[i, o2 + ch]
    sxx = mr[i, o3 + c + ch] - mx * mx
    syy = mt[i, o2 + c + ch] - my * my
    sxy = mr[i, o3 + 2 * c + ch] - mx * my
    a1 = 2 * mx * my + C1
    a2 = 2 * sxy + C2
    b1 = mx * mx + my * my + C1
    b2 = sxx + syy + C2
    d = b1 * b2
    s = a1 * a2 / d
    return s, 2 * my * (a2 - a1) / d + 2 * mx * s * (1 / b2 - 1 / b1), -s / b2, 2 * a1 / d


@numba.njit(**_JIT)
def _ssim_from_moments(mr, mt, h, w, c):
    """Blurred render and target moments -> SSIM (H,W), mean over channels."""
    out = np.empty((h, w), np.float32)
    for i in range(h):
        for j in range(w):
            acc = np.float32(0.0)
            for ch in range(c):
                acc += ssim_and_moment_grads(mr, mt, i, j, c, ch)[0]
            out[i, j] = acc / c
    return out


def ssim_forward(x: np.ndarray, y: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y (H,W,C) f32, g window (size,) f32 -> (ssim (H,W) mean over channels, blurred render
    moments (H, W*3C): mu_x, E[x^2], E[xy] per channel, blurred target moments (H, W*2C))."""
    h, w, c = x.shape
    mt = target_moments(y, g)
    mr = _blur(render_moments_in(x, y), g, 3 * c)
    return _ssim_from_moments(mr, mt, h, w, c), mr, mt


@numba.njit(**_JIT)
def _grad_moments(mr, mt, d_out, h, w, c):
    """dL/d(mu_x, E[x^2], E[xy]) per pixel and channel (H, W*3C) from the blurred moments and
    d_out (H,W) = dL/dssim."""
    k3 = 3 * c
    gm = np.empty((h, w * k3), np.float32)
    inv_c = np.float32(1.0 / c)
    for i in range(h):
        for j in range(w):
            p = j * k3
            gs = d_out[i, j] * inv_c
            for ch in range(c):
                _s, g_mu, g_xx, g_xy = ssim_and_moment_grads(mr, mt, i, j, c, ch)
                gm[i, p + ch] = gs * g_mu
                gm[i, p + c + ch] = gs * g_xx
                gm[i, p + 2 * c + ch] = gs * g_xy
    return gm


@numba.njit(**_JIT)
def _grad_image(x, y, b, wgt, l1_scale):
    """dL/dx (H,W,C) from the blurred SSIM moment gradients b (H, W*3C), plus an L1 term's
    l1_scale * wgt (H,W) * sign(x - y) (0 where x == y, as torch's abs; photometric_cpu)."""
    h, w, c = x.shape
    k3 = 3 * c
    dx = np.empty((h, w, c), np.float32)
    for i in range(h):
        for j in range(w):
            p = j * k3
            gl = l1_scale * wgt[i, j]
            for ch in range(c):
                xv = x[i, j, ch]
                yv = y[i, j, ch]
                sg = np.float32(xv > yv) - np.float32(xv < yv)  # branch-free: the loop vectorises
                dx[i, j, ch] = b[i, p + ch] + 2 * xv * b[i, p + c + ch] + yv * b[i, p + 2 * c + ch] + gl * sg
    return dx


def ssim_backward(x: np.ndarray, y: np.ndarray, mr: np.ndarray, mt: np.ndarray, g: np.ndarray,
                  d_out: np.ndarray) -> np.ndarray:
    """d_out (H,W) = dL/dssim -> dL/dx (H,W,C) f32 (x, y, moments mr, mt as in ssim_forward)."""
    h, w, c = x.shape
    return _grad_image(x, y, _blur(_grad_moments(mr, mt, d_out, h, w, c), g, 3 * c),
                       np.zeros((h, w), np.float32), np.float32(0.0))


class _SSIM(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, b, g):
        x = np.ascontiguousarray(a.detach().numpy(), dtype=np.float32)
        y = np.ascontiguousarray(b.detach().numpy(), dtype=np.float32)
        s, mr, mt = ssim_forward(x, y, g)
        ctx.state = (x, y, mr, mt, g)
        return torch.from_numpy(s)

    @staticmethod
    def backward(ctx, d_out):
        x, y, mr, mt, g = ctx.state
        dx = ssim_backward(x, y, mr, mt, g, np.ascontiguousarray(d_out.numpy(), dtype=np.float32))
        return torch.from_numpy(dx), None, None


def ssim_map_cpu(a: torch.Tensor, b: torch.Tensor, window: np.ndarray) -> torch.Tensor:
    """SSIM per pixel of CPU float32 images a, b (H,W,C) -> (H,W); differentiable in `a` only.
    window (size,) float32: the normalised 1D Gaussian."""
    if a.dim() != 3 or tuple(a.shape) != tuple(b.shape):
        raise ShapeError(f"ssim_map_cpu: images must both be (H,W,C), got {tuple(a.shape)} and {tuple(b.shape)}")
    if b.requires_grad:
        raise ShapeError("ssim_map_cpu: the second image is the target and takes no gradient")
    return _SSIM.apply(a, b, np.ascontiguousarray(window, dtype=np.float32))
