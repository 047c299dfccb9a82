"""numba kernel of surfaces.surface_segments: normals and surface edges in one pass.

The numpy formulation of the same maths (central differences of the smoothed point planes, their
cross product, the normals' dot products with the left and upper neighbours, depth jumps) makes
~30 passes over the image, each allocating a plane; this kernel makes two. It computes in
float32 with numpy's operation order and rounding (no fastmath: no fused multiply-adds, no
reordering), so its edges are bit-identical to the numpy formulation's
(tests/perception/test_surfaces.py compares them).
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = dict(nogil=True, cache=True)


@numba.njit(**_JIT)
def surface_edges(X: np.ndarray, Y: np.ndarray, Z: np.ndarray, depth_m: np.ndarray,
                  rel_jump: np.float32, normal_cos: np.float32) -> np.ndarray:
    """X, Y, Z (H,W) float32 smoothed point planes, depth_m (H,W) float32 raw depth ->
    (H,W) uint8, 1 where a pixel has no depth, a depth jump (> rel_jump * max(z, 0.1 m)) to its
    left or upper neighbour, or a crease there (normals' cosine < normal_cos). Gradients are 0
    on the image border, as in the numpy formulation (its normals there are 0: always a crease)."""
    h, w = depth_m.shape
    nrm = np.empty((3, h, w), np.float32)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    eps = np.float32(1e-9)
    for i in range(h):
        for j in range(w):
            dxx = dxy = dxz = dyx = dyy = dyz = zero
            if 0 < j < w - 1:
                dxx, dxy = X[i, j + 1] - X[i, j - 1], Y[i, j + 1] - Y[i, j - 1]
                dxz = Z[i, j + 1] - Z[i, j - 1]
            if 0 < i < h - 1:
                dyx, dyy = X[i + 1, j] - X[i - 1, j], Y[i + 1, j] - Y[i - 1, j]
                dyz = Z[i + 1, j] - Z[i - 1, j]
            nx = dxy * dyz - dxz * dyy
            ny = dxz * dyx - dxx * dyz
            nz = dxx * dyy - dxy * dyx
            inv = one / (np.sqrt(nx * nx + ny * ny + nz * nz) + eps)
            nrm[0, i, j] = nx * inv
            nrm[1, i, j] = ny * inv
            nrm[2, i, j] = nz * inv
    edge = np.empty((h, w), np.uint8)
    near = np.float32(0.1)
    for i in range(h):
        for j in range(w):
            d = depth_m[i, j]
            e = d <= zero
            zr = d if (d > near or d != d) else near  # np.maximum: NaN propagates
            tol = rel_jump * zr
            if j > 0:
                e |= abs(d - depth_m[i, j - 1]) > tol
                e |= nrm[0, i, j] * nrm[0, i, j - 1] + nrm[1, i, j] * nrm[1, i, j - 1] + \
                    nrm[2, i, j] * nrm[2, i, j - 1] < normal_cos
            if i > 0:
                e |= abs(d - depth_m[i - 1, j]) > tol
                e |= nrm[0, i, j] * nrm[0, i - 1, j] + nrm[1, i, j] * nrm[1, i - 1, j] + \
                    nrm[2, i, j] * nrm[2, i - 1, j] < normal_cos
            edge[i, j] = 1 if e else 0
    return edge
