"""Pure RGB-D reprojection helpers: back-project, transform, project, forward-splat with z-buffer.

Frames: `T_dst_src` (4,4) maps points of camera `src` into camera `dst` (OpenCV axes).
"""

from __future__ import annotations

import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.perception.motion_kernels import project_dense


def backproject(depth_m: np.ndarray, K: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Pixels (ys, xs) with depth (H,W) metres -> (N,3) camera points."""
    z = depth_m[ys, xs].astype(np.float64)
    x = (xs - K[0, 2]) / K[0, 0] * z
    y = (ys - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], 1)


def transform_project(P_src: np.ndarray, T_dst_src: np.ndarray, K: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,3) points of src -> (u (N,), v (N,), z (N,)) in dst; z <= 0 means behind the camera."""
    check_array("T_dst_src", T_dst_src, (4, 4))
    P = P_src @ T_dst_src[:3, :3].T + T_dst_src[:3, 3]
    z = P[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * P[:, 0] / z + K[0, 2]
        v = K[1, 1] * P[:, 1] / z + K[1, 2]
    return u, v, z


def project_depth_dense(depth_m: np.ndarray, T_dst_src: np.ndarray, K: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel of depth_m (H,W) of camera src into camera dst (same K) -> (u, v, z), each
    (H,W) float64, NaN where the depth is invalid (<= 0). Per-pixel images instead of index
    lists: the motion tests then read and write them whole, without gathers and scatters (on
    the check's 214x160 grid those cost more than the projection itself). One kernel pass
    (motion_kernels.project_dense): x = (j - cx) / fx * z, y likewise, then R (x, y, z) + t
    and the pinhole, in float64."""
    check_array("project depth_m", depth_m, (None, None), np.float32)
    check_array("T_dst_src", T_dst_src, (4, 4))
    R, t = T_dst_src[:3, :3], T_dst_src[:3, 3]
    return project_dense(np.ascontiguousarray(depth_m), np.ascontiguousarray(R, np.float64),
                         np.ascontiguousarray(t, np.float64), float(K[0, 0]), float(K[1, 1]),
                         float(K[0, 2]), float(K[1, 2]))


def splat_zbuffer(u: np.ndarray, v: np.ndarray, z: np.ndarray, h: int, w: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-pixel splat keeping the closest z -> (zbuf (H,W) float32, 0 = empty; winner index
    (H,W) int64, -1 = empty) so callers can gather any per-point attribute."""
    ur, vr = np.rint(u), np.rint(v)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(ur) & np.isfinite(vr) & (z > 1e-6) & (ur >= 0) & (ur < w) & (vr >= 0) & (vr < h)
    idx = np.flatnonzero(ok)
    ui = np.where(ok, ur, 0).astype(np.int64)
    vi = np.where(ok, vr, 0).astype(np.int64)
    zbuf = np.zeros(h * w, np.float32)
    win = np.full(h * w, -1, np.int64)
    if idx.size:
        lin = vi[idx] * w + ui[idx]
        # Nearest first, then the first occurrence of each pixel (np.unique guarantees it) wins;
        # repeated-index fancy assignment has no guaranteed order, so it is not used here.
        order = np.argsort(z[idx], kind="stable")
        pix, first = np.unique(lin[order], return_index=True)
        win[pix] = idx[order[first]]
        zbuf[pix] = z[win[pix]]
    return zbuf.reshape(h, w), win.reshape(h, w)


def splat_occupancy(u: np.ndarray, v: np.ndarray, h: int, w: int) -> np.ndarray:
    """(H,W) bool: pixels hit by at least one projected point (no depth order needed)."""
    ui, vi = np.rint(u), np.rint(v)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(ui) & np.isfinite(vi) & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    out = np.zeros((h, w), bool)
    out[vi[ok].astype(np.int64), ui[ok].astype(np.int64)] = True
    return out
