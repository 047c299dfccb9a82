"""ORB features on an image pyramid, evenly spread by a cell-wise retention, masked, with depth.

Dynamic pixels are excluded twice on purpose: the mask goes to the detector (so its feature
budget is spent on the static scene; features.mask_to_detector = False instead asks ORB for
n / (static share) keypoints) and every kept keypoint's own pixel is checked again (the
detector applies the mask per pyramid level, where a coarse keypoint can straddle it).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.tracking.config import FeatureConfig


@dataclass(frozen=True, slots=True)
class Features:
    """Keypoints of one frame (N of them, level-0 pixel coordinates).

    uv (N,2) float64 px; octave (N,) int; response (N,) float32; desc (N,32) uint8 (256-bit ORB);
    depth_m (N,) float64, 0 = no valid depth at the keypoint.
    """

    uv: np.ndarray
    octave: np.ndarray
    response: np.ndarray
    desc: np.ndarray
    depth_m: np.ndarray

    def __len__(self) -> int:
        return int(self.uv.shape[0])


def keyframe_keypoints(feats: Features) -> np.ndarray:
    """(M,2) float64 px of the keypoints that have valid depth (the mapper seeds Gaussians at
    them). The features were already extracted with the dynamic mask applied, so all are static."""
    return feats.uv[feats.depth_m > 0].astype(np.float64, copy=True)


def make_orb(cfg: FeatureConfig, fast_threshold: int | None = None) -> cv2.ORB:
    n_detect = int(cfg.n_features * cfg.oversample)
    th = cfg.fast_threshold if fast_threshold is None else fast_threshold
    return cv2.ORB_create(n_detect, cfg.scale_factor, cfg.n_levels, cfg.edge_threshold, 0, 2,
                          cv2.ORB_FAST_SCORE if cfg.fast_score else cv2.ORB_HARRIS_SCORE, 31, th)


def grid_retain(uv: np.ndarray, response: np.ndarray, width: int, height: int,
                n_keep: int, cell_px: int) -> np.ndarray:
    """Indices of at most n_keep keypoints spread evenly: each grid cell keeps its strongest
    first (quota = n_keep / cells), then the strongest of the rest fill what empty cells left.

    uv (N,2) px, response (N,). Returns sorted (M,) int indices, M <= n_keep.
    """
    n = uv.shape[0]
    if n <= n_keep:
        return np.arange(n)
    gx = max(1, int(np.ceil(width / cell_px)))
    gy = max(1, int(np.ceil(height / cell_px)))
    cx = np.clip((uv[:, 0] // cell_px).astype(np.int64), 0, gx - 1)
    cy = np.clip((uv[:, 1] // cell_px).astype(np.int64), 0, gy - 1)
    cell = cy * gx + cx
    order = np.lexsort((-response, cell))  # by cell, strongest first inside a cell
    cell_sorted = cell[order]
    first = np.searchsorted(cell_sorted, cell_sorted, side="left")
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n) - first
    quota = max(1, n_keep // (gx * gy))
    keep = rank < quota
    n_more = n_keep - int(keep.sum())
    if n_more > 0:
        rest = np.flatnonzero(~keep)
        best = rest[np.argsort(-response[rest], kind="stable")[:n_more]]
        keep[best] = True
    elif n_more < 0:  # more cells than budget: keep the strongest quota-holders
        kept = np.flatnonzero(keep)
        keep[:] = False
        keep[kept[np.argsort(-response[kept], kind="stable")[:n_keep]]] = True
    return np.flatnonzero(keep)


def level_quotas(n_total: int, n_levels: int, scale_factor: float) -> np.ndarray:
    """Keypoints per pyramid level, proportional to each level's area (as ORB-SLAM): (L,) int."""
    f = (1.0 / scale_factor**2) ** np.arange(n_levels)
    q = np.floor(n_total * f / f.sum()).astype(np.int64)
    q[0] += n_total - q.sum()
    return q


def level_budgets(n_per_level: np.ndarray, quotas: np.ndarray) -> np.ndarray:
    """Keypoints each level may keep: its quota plus what the coarser levels left unused.

    n_per_level, quotas (L,) int. Returns (L,) int (a level keeps min(n, budget))."""
    want = np.zeros(quotas.size, np.int64)
    spare = 0
    for lv in range(quotas.size - 1, -1, -1):  # coarse to fine: spare budget flows down
        want[lv] = int(quotas[lv]) + spare
        spare = int(want[lv] - min(int(n_per_level[lv]), want[lv]))
    return want


def _rank_within(group: np.ndarray, idx: np.ndarray, response: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """idx (K,) sorted by (group, strongest first, index) and each one's rank inside its group.

    One stable argsort on a float64 key group * span - response (span > the response range, so
    groups never mix; float64 holds float32 responses exactly): ~5x cheaper than np.lexsort on
    int/float keys here."""
    g, r = group[idx], response[idx].astype(np.float64)
    span = 2.0 * float(np.abs(r).max(initial=0.0)) + 1.0
    o = np.argsort(g * span - r, kind="stable")
    gs = g[o]
    return idx[o], np.arange(o.size) - np.searchsorted(gs, gs, side="left")


def retain_per_level(uv: np.ndarray, response: np.ndarray, octave: np.ndarray, width: int, height: int,
                     cfg: FeatureConfig) -> np.ndarray:
    """grid_retain inside every pyramid level (cells grow with the level's scale), level budgets
    from level_quotas; a level short of keypoints leaves its budget to the finer ones. Harris
    responses of different levels are not comparable, so ranking them together would make the
    level a corner is kept at flip between frames (and its descriptor with it).

    Same selection as calling grid_retain level by level, done for all levels at once (cell ids
    offset per level, ranks from one sort): a handful of array passes instead of ~20 per level.
    uv (N,2), response (N,), octave (N,) in [0, n_levels). Returns sorted (M,) indices.
    """
    n, L = uv.shape[0], cfg.n_levels
    if n == 0:
        return np.zeros(0, np.int64)
    n_lv = np.bincount(octave, minlength=L)[:L]
    want = level_budgets(n_lv, level_quotas(cfg.n_features, L, cfg.scale_factor))
    cell_px = np.array([int(round(cfg.grid_cell_px * cfg.scale_factor**lv)) for lv in range(L)])
    gx = np.maximum(1, -(-width // cell_px))  # ceil
    gy = np.maximum(1, -(-height // cell_px))
    cs, gxo = cell_px[octave], gx[octave]
    # true division + truncation (keypoints have u, v >= 0): float // and np.clip cost ~10x an
    # add on arrays this small, and this runs every frame
    cx = np.minimum((uv[:, 0] / cs).astype(np.int64), gxo - 1)
    cy = np.minimum((uv[:, 1] / cs).astype(np.int64), gy[octave] - 1)
    cell = (np.cumsum(gx * gy) - gx * gy)[octave] + cy * gxo + cx  # level-offset cell ids
    order, rank_o = _rank_within(cell, np.arange(n), response)
    rank = np.empty(n, np.int64)
    rank[order] = rank_o
    keep = (rank < np.maximum(1, want // (gx * gy))[octave]) | (n_lv <= want)[octave]
    n_more = want - np.bincount(octave[keep], minlength=L)[:L]
    rest = np.flatnonzero(~keep)
    if rest.size and (n_more > 0).any():  # fill what empty cells left with the level's strongest
        o, r = _rank_within(octave, rest, response)
        keep[o[r < np.maximum(n_more, 0)[octave[o]]]] = True
    if (n_more < 0).any():  # more cells than budget: the strongest quota-holders stay
        kk = np.flatnonzero(keep & (n_more < 0)[octave])
        o, r = _rank_within(octave, kk, response)
        keep[o[r >= want[octave[o]]]] = False
    return np.flatnonzero(keep)


def _pixel_index(x: np.ndarray, size: int) -> np.ndarray:
    """Nearest pixel index of coordinates x (N,) inside [0, size) (np.clip is slow on small arrays)."""
    return np.minimum(np.maximum(np.rint(x).astype(np.int64), 0), size - 1)


def sample_depth(depth_m: np.ndarray, uv: np.ndarray, d_min: float, d_max: float) -> np.ndarray:
    """Depth at the nearest pixel of each uv (N,2); outside [d_min, d_max] -> 0. Returns (N,)."""
    h, w = depth_m.shape
    u = _pixel_index(uv[:, 0], w)
    v = _pixel_index(uv[:, 1], h)
    d = depth_m[v, u].astype(np.float64)
    return np.where((d >= d_min) & (d <= d_max), d, 0.0)


class OrbExtractor:
    """Owns the cv2.ORB objects (not thread-safe: one extractor per tracker thread)."""

    def __init__(self, cfg: FeatureConfig):
        self.cfg = cfg
        self._orb = make_orb(cfg)
        # FAST's cost grows with the pixels passing its first test: a high threshold is ~2x
        # cheaper on textured images; a frame it leaves short is detected again at the low one
        # (ORB-SLAM's iniThFAST / minThFAST, per frame here rather than per cell).
        self._orb_low = make_orb(cfg, cfg.min_fast_threshold) if cfg.min_fast_threshold < cfg.fast_threshold else None
        # Start at the low threshold after a short frame, and go back up once the low run shows
        # enough corners scoring above the high one (FAST scores are the responses with
        # fast_score): a low-texture sequence pays one detection per frame, not two.
        self._low_next = False
        self.n_low_threshold = 0  # frames detected at the low threshold (reported by bench)

    def extract(self, gray: np.ndarray, depth_m: np.ndarray, dynamic: np.ndarray | None) -> Features:
        """gray (H,W) uint8, depth_m (H,W) float32, dynamic (H,W) bool or None -> Features."""
        check_array("gray", gray, (None, None), np.uint8)
        h, w = gray.shape
        if dynamic is not None:
            check_array("dynamic", dynamic, (h, w), np.bool_)
        low = self._orb_low is not None and self._low_next
        uv, octave, resp, desc = self._detect(self._orb_low if low else self._orb, gray, dynamic)
        if not low and self._orb_low is not None and uv.shape[0] < self.cfg.n_features:
            uv, octave, resp, desc = self._detect(self._orb_low, gray, dynamic)
            low = True
        if low:
            self.n_low_threshold += 1
            self._low_next = not (self.cfg.fast_score and
                                  int((resp >= self.cfg.fast_threshold).sum()) >= self.cfg.n_features)
        idx = retain_per_level(uv, resp, octave, w, h, self.cfg)
        # np.take: row gathers several times cheaper than fancy indexing of 2-D arrays
        uv, octave, resp, desc = np.take(uv, idx, axis=0), octave[idx], resp[idx], np.take(desc, idx, axis=0)
        depth = sample_depth(depth_m, uv, self.cfg.depth_min_m, self.cfg.depth_max_m)
        return Features(uv, octave, resp, desc, depth)

    def _detect(self, orb: cv2.ORB, gray: np.ndarray, dynamic: np.ndarray | None):
        """One detectAndCompute (one pyramid) on the oversampled set, dynamic keypoints dropped.
        -> uv (N,2), octave (N,), response (N,), desc (N,32) of the static keypoints.

        Keeping rows of one detectAndCompute is cheaper than detect + compute on the kept
        subset (that builds and blurs the pyramid twice)."""
        h, w = gray.shape
        n_detect = int(self.cfg.n_features * self.cfg.oversample)
        det_mask = None
        if dynamic is not None:
            if self.cfg.mask_to_detector:
                det_mask = np.logical_not(dynamic).view(np.uint8)  # 1 = static: ORB reads nonzero as allowed
            else:  # ask for more, so that about n_detect are static once the dynamic ones go
                static = 1.0 - np.count_nonzero(dynamic) / dynamic.size
                n_detect = int(n_detect / max(static, 0.25))
        orb.setMaxFeatures(n_detect)
        kps, desc = orb.detectAndCompute(gray, det_mask)
        if not kps or desc is None:
            return np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros((0, 32), np.uint8)
        uv = cv2.KeyPoint_convert(kps).astype(np.float64).reshape(-1, 2)
        octave = np.fromiter((k.octave for k in kps), np.int64, len(kps))
        resp = np.fromiter((k.response for k in kps), np.float32, len(kps))
        if dynamic is not None:  # the keypoint's own pixel must be static
            ok = np.flatnonzero(~dynamic[_pixel_index(uv[:, 1], h), _pixel_index(uv[:, 0], w)])
            uv, octave, resp, desc = np.take(uv, ok, axis=0), octave[ok], resp[ok], np.take(desc, ok, axis=0)
        return uv, octave, resp, desc
