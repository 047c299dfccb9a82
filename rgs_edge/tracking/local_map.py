"""The tracker's map: map points (struct of arrays), keyframes, and the pure upkeep rules.

Map points are rows of growing arrays, addressed by integer id (never reused; culled points are
flagged `good = False`), so selecting, projecting and counting stay vectorised. A keyframe keeps
its features and, per keypoint, the id of the map point it observes (-1 = none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgs_edge.core.geometry import backproject, invert_T
from rgs_edge.tracking.config import LocalMapConfig
from rgs_edge.tracking.features import Features


class MapPoints:
    """Growing arrays, one row per point id. Owned by the tracker thread."""

    _FIELDS = {"p_w": ((3,), np.float64), "desc": ((32,), np.uint8), "ref_kf": ((), np.int64),
               "ref_dist": ((), np.float64), "ref_octave": ((), np.int64), "n_visible": ((), np.int64),
               "n_found": ((), np.int64), "n_kf_obs": ((), np.int64), "created_kf": ((), np.int64),
               "good": ((), np.bool_)}

    def __init__(self, capacity: int = 4096):
        self.n = 0
        for name, (shape, dt) in self._FIELDS.items():
            setattr(self, name, np.zeros((capacity,) + shape, dt))

    def _grow(self, need: int) -> None:
        cap = self.p_w.shape[0]
        if need <= cap:
            return
        new_cap = max(need, 2 * cap)
        for name in self._FIELDS:
            old = getattr(self, name)
            arr = np.zeros((new_cap,) + old.shape[1:], old.dtype)
            arr[: self.n] = old[: self.n]
            setattr(self, name, arr)

    def add(self, p_w: np.ndarray, desc: np.ndarray, ref_kf: int, ref_dist: np.ndarray,
            ref_octave: np.ndarray) -> np.ndarray:
        """Append K points: p_w (K,3), desc (K,32), ref_dist (K,), ref_octave (K,) -> ids (K,)."""
        k = p_w.shape[0]
        self._grow(self.n + k)
        ids = np.arange(self.n, self.n + k)
        self.p_w[ids], self.desc[ids] = p_w, desc
        self.ref_kf[ids], self.created_kf[ids] = ref_kf, ref_kf
        self.ref_dist[ids], self.ref_octave[ids] = ref_dist, ref_octave
        self.n_visible[ids], self.n_found[ids], self.n_kf_obs[ids] = 1, 1, 1
        self.good[ids] = True
        self.n += k
        return ids


@dataclass
class KeyframeData:
    """A keyframe inside the tracker. T_cw is refined in place by local BA and loop closing."""

    kf_id: int
    frame_id: int
    t_sensor_s: float
    T_cw: np.ndarray
    feats: Features
    point_ids: np.ndarray  # (N,) per keypoint: observed map point id, -1 = none
    tracked_ids: np.ndarray  # point ids tracked (inliers) when it became a keyframe: N_k's set
    # culled as redundant (kf_culling.py): features and observations are freed, the entry stays
    # so kf indices (points' ref_kf, loop edges, jobs in flight) keep their meaning
    culled: bool = False

    @property
    def T_wc(self) -> np.ndarray:
        return invert_T(self.T_cw)

    def release(self) -> None:
        """Mark culled and free what a culled keyframe no longer needs (its features and
        observations: the bulk of a keyframe's memory)."""
        self.culled = True
        # one shared empty set (zero-size arrays hold nothing to alias): a long run culls
        # thousands of keyframes
        self.feats = _NO_FEATURES
        self.point_ids = self.tracked_ids = _NO_IDS


_NO_IDS = np.zeros(0, np.int64)
_NO_FEATURES = Features(np.zeros((0, 2)), _NO_IDS, np.zeros(0, np.float32), np.zeros((0, 32), np.uint8), np.zeros(0))


def alive_indices(kfs: list[KeyframeData]) -> np.ndarray:
    """(A,) int64 indices of the keyframes not culled, oldest first."""
    return np.array([i for i, kf in enumerate(kfs) if not kf.culled], np.int64)


def compact_points(pts: MapPoints, kfs: list[KeyframeData], min_capacity: int = 4096) -> np.ndarray:
    """Drop bad points from the table and renumber the good ones 0..G-1 in order (the table's
    memory is given back); keyframes' observations of bad points become -1. Returns the remap
    (old id -> new id, -1 = dropped), shape (old n,), for the caller's other id holders."""
    n = pts.n
    keep = pts.good[:n].copy()
    remap = np.full(n, -1, np.int64)
    remap[keep] = np.arange(int(keep.sum()))
    g = int(keep.sum())
    cap = max(min_capacity, 2 * g)
    for name in MapPoints._FIELDS:
        old = getattr(pts, name)
        arr = np.zeros((cap,) + old.shape[1:], old.dtype)
        arr[:g] = old[:n][keep]
        setattr(pts, name, arr)
    pts.n = g
    for kf in kfs:
        if kf.culled:
            continue
        obs = kf.point_ids >= 0
        kf.point_ids[obs] = remap[kf.point_ids[obs]]
        t = remap[kf.tracked_ids]
        kf.tracked_ids = t[t >= 0]
    return remap


def cull_points(pts: MapPoints, current_kf: int, cfg: LocalMapConfig) -> int:
    """Flag bad points (ORB-SLAM's MapPointCulling). Returns how many were newly culled.

    Bad: found/visible < cull_found_ratio once visible >= cull_min_visible, or seen by fewer than
    cull_min_kf_obs keyframes cull_after_kfs keyframes after creation.
    """
    n = pts.n
    good = pts.good[:n]
    ratio = pts.n_found[:n] / np.maximum(pts.n_visible[:n], 1)
    bad = (pts.n_visible[:n] >= cfg.cull_min_visible) & (ratio < cfg.cull_found_ratio)
    bad |= ((current_kf - pts.created_kf[:n]) >= cfg.cull_after_kfs) & (pts.n_kf_obs[:n] < cfg.cull_min_kf_obs)
    newly = good & bad
    pts.good[:n] &= ~bad
    return int(newly.sum())


def depth_edge_ok(depth_m: np.ndarray, uv: np.ndarray, rel: float) -> np.ndarray:
    """(N,) bool: the 3x3 depth neighbourhood of each keypoint is valid and flat within rel * d.

    A point on a depth discontinuity would be placed between foreground and background.
    """
    h, w = depth_m.shape
    u = np.clip(np.rint(uv[:, 0]).astype(np.int64), 1, w - 2)
    v = np.clip(np.rint(uv[:, 1]).astype(np.int64), 1, h - 2)
    offs = np.array([-1, 0, 1])
    patch = depth_m[(v[:, None, None] + offs[None, :, None]), (u[:, None, None] + offs[None, None, :])]
    patch = patch.reshape(-1, 9)
    d = patch[:, 4]
    return (patch.min(1) > 0) & ((patch.max(1) - patch.min(1)) <= rel * np.maximum(d, 1e-6))


def new_point_candidates(feats: Features, point_ids: np.ndarray, depth_m: np.ndarray,
                         cfg: LocalMapConfig) -> np.ndarray:
    """Keypoint indices to turn into map points: unmatched, valid flat depth, nearest first."""
    cand = np.flatnonzero((point_ids < 0) & (feats.depth_m > 0))
    if cand.size == 0:
        return cand
    cand = cand[depth_edge_ok(depth_m, feats.uv[cand], cfg.depth_edge_rel)]
    cand = cand[np.argsort(feats.depth_m[cand], kind="stable")]  # close points are the precise ones
    return cand[: cfg.max_new_points]


def fuse_by_projection(uv_proj: np.ndarray, z_proj: np.ndarray, point_desc: np.ndarray, feats: Features,
                       radius_px: float, depth_rel: float, max_hamming: int):
    """Pair projected map points with a keyframe's keypoints (those with depth) that they land
    on at a consistent depth and descriptor distance: a looser, geometric second chance after
    tracking. The caller links pairs whose keypoint is unmatched and merges a point into the one
    its keypoint already observes (duplicates would split later frames' matches between copies).

    uv_proj (M,2), z_proj (M,) of candidate points at the keyframe pose; point_desc (M,32).
    Returns (point idx (L,), kp idx (L,)), each keypoint at most once (closest descriptor).
    """
    from scipy.spatial import cKDTree

    from rgs_edge.tracking.matching import hamming, unique_by_keypoint

    kp_d = np.flatnonzero(feats.depth_m > 0)
    if uv_proj.shape[0] == 0 or kp_d.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    _, nn = cKDTree(feats.uv[kp_d]).query(uv_proj, k=1, distance_upper_bound=radius_px)
    j = np.flatnonzero(nn < kp_d.size)
    kp = kp_d[nn[j]]
    z_kp = feats.depth_m[kp]
    ok = np.abs(z_proj[j] - z_kp) <= depth_rel * z_kp
    j, kp = j[ok], kp[ok]
    dist = hamming(point_desc[j], feats.desc[kp])
    ok = dist <= max_hamming
    j, kp, _ = unique_by_keypoint(j[ok], kp[ok], dist[ok])
    return j, kp


def merge_points(pts: MapPoints, kfs: list, dup: np.ndarray, keep: np.ndarray) -> None:
    """Replace points dup (D,) by keep (D,) in every keyframe's observations; dup become bad."""
    if dup.size == 0:
        return
    remap = np.arange(pts.n)
    remap[dup] = keep
    for kf in kfs:
        obs = kf.point_ids >= 0
        kf.point_ids[obs] = remap[kf.point_ids[obs]]
    pts.n_kf_obs[keep] += pts.n_kf_obs[dup]
    pts.n_visible[keep] += pts.n_visible[dup]
    pts.n_found[keep] += pts.n_found[dup]
    pts.good[dup] = False


def create_points(pts: MapPoints, kf: KeyframeData, cand: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Back-project keyframe keypoints `cand` with their depth into new map points; returns ids."""
    f = kf.feats
    p_c = backproject(f.uv[cand, 0], f.uv[cand, 1], f.depth_m[cand], K)
    T_wc = kf.T_wc
    p_w = p_c @ T_wc[:3, :3].T + T_wc[:3, 3]
    ids = pts.add(p_w, f.desc[cand], kf.kf_id, np.linalg.norm(p_c, axis=1), f.octave[cand])
    kf.point_ids[cand] = ids
    return ids


def select_local_kfs(centres_w: np.ndarray, axes_w: np.ndarray, covis_counts: np.ndarray,
                     cur_centre_w: np.ndarray, cur_axis_w: np.ndarray, cfg: LocalMapConfig) -> np.ndarray:
    """Indices of the local keyframes: the n_recent newest, then the most covisible (counts of the
    last frame's matches per keyframe), then nearby ones looking the same way; max_local_kfs.

    centres_w (K,3), axes_w (K,3) unit optical axes, covis_counts (K,) int.
    """
    k = centres_w.shape[0]
    chosen: list[int] = list(range(max(0, k - cfg.n_recent_kfs), k))
    for i in np.argsort(-covis_counts, kind="stable"):
        if covis_counts[i] <= 0 or len(chosen) >= cfg.max_local_kfs:
            break
        if i not in chosen:
            chosen.append(int(i))
    if len(chosen) < cfg.max_local_kfs:
        dist = np.linalg.norm(centres_w - cur_centre_w, axis=1)
        cos = axes_w @ cur_axis_w
        near = (dist < cfg.near_kf_dist_m) & (cos > np.cos(np.radians(cfg.near_kf_angle_deg)))
        for i in np.flatnonzero(near)[np.argsort(dist[near], kind="stable")]:
            if len(chosen) >= cfg.max_local_kfs:
                break
            if i not in chosen:
                chosen.append(int(i))
    return np.array(sorted(chosen), np.int64)
