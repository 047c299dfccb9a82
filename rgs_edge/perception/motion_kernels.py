"""numba kernels of the motion check's per-pixel maths (perception/warp.py, motion.py,
motion_flow.py): the dense reprojection, the depth residual's lookup and the flow residual.

Each makes one pass over the check's grid (the flow residual three, around its debias median)
where the numpy formulation made a dozen, each allocating a plane (the check runs on every 2nd
frame; its per-pixel numpy work cost about half as much as one of its two optical flows). They
compute in numpy's precision and operation order (no fastmath: no fused multiply-adds, no
reordering), so their results are bit-identical to it (tests/perception/test_motion_kernels.py
compares them with the numpy formulation). The image operations (DIS flow, erosion, the
structure tensor, remapping) stay OpenCV's.
"""

from __future__ import annotations

import numba
import numpy as np

# error_model numpy: a division by zero gives inf/NaN as numpy does, instead of raising
_JIT = dict(nogil=True, cache=True, error_model="numpy")


@numba.njit(**_JIT)
def project_dense(depth_m, R, t, fx, fy, cx, cy):
    """depth_m (H,W) float32 of camera src, R (3,3) / t (3,) of T_dst_src -> (u, v, z) (H,W)
    float64 in dst; NaN where the depth is not > 0."""
    h, w = depth_m.shape
    u = np.empty((h, w), np.float64)
    v = np.empty((h, w), np.float64)
    zd = np.empty((h, w), np.float64)
    for i in range(h):
        b = (np.float64(i) - cy) / fy
        for j in range(w):
            d = depth_m[i, j]
            z = np.float64(d) if d > 0 else np.nan
            x = (np.float64(j) - cx) / fx * z
            y = b * z
            zz = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
            zd[i, j] = zz
            u[i, j] = fx * (R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]) / zz + cx
            v[i, j] = fy * (R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]) / zz + cy
    return u, v, zd


@numba.njit(**_JIT)
def depth_lookup_residual(u, v, z, ref_near):
    """u, v, z (H,W) float64 (project_dense), ref_near (H,W) float32 (inf = no reference depth)
    -> (H,W) float32 ref_near at the rounded (u, v) minus z; NaN where z <= 1e-6 or NaN, the
    point leaves the view or no reference depth is there."""
    h, w = ref_near.shape
    out = np.empty((h, w), np.float32)
    for i in range(h):
        for j in range(w):
            ui, vi = np.rint(u[i, j]), np.rint(v[i, j])
            zz = z[i, j]
            out[i, j] = np.nan
            if zz > 1e-6 and ui >= 0 and ui < w and vi >= 0 and vi < h:
                zr = ref_near[int(vi), int(ui)]
                if np.isfinite(zr):
                    out[i, j] = np.float32(np.float64(zr) - zz)
    return out


@numba.njit(**_JIT)
def flow_residual(obs, u, v, z, ok_in, debias_max_px, min_small, debias):
    """obs (H,W,2) float32 observed flow, u, v, z (H,W) float64 (project_dense), ok_in (H,W)
    bool (textured and forward-backward consistent) -> (H,W) float32 |observed - predicted
    flow| px, NaN where undecidable; debias: the median residual vector of the pixels below
    debias_max_px removed first, when more than min_small of them."""
    h, w = z.shape
    rx = np.empty((h, w), np.float64)
    ry = np.empty((h, w), np.float64)
    ok = np.empty((h, w), np.bool_)
    mag = np.empty((h, w), np.float64)
    n_small = 0
    for i in range(h):
        for j in range(w):
            a = (obs[i, j, 0] + np.float32(j)) - u[i, j]
            b = (obs[i, j, 1] + np.float32(i)) - v[i, j]
            rx[i, j], ry[i, j] = a, b
            uu, vv = u[i, j], v[i, j]
            good = ok_in[i, j] and z[i, j] > 1e-6 and uu >= 0 and uu <= w - 1 and vv >= 0 and vv <= h - 1
            ok[i, j] = good
            m = np.sqrt(a * a + b * b)
            mag[i, j] = m
            if good and m < debias_max_px:
                n_small += 1
    if debias and n_small > min_small:
        sx = np.empty(n_small, np.float64)
        sy = np.empty(n_small, np.float64)
        k = 0
        for i in range(h):
            for j in range(w):
                if ok[i, j] and mag[i, j] < debias_max_px:
                    sx[k], sy[k] = rx[i, j], ry[i, j]
                    k += 1
        mx, my = np.median(sx), np.median(sy)
        for i in range(h):
            for j in range(w):
                a, b = rx[i, j] - mx, ry[i, j] - my
                mag[i, j] = np.sqrt(a * a + b * b)
    out = np.empty((h, w), np.float32)
    for i in range(h):
        for j in range(w):
            out[i, j] = np.float32(mag[i, j]) if ok[i, j] else np.float32(np.nan)
    return out
