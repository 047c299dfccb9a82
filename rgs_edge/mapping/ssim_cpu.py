"""SSIM map of losses.ssim_map on the CPU: numba forward and hand-written backward.

The same sums as the torch version (a separable Gaussian window, vertical pass then horizontal
pass, zero padding, over the five local moments of every channel). Backward: SSIM depends on
the image only through the blurred moments mu_x = G x, E[x^2] = G x^2, E[xy] = G xy, so
dL/dx = G dL/dmu_x + 2 x G dL/dE[x^2] + y G dL/dE[xy] (the zero-padded symmetric window is its
own adjoint): three blurred maps per channel instead of autograd's graph through two grouped
convolutions and the elementwise formula. Gradients flow to the first image only (the render);
the target is a constant.

Layout ("bands"): a group of K moment kinds of an (H,W,C) image is one (H, K*Wp*C) float32
array, row i holding kind 0 of every pixel and channel (pixel j, channel ch at PAD + j, ch of
its band, Wp = W + 2 PAD), then kind 1, ...; each band has PAD zero pixels on either side. One
separable filter call (OpenCV, C interleaved channels) blurs a whole group, and the zeros
between bands are exactly the window's zero padding, so no band leaks into the next. Every
per-pixel formula then reads its operands at one offset per band, pixel and channel running
together along a row: the loops vectorise. The render's group is (x, x^2, xy), the target's
(y, y^2).
"""

from __future__ import annotations

import cv2
import numba
import numpy as np
import torch

from rgs_edge.errors import ShapeError

_JIT = dict(nogil=True, cache=True, fastmath=False, error_model="numpy", boundscheck=False)
C1 = np.float32(0.01**2)
C2 = np.float32(0.03**2)
PAD = 5  # zero pixels either side of a band: half the 11-tap window, the widest losses use


def _blur(src: np.ndarray, g: np.ndarray, c: int) -> np.ndarray:
    """src (H, K*Wp*C) bands -> the same layout, each band's channels filtered with g (odd size
    <= 2 PAD + 1) along rows and columns, zero padding ('same' size); the pad pixels of the
    result are not zero. OpenCV's separable filter (SIMD rows, the caller's thread;
    cv2.setNumThreads is the profile's)."""
    if g.size > 2 * PAD + 1:
        raise ShapeError(f"ssim_cpu: a window of {g.size} taps needs more than {PAD} pad pixels")
    h, n = src.shape
    out = cv2.sepFilter2D(src.reshape(h, n // c, c), cv2.CV_32F, g, g, borderType=cv2.BORDER_CONSTANT)
    return out.reshape(h, n)


@numba.njit(inline="always")
def _band_layout(n, c):
    """Rows of n = W*C values -> (values per band, offset of pixel 0 in its band)."""
    return (n // c + 2 * PAD) * c, PAD * c


@numba.njit(inline="always")
def _band(row, k, bw, o, n):
    """Band k's n data values of one row (a view)."""
    return row[k * bw + o:k * bw + o + n]


@numba.njit(inline="always")
def _zero_pads(row, k, bw, o, n):
    """Zero the pad pixels of one row of a K-band array (bands of bw values, data at [o, o + n))."""
    for b in range(k):
        row[b * bw:b * bw + o] = np.float32(0.0)
        row[b * bw + o + n:(b + 1) * bw] = np.float32(0.0)


# The per-pixel loops below index row views (one per band) by a plain counter: numba then emits
# no negative-index wrap-around, so LLVM vectorises them.
@numba.njit(**_JIT)
def _render_moments_in(x, y, c):
    """x render, y target (H, W*C) f32 rows -> bands (x, x^2, xy)."""
    h, n = x.shape
    bw, o = _band_layout(n, c)
    st = np.empty((h, 3 * bw), np.float32)
    for i in range(h):
        row = st[i]
        _zero_pads(row, 3, bw, o, n)
        xr, yr = x[i], y[i]
        m0, m1, m2 = _band(row, 0, bw, o, n), _band(row, 1, bw, o, n), _band(row, 2, bw, o, n)
        for q in range(n):
            a = xr[q]
            m0[q] = a
            m1[q] = a * a
            m2[q] = a * yr[q]
    return st


@numba.njit(**_JIT)
def _target_moments_in(y, c):
    """y target (H, W*C) f32 rows -> bands (y, y^2)."""
    h, n = y.shape
    bw, o = _band_layout(n, c)
    st = np.empty((h, 2 * bw), np.float32)
    for i in range(h):
        row = st[i]
        _zero_pads(row, 2, bw, o, n)
        yr = y[i]
        m0, m1 = _band(row, 0, bw, o, n), _band(row, 1, bw, o, n)
        for q in range(n):
            b = yr[q]
            m0[q] = b
            m1[q] = b * b
    return st


def _rows(img: np.ndarray) -> np.ndarray:
    h, w, c = img.shape
    return img.reshape(h, w * c)


def render_moments(x: np.ndarray, y: np.ndarray, g: np.ndarray) -> np.ndarray:
    """x render, y target (H,W,C) f32 -> blurred bands (mu_x, E[x^2], E[xy])."""
    c = x.shape[2]
    return _blur(_render_moments_in(_rows(x), _rows(y), c), g, c)


def target_moments(y: np.ndarray, g: np.ndarray) -> np.ndarray:
    """y target (H,W,C) f32, g window (size,) f32 -> blurred bands (mu_y, E[y^2])."""
    c = y.shape[2]
    return _blur(_target_moments_in(_rows(y), c), g, c)


@numba.njit(inline="always")
def ssim_and_moment_grads(mx, my, exx, eyy, exy):
    """SSIM from the blurred moments of one pixel and channel, and its derivatives with respect
    to mu_x, E[x^2] and E[xy] (sxx and sxy depend on mu_x too)."""
    sxx = exx - mx * mx
    syy = eyy - my * my
    sxy = exy - mx * my
    a1 = 2 * mx * my + C1
    a2 = 2 * sxy + C2
    b1 = mx * mx + my * my + C1
    b2 = sxx + syy + C2
    d = b1 * b2
    s = a1 * a2 / d
    return s, 2 * my * (a2 - a1) / d + 2 * mx * s * (1 / b2 - 1 / b1), -s / b2, 2 * a1 / d


@numba.njit(**_JIT)
def ssim_rows(mr, mt, h, n, c, gscale, need_grad):
    """Blurred render bands mr and target bands mt of an image with rows of n = W*C values ->
    (ssim (H, n) per pixel and channel, gm: bands of gscale (H, n) * d ssim / d(mu_x, E[x^2],
    E[xy]), pads zero, or (1,1) when need_grad is False)."""
    bw, o = _band_layout(n, c)
    s_out = np.empty((h, n), np.float32)
    gm = np.empty((h, 3 * bw) if need_grad else (1, 1), np.float32)
    for i in range(h):
        mx, exx, exy = _band(mr[i], 0, bw, o, n), _band(mr[i], 1, bw, o, n), _band(mr[i], 2, bw, o, n)
        my, eyy = _band(mt[i], 0, bw, o, n), _band(mt[i], 1, bw, o, n)
        s_row = s_out[i]
        if need_grad:
            row = gm[i]
            _zero_pads(row, 3, bw, o, n)
            g0, g1, g2 = _band(row, 0, bw, o, n), _band(row, 1, bw, o, n), _band(row, 2, bw, o, n)
            gs = gscale[i]
            for q in range(n):
                s, g_mu, g_xx, g_xy = ssim_and_moment_grads(mx[q], my[q], exx[q], eyy[q], exy[q])
                s_row[q] = s
                g0[q] = gs[q] * g_mu
                g1[q] = gs[q] * g_xx
                g2[q] = gs[q] * g_xy
        else:
            for q in range(n):
                s_row[q] = ssim_and_moment_grads(mx[q], my[q], exx[q], eyy[q], exy[q])[0]
    return s_out, gm


@numba.njit(**_JIT)
def grad_image(x, y, b, c, wgt, l1_scale):
    """dL/dx (H, W*C) from x, y (H, W*C) and the blurred SSIM moment gradient bands b, plus an
    L1 term's l1_scale * wgt (H, W*C) * sign(x - y) (0 where x == y, as torch's abs)."""
    h, n = x.shape
    bw, o = _band_layout(n, c)
    dx = np.empty((h, n), np.float32)
    for i in range(h):
        b0, b1, b2 = _band(b[i], 0, bw, o, n), _band(b[i], 1, bw, o, n), _band(b[i], 2, bw, o, n)
        xr, yr, wr, dr = x[i], y[i], wgt[i], dx[i]
        for q in range(n):
            xv = xr[q]
            yv = yr[q]
            sg = np.float32(xv > yv) - np.float32(xv < yv)  # branch-free: the loop vectorises
            dr[q] = b0[q] + 2 * xv * b1[q] + yv * b2[q] + l1_scale * wr[q] * sg
    return dx


def ssim_forward(x: np.ndarray, y: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y (H,W,C) f32, g window (size,) f32 -> (ssim (H,W) mean over channels, blurred render
    bands, blurred target bands)."""
    h, w, c = x.shape
    mr, mt = render_moments(x, y, g), target_moments(y, g)
    s, _ = ssim_rows(mr, mt, h, w * c, c, np.zeros((1, 1), np.float32), False)
    return s.reshape(h, w, c).mean(axis=2, dtype=np.float32), mr, mt


def ssim_backward(x: np.ndarray, y: np.ndarray, mr: np.ndarray, mt: np.ndarray, g: np.ndarray,
                  d_out: np.ndarray) -> np.ndarray:
    """d_out (H,W) = dL/dssim -> dL/dx (H,W,C) f32 (x, y, bands mr, mt as in ssim_forward)."""
    h, w, c = x.shape
    gscale = np.repeat(d_out.astype(np.float32) / np.float32(c), c, axis=1)
    _, gm = ssim_rows(mr, mt, h, w * c, c, gscale, True)
    dx = grad_image(_rows(x), _rows(y), _blur(gm, g, c), c, np.zeros((h, w * c), np.float32), np.float32(0.0))
    return dx.reshape(h, w, c)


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
    window (size,) float32: the normalised 1D Gaussian (at most 2 PAD + 1 taps)."""
    if a.dim() != 3 or tuple(a.shape) != tuple(b.shape):
        raise ShapeError(f"ssim_map_cpu: images must both be (H,W,C), got {tuple(a.shape)} and {tuple(b.shape)}")
    if b.requires_grad:
        raise ShapeError("ssim_map_cpu: the second image is the target and takes no gradient")
    return _SSIM.apply(a, b, np.ascontiguousarray(window, dtype=np.float32))
