"""Keyframe culling: which local keyframes are redundant (pure), after ORB-SLAM3's
LocalMapping::KeyFrameCulling.

A keyframe is redundant when at least `redundant_ratio` of its map points with depth are each
observed by `min_observers` other keyframes at an octave no coarser than its own +
`octave_tolerance`: those keyframes already constrain everything it sees, at its precision or
better. Candidates are decided one after the other, and a culled keyframe's observations no
longer count for the next ones (two keyframes that only cover each other are not both culled).
The tracker (orb_tracker.py) removes the keyframes found here: see OrbTracker._cull_keyframes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.tracking.config import CullingConfig


@dataclass(frozen=True, slots=True)
class PooledObservations:
    """Observations of good map points by a set of keyframes, one row each (O,):
    kf (kf index), pid (map point id), octave, has_depth (bool)."""

    kf: np.ndarray
    pid: np.ndarray
    octave: np.ndarray
    has_depth: np.ndarray

    def __post_init__(self):
        n = self.kf.shape[0]
        for name in ("kf", "pid", "octave", "has_depth"):
            check_array(f"culling observations {name}", getattr(self, name), (n,))


def redundant_keyframes(obs: PooledObservations, candidates: np.ndarray,
                        cfg: CullingConfig) -> list[tuple[int, int]]:
    """-> [(culled kf index, parent kf index)] in decision order. The parent is the remaining
    keyframe of the pool sharing most of the culled one's points (its frames are re-anchored
    there). candidates (C,) kf indices, checked in order; a candidate without a point with depth
    is not culled (nothing says it is redundant)."""
    if obs.kf.shape[0] == 0:
        return []
    # one row per (point, keyframe): a keypoint pair seeing the same point counts once, finest octave
    order = np.lexsort((obs.octave, obs.kf, obs.pid))
    kf, pid, octv, dep = obs.kf[order], obs.pid[order], obs.octave[order], obs.has_depth[order]
    first = np.ones(kf.size, bool)
    first[1:] = (pid[1:] != pid[:-1]) | (kf[1:] != kf[:-1])
    kf, pid, octv, dep = kf[first], pid[first], octv[first], dep[first]
    alive = np.ones(kf.size, bool)
    span = int(octv.max(initial=0)) + cfg.octave_tolerance + 2  # key = pid * span + octave
    out: list[tuple[int, int]] = []
    for c in np.asarray(candidates, np.int64):
        mine = alive & (kf == c)
        pts = mine & dep
        n_pts = int(pts.sum())
        if n_pts == 0:
            continue
        others = alive & (kf != c)
        key = np.sort(pid[others] * span + octv[others])
        p, o = pid[pts], octv[pts]
        lo = np.searchsorted(key, p * span, "left")
        hi = np.searchsorted(key, p * span + np.minimum(o + cfg.octave_tolerance, span - 1), "right")
        n_redundant = int(((hi - lo) >= cfg.min_observers).sum())
        if n_redundant < cfg.redundant_ratio * n_pts:
            continue
        shared = others & np.isin(pid, pid[mine])
        if not shared.any():
            continue
        kfs_sh, counts = np.unique(kf[shared], return_counts=True)
        out.append((int(c), int(kfs_sh[np.argmax(counts)])))
        alive &= kf != c
    return out
