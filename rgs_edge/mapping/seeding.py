"""New Gaussians from a keyframe: at its tracked features and on a depth grid, only where the
current map does not explain the view, sized by the spacing of their neighbours.

A pixel needs new Gaussians if the map's accumulated alpha there is low (nothing rendered) or its
rendered surface lies well behind the measured depth (something new in front) — `needs_seeds`.
Where it does, seeds are
1. the tracker's static keypoints with depth (Keyframe.keypoints_px, at most one per mapping
   pixel, back-projected at their sub-pixel position with the full-resolution depth they were
   tracked with): corners and edges, where the image has detail to fit;
2. a regular pixel grid (`stride`) in the cells no keypoint falls in. ORB finds no corners on a
   flat wall or floor, so seeding at features alone leaves textureless regions empty, and the few
   iterations a CPU keyframe gets cannot grow Gaussians across them by densification.
Dynamic pixels never get a seed: the caller's `allowed` mask excludes them, and their depth is 0.
Each seed's initial size is the mean distance to its k nearest fellow seeds in 3D (3DGS's
initialisation), clamped to a band of pixel footprints at its depth: a seed among dense features
stays small, one alone in a sparse region grows to cover the gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from rgs_edge.core.checks import check_array
from rgs_edge.core.geometry import backproject, transform_points
from rgs_edge.errors import ShapeError
from rgs_edge.mapping.config import SeedConfig
from rgs_edge.mapping.gaussians import Gaussians, n_sh_coeffs, rgb_to_sh_dc


def needs_seeds(alpha: torch.Tensor, depth_render: torch.Tensor, depth_m: torch.Tensor,
                cfg: SeedConfig) -> torch.Tensor:
    """(H,W) rendered alpha, rendered depth (alpha-weighted), measured depth -> (H,W) bool."""
    surface = depth_render / alpha.clamp_min(1e-6)
    behind = (alpha > 0.05) & (surface > depth_m * (1.0 + cfg.depth_rel_threshold))
    return (alpha < cfg.alpha_threshold) | behind


@dataclass(frozen=True, slots=True)
class SeedPixels:
    """Where to seed, at the mapping resolution."""

    uv: np.ndarray  # (N,2) float64 px (u, v), sub-pixel for keypoints, pixel centres for the grid
    z_m: np.ndarray  # (N,) float64 depth, metres
    from_keypoint: np.ndarray  # (N,) bool: a tracked keypoint (else a grid pixel)

    def __len__(self) -> int:
        return int(self.uv.shape[0])


def keypoints_to_mapping(keypoints_px: np.ndarray, depth_full_m: np.ndarray,
                         scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera-resolution keypoints -> (uv (M,2) float64 at the mapping resolution, z (M,) float64).

    keypoints_px (N,2) float px (u, v) at camera resolution; depth_full_m (H,W) float metres at
    camera resolution, dynamic pixels 0. Depth is the full-resolution pixel under the keypoint
    (the one the tracker used; a downscaled depth mixes surfaces at the corners features sit
    on). Keypoints outside the image or without depth are dropped. Pixel-centre convention of
    Intrinsics.scaled: u' = (u + 0.5) s - 0.5."""
    check_array("keypoints_px", keypoints_px, (None, 2))
    check_array("depth_full_m", depth_full_m, (None, None))
    H, W = depth_full_m.shape
    kp = np.asarray(keypoints_px, dtype=np.float64)
    iu, iv = nearest_pixel(kp)
    inside = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
    z = np.zeros(len(kp))
    z[inside] = depth_full_m[iv[inside], iu[inside]]
    ok = inside & (z > 0) & np.isfinite(z)
    return (kp[ok] + 0.5) * scale - 0.5, z[ok]


def select_seed_pixels(allowed: np.ndarray, depth_m: np.ndarray, kp_uv: np.ndarray | None,
                       kp_z: np.ndarray | None, cfg: SeedConfig, max_new: int,
                       gen: torch.Generator) -> SeedPixels:
    """Keypoints in allowed pixels (one per pixel) plus grid pixels in cells without a keypoint.

    allowed (h,w) bool (needs seeds and static), depth_m (h,w) float metres (0 = invalid or
    dynamic), kp_uv (M,2) float mapping px and kp_z (M,) metres (keypoints_to_mapping) or None.
    At most max_new: keypoints first, then a random subset of the grid (reproducible via gen)."""
    check_array("allowed", allowed, (None, None), bool)
    h, w = allowed.shape
    check_array("depth_m", depth_m, (h, w))
    s = cfg.stride
    lo, hi = cfg.min_depth_m, cfg.max_depth_m
    if max_new <= 0:
        e = np.zeros((0, 2))
        return SeedPixels(e, np.zeros(0), np.zeros(0, dtype=bool))
    kp_cells = np.zeros(((h + s - 1) // s, (w + s - 1) // s), dtype=bool)
    k_uv, k_z = np.zeros((0, 2)), np.zeros(0)
    if kp_uv is not None and cfg.use_keypoints and len(kp_uv):
        check_array("kp_uv", kp_uv, (None, 2))
        check_array("kp_z", kp_z, (kp_uv.shape[0],))
        iu, iv = nearest_pixel(kp_uv)
        inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
        ok = inside.copy()
        ok[inside] = allowed[iv[inside], iu[inside]]
        ok &= (kp_z >= lo) & (kp_z <= hi)
        idx = np.nonzero(ok)[0]
        # One seed per mapping pixel: ORB's pyramid levels report the same corner several times.
        _, first = np.unique(iv[idx] * w + iu[idx], return_index=True)
        idx = idx[np.sort(first)][:max_new]
        k_uv, k_z = kp_uv[idx].astype(np.float64), kp_z[idx].astype(np.float64)
        kp_cells[iv[idx] // s, iu[idx] // s] = True
    grid = np.zeros((h, w), dtype=bool)
    o = s // 2
    grid[o::s, o::s] = True
    grid &= allowed & (depth_m >= lo) & (depth_m <= hi)
    vs, us = np.nonzero(grid)
    free = ~kp_cells[vs // s, us // s]
    vs, us = vs[free], us[free]
    room = max_new - len(k_z)
    if len(vs) > room:
        pick = np.sort(torch.randperm(len(vs), generator=gen)[:room].numpy())
        vs, us = vs[pick], us[pick]
    uv = np.concatenate([k_uv, np.stack([us, vs], 1).astype(np.float64)], 0)
    z = np.concatenate([k_z, depth_m[vs, us].astype(np.float64)])
    from_kp = np.concatenate([np.ones(len(k_z), dtype=bool), np.zeros(len(vs), dtype=bool)])
    return SeedPixels(uv, z, from_kp)


def nearest_pixel(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """uv (N,2) float px -> (iu (N,), iv (N,)) int64: the pixel whose centre is nearest."""
    return np.floor(uv[:, 0] + 0.5).astype(np.int64), np.floor(uv[:, 1] + 0.5).astype(np.int64)


def neighbour_scales(points_w: np.ndarray, z_m: np.ndarray, focal_px: float, cfg: SeedConfig) -> np.ndarray:
    """Initial std-dev (N,) metres per seed: scale_factor x mean distance to its `knn` nearest
    fellow seeds in 3D, clamped to [min_scale_px, max_scale_px] pixel footprints (z / f) at its
    depth. The clamp matters where the 3D spacing says nothing about the pixel to cover: a seed
    alone (its neighbours across the image), or beside a depth discontinuity (neighbours on the
    other surface); it also keeps duplicate positions from making zero-size Gaussians.

    points_w (N,3) world metres, z_m (N,) depth metres, focal_px the mean focal length."""
    check_array("points_w", points_w, (None, 3))
    n = points_w.shape[0]
    check_array("z_m", z_m, (n,))
    foot = z_m / focal_px
    if n == 0:
        return np.zeros(0)
    k = min(cfg.knn, n - 1)
    if k >= 1:
        d, _ = cKDTree(points_w).query(points_w, k=k + 1)  # column 0 is the point itself
        spacing = d[:, 1:].mean(1)
    else:
        spacing = np.full(n, np.inf)  # a lone seed: the clamp decides
    return cfg.scale_factor * np.clip(spacing, cfg.min_scale_px * foot, cfg.max_scale_px * foot)


def cell_mean_rgb(rgb: torch.Tensor, stride: int) -> torch.Tensor:
    """(h,w,3) image -> (h,w,3) mean over the odd (stride | 1)-wide square around each pixel
    (the border averages the pixels inside the image only).

    A seed stands for the cell of the grid around it, and starts about that wide: its colour is
    the cell's mean. The colour of the one pixel under it is that plus the texture finer than
    the grid, which a blob of the cell's size cannot show; fitted from there, the texture the
    seeds alias costs iterations to average out, and a view between the keyframes sees it as
    noise."""
    k = stride | 1
    if k == 1:
        return rgb
    x = rgb.permute(2, 0, 1)[None]
    return torch.nn.functional.avg_pool2d(x, k, stride=1, padding=k // 2, count_include_pad=False)[0].permute(1, 2, 0)


def seed_gaussians(rgb: torch.Tensor, depth_m: torch.Tensor, allowed: torch.Tensor, T_wc: np.ndarray,
                   fx: float, fy: float, cx: float, cy: float, cfg: SeedConfig, sh_degree: int,
                   max_new: int, gen: torch.Generator, kp_uv: np.ndarray | None = None,
                   kp_z: np.ndarray | None = None) -> tuple[Gaussians, SeedPixels]:
    """(Gaussians, their SeedPixels) at the seed pixels of select_seed_pixels (keypoints, then
    the grid; Gaussian i is seed pixel i).

    rgb (h,w,3) float [0,1], depth_m (h,w) float metres, allowed (h,w) bool, T_wc (4,4)
    camera -> world, intrinsics of the mapping resolution; kp_uv (M,2) / kp_z (M,) from
    keypoints_to_mapping, or None (grid only). Tensors are made on depth_m's device and dtype."""
    h, w = depth_m.shape
    if tuple(rgb.shape) != (h, w, 3) or tuple(allowed.shape) != (h, w):
        raise ShapeError(f"seed_gaussians: rgb {tuple(rgb.shape)} and allowed {tuple(allowed.shape)} "
                         f"must be ({h}, {w}, 3) and ({h}, {w}) like depth_m")
    dev, dt = depth_m.device, depth_m.dtype
    px = select_seed_pixels(allowed.cpu().numpy(), depth_m.cpu().numpy(), kp_uv, kp_z, cfg, max_new, gen)
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    pts = transform_points(np.asarray(T_wc, dtype=np.float64), backproject(px.uv[:, 0], px.uv[:, 1], px.z_m, K))
    scales = neighbour_scales(pts, px.z_m, 0.5 * (fx + fy), cfg)
    n = len(px)
    iu, iv = nearest_pixel(px.uv)
    iu, iv = np.clip(iu, 0, w - 1), np.clip(iv, 0, h - 1)
    colour = (cell_mean_rgb(rgb, cfg.stride) if cfg.cell_colour else rgb)[torch.from_numpy(iv).to(dev), torch.from_numpy(iu).to(dev)]
    quats = torch.zeros(n, 4, device=dev, dtype=dt)
    quats[:, 0] = 1.0
    logit = math.log(cfg.init_opacity / (1 - cfg.init_opacity))
    log_s = torch.from_numpy(np.log(scales)).to(device=dev, dtype=dt)
    return Gaussians(
        means=torch.from_numpy(pts).to(device=dev, dtype=dt),
        log_scales=log_s[:, None].expand(n, 3).clone(),
        quats_wxyz=quats,
        logit_opacities=torch.full((n,), logit, device=dev, dtype=dt),
        sh_dc=rgb_to_sh_dc(colour),
        sh_rest=torch.zeros(n, n_sh_coeffs(sh_degree) - 1, 3, device=dev, dtype=dt),
    ), px
