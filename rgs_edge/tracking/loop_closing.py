"""Loop detection (descriptor similarity of non-neighbour keyframes + PnP-RANSAC verification)
and correction (pose graph over all keyframes, then map points moved with their keyframe).

Candidates are old keyframes (kf id gap) only, checked every few keyframes. Their similarity is
the count of Lowe-ratio matches between the new keyframe's descriptors and each candidate's;
that brute-force match is the cost, so it runs on a few candidates: the best-ranked of all old
keyframes by a bag-of-binary-words index (loop_index.py, `loop.candidates: index`), or an even
subsample of them (`subsample`, the older scheme: a loop with a keyframe between the samples is
missed).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from rgs_edge.core.geometry import invert_T, invert_T_batch, rotation_angle_deg
from rgs_edge.tracking import guards
from rgs_edge.tracking.config import TrackerConfig
from rgs_edge.tracking.local_map import KeyframeData, MapPoints, alive_indices
from rgs_edge.tracking.loop_index import KeyframeIndex
from rgs_edge.tracking.matching import match_bruteforce
from rgs_edge.tracking.pose_graph import Edge, optimize_pose_graph
from rgs_edge.tracking.relocalization import pose_from_keyframe

log = logging.getLogger(__name__)


def loop_candidates(alive: np.ndarray | int, new_kf: int, min_gap: int, cap: int) -> np.ndarray:
    """Indices of keyframes old enough to close a loop with new_kf, evenly subsampled to cap.
    alive: (A,) indices of the keyframes not culled (the loop database), or a keyframe count
    (all of them)."""
    alive = np.arange(alive) if np.isscalar(alive) else np.asarray(alive, np.int64)
    old = alive[alive <= new_kf - min_gap]
    if old.size > cap:
        old = old[np.linspace(0, old.size - 1, cap).round().astype(int)]
    return old


def correct_points(points: MapPoints, T_wc_old: np.ndarray, T_wc_new: np.ndarray) -> None:
    """Move each map point with its reference keyframe: p <- T_wc_new[ref] T_cw_old[ref] p."""
    move_points(points, T_wc_new @ invert_T_batch(T_wc_old))


def move_points(points: MapPoints, C: np.ndarray) -> None:
    """Move each map point by its reference keyframe's world-frame correction C (K,4,4), one
    per keyframe index: p <- C[ref] p."""
    n = points.n
    ref = points.ref_kf[:n]
    points.p_w[:n] = np.einsum("nij,nj->ni", C[ref, :3, :3], points.p_w[:n]) + C[ref, :3, 3]


@dataclass(frozen=True, slots=True)
class LoopScoreJob:
    """Descriptor scoring of loop candidates for one new keyframe: the expensive half of loop
    detection (one brute-force match per candidate, ~10 ms each at 1000 features on this CPU),
    on immutable inputs only (keyframe descriptors never change), so it can run on the local
    mapping thread. new_kf (kf index); cands (C,) kf indices; descs: the new keyframe's (N,32)
    then each candidate's descriptors; ratio, max_hamming of the matching."""

    new_kf: int
    cands: np.ndarray
    desc_new: np.ndarray
    desc_cands: tuple[np.ndarray, ...]
    ratio: float
    max_hamming: int


def score_loop_candidates(job: LoopScoreJob) -> np.ndarray:
    """Pure: ratio-test match counts (C,) of the new keyframe against each candidate."""
    return np.array([match_bruteforce(job.desc_new, d, job.ratio, job.max_hamming)[0].size
                     for d in job.desc_cands], np.int64)


@dataclass(frozen=True, slots=True)
class PoseGraphJob:
    """A verified loop's pose graph, built on the tracker thread from the keyframe poses of that
    moment and solved anywhere (solve_pose_graph is pure; the local mapping thread runs it in
    thread mode, as ORB-SLAM's loop-closing thread does): ~150 ms for 100 keyframes on this CPU.
    kf_idx, best: the loop's keyframes (kf indices); alive (A,) kf indices of the graph's nodes;
    T_wc_old (A,4,4) their poses then; edges: the chain, then every loop edge, the new one
    last (node indices); loop_edge: the new loop in kf indices (kept once applied);
    correction_m: the loop keyframe's disagreement (for the log)."""

    kf_idx: int
    best: int
    alive: np.ndarray
    T_wc_old: np.ndarray
    edges: tuple[Edge, ...]
    loop_edge: Edge
    correction_m: float


@dataclass(frozen=True, slots=True)
class PoseGraphResult:
    """The solved poses (A,4,4) of a PoseGraphJob's nodes, or why the solver gave none."""

    T_wc_new: np.ndarray | None
    problem: str | None = None


def solve_pose_graph(job: PoseGraphJob) -> PoseGraphResult:
    """Pure: the optimised node poses; a solver failure on these inputs (scipy refuses
    non-finite residuals) is a result to refuse, not an error of the thread running it."""
    try:
        return PoseGraphResult(optimize_pose_graph(job.T_wc_old, list(job.edges), fixed=0))
    except (ValueError, np.linalg.LinAlgError) as e:
        return PoseGraphResult(None, f"pose graph solver: {type(e).__name__}: {e}")


class LoopCloser:
    """Keeps the accepted loop edges (they stay in every later pose graph). Tracker-thread only.

    n_rejected: loop closures refused by the numerical guards (non-finite or non-rigid inputs
    or results, a solver failure, or a correction inconsistent with the loop constraint); the
    map is left as it was and the loop edge is not kept."""

    def __init__(self, cfg: TrackerConfig):
        self.cfg = cfg
        self.loop_edges: list[Edge] = []  # kf indices (i, j); those keyframes are never culled
        self.n_rejected = 0
        self.last_rejection: str | None = None
        cl = cfg.loop
        self.index = KeyframeIndex(cl.index_bits, cl.index_tables) if cl.candidates == "index" else None
        self._n_indexed = 0  # keyframes of the list already seen by _index_new
        self._in_flight: PoseGraphJob | None = None  # made by graph_job, not yet applied

    def forget_keyframe(self, kf_id: int) -> None:
        """Drop a keyframe removed from the map from the candidate index."""
        if self.index is not None:
            self.index.remove(kf_id)

    def _index_new(self, kfs: list[KeyframeData]) -> None:
        """Index the keyframes added since the last call (kfs only grows: a culled keyframe
        stays in it as a tombstone)."""
        for kf in kfs[self._n_indexed:]:
            if not kf.culled:
                self.index.add(kf.kf_id, kf.feats.desc)
        self._n_indexed = len(kfs)

    def candidates(self, kfs: list[KeyframeData]) -> np.ndarray:
        """Indices into kfs of the old keyframes (not culled) whose descriptors are matched
        against the newest's."""
        cl = self.cfg.loop
        new = kfs[-1]
        alive = alive_indices(kfs)
        if self.index is None:
            return loop_candidates(alive, new.kf_id, cl.min_kf_gap, cl.max_candidates)
        ids = np.fromiter((kfs[i].kf_id for i in alive), np.int64, alive.size)
        old = np.flatnonzero(ids <= new.kf_id - cl.min_kf_gap)
        if old.size == 0:
            return old
        best = self.index.best(new.feats.desc, ids[old], cl.verify_candidates)
        return alive[old[np.searchsorted(ids[old], best)]]  # kf ids grow along kfs

    def pinned(self) -> set[int]:
        """Keyframe indices in an accepted loop edge or in the loop whose graph is being solved:
        culling keeps them (the edge needs both)."""
        edges = self.loop_edges + ([self._in_flight.loop_edge] if self._in_flight is not None else [])
        return {k for e in edges for k in (e.i, e.j)}

    def score_job(self, kfs: list[KeyframeData]) -> LoopScoreJob | None:
        """The scoring job of the newest keyframe, or None when it is not checked (too few old
        keyframes, or not one of every loop.every_n_kfs)."""
        cl = self.cfg.loop
        new = kfs[-1]
        if self.index is not None:
            self._index_new(kfs)
        if new.kf_id % cl.every_n_kfs != 0:
            return None
        cands = self.candidates(kfs)
        if cands.size == 0:
            return None
        return LoopScoreJob(len(kfs) - 1, cands, new.feats.desc, tuple(kfs[c].feats.desc for c in cands),
                            self.cfg.matching.fallback_ratio, self.cfg.matching.max_hamming)

    def verify(self, kfs: list[KeyframeData], points: MapPoints, K: np.ndarray, job: LoopScoreJob,
               scores: np.ndarray):
        """-> (candidate index, T_cw of job's keyframe from the candidate's points) or None."""
        cl = self.cfg.loop
        if scores.size == 0 or scores.max() < cl.min_score:
            return None
        best = int(job.cands[np.argmax(scores)])
        T_cw, n_inl = pose_from_keyframe(kfs[job.new_kf].feats, kfs[best], points, K, self.cfg)
        if T_cw is None or n_inl < cl.min_inliers:
            return None
        return best, T_cw

    def detect(self, kfs: list[KeyframeData], points: MapPoints, K: np.ndarray):
        """Score and verify inline. -> (candidate index, T_cw of the newest keyframe) or None."""
        job = self.score_job(kfs)
        return None if job is None else self.verify(kfs, points, K, job, score_loop_candidates(job))

    def maybe_close(self, kfs: list[KeyframeData], points: MapPoints, K: np.ndarray) -> bool:
        """Detect a loop at the newest keyframe and close it (inline). True when corrected."""
        found = self.detect(kfs, points, K)
        return found is not None and self.close(kfs, points, len(kfs) - 1, *found)

    def close(self, kfs: list[KeyframeData], points: MapPoints, kf_idx: int, best: int,
              T_cw_loop: np.ndarray) -> bool:
        """If the drift the loop reveals at keyframe kf_idx is worth it, optimise the pose graph
        and move keyframes and points, inline (graph_job, solve_pose_graph, apply). Returns True
        when a correction was applied; a correction the guards refuse changes nothing and is
        counted in n_rejected."""
        job = self.graph_job(kfs, kf_idx, best, T_cw_loop)
        return job is not None and self.apply(kfs, points, job, solve_pose_graph(job))

    def graph_job(self, kfs: list[KeyframeData], kf_idx: int, best: int,
                  T_cw_loop: np.ndarray) -> PoseGraphJob | None:
        """The pose graph of a verified loop at keyframe kf_idx (candidate best, T_cw_loop its
        pose from the candidate's points), from the keyframe poses now; None when the drift is
        too small to correct or the guards refuse the inputs (counted in n_rejected). Until
        apply() takes it, its two keyframes are pinned against culling and no other job is made."""
        if self._in_flight is not None:
            return None
        new = kfs[kf_idx]
        why = guards.rigid_problem(T_cw_loop, "loop pose")
        if why is not None:
            return self._refuse(kf_idx, best, why)
        dT = T_cw_loop @ new.T_wc
        correction_m = float(np.linalg.norm(dT[:3, 3]))
        if correction_m < self.cfg.loop.min_correction_m and rotation_angle_deg(dT[:3, :3]) < 0.5:
            return None
        # the graph holds the keyframes not culled (culling never removes one in a loop edge,
        # and the chain edges re-link over the gaps a culled keyframe leaves)
        alive = alive_indices(kfs)
        node = np.full(len(kfs), -1, np.int64)
        node[alive] = np.arange(alive.size)
        why = guards.rigid_problem(np.stack([kfs[i].T_cw for i in alive]), "keyframe poses")
        if why is not None:
            return self._refuse(kf_idx, best, why)
        T_wc_old = np.stack([kfs[i].T_wc for i in alive])
        edges = [Edge(a, a + 1, kfs[alive[a]].T_cw @ T_wc_old[a + 1]) for a in range(alive.size - 1)]
        loop_edge = Edge(best, kf_idx, kfs[best].T_cw @ invert_T(T_cw_loop))
        loops = self.loop_edges + [loop_edge]
        if (node[[e.i for e in loops]] < 0).any() or (node[[e.j for e in loops]] < 0).any():
            return self._refuse(kf_idx, best, "a loop edge names a culled keyframe")
        all_edges = edges + [Edge(int(node[e.i]), int(node[e.j]), e.T_i_j, e.weight) for e in loops]
        why = guards.edges_problem(
            alive.size, np.array([e.i for e in all_edges]), np.array([e.j for e in all_edges]),
            np.stack([e.T_i_j for e in all_edges]), np.array([e.weight for e in all_edges]))
        if why is not None:
            return self._refuse(kf_idx, best, why)
        self._in_flight = PoseGraphJob(kf_idx, best, alive, T_wc_old, tuple(all_edges), loop_edge, correction_m)
        return self._in_flight

    def apply(self, kfs: list[KeyframeData], points: MapPoints, job: PoseGraphJob, res: PoseGraphResult) -> bool:
        """Move keyframes and points by the solved graph (tracker thread). Each node's
        correction (new pose . old pose^-1) is applied to its pose now, so a keyframe refined
        since the job was built keeps its refinement; keyframes added since follow the newest
        node's correction (they were tracked against it), and every point moves with its
        reference keyframe. True when applied; a refused result changes nothing."""
        self._in_flight = None
        why = res.problem or guards.rigid_problem(res.T_wc_new, "optimised keyframe poses") or self._inconsistent(
            job.T_wc_old, res.T_wc_new, job.edges[-1])
        if why is None and (kfs[job.kf_idx].culled or kfs[job.best].culled):
            why = "a loop keyframe was culled while its graph was solved"
        if why is not None:
            return self._reject(job.kf_idx, job.best, why)
        self.loop_edges.append(job.loop_edge)
        C_node = res.T_wc_new @ invert_T_batch(job.T_wc_old)
        C = np.broadcast_to(np.eye(4), (len(kfs), 4, 4)).copy()
        C[job.alive] = C_node
        C[job.alive[-1] + 1:] = C_node[-1]
        culled = np.fromiter((kf.culled for kf in kfs), bool, len(kfs))
        C[culled] = np.eye(4)  # tombstones: their frames and points follow their parents
        for i in np.flatnonzero(~culled):
            kfs[i].T_cw = invert_T(C[i] @ kfs[i].T_wc)
        move_points(points, C)
        log.info("loop closed: kf %d <-> kf %d, correction %.3f m", kfs[job.kf_idx].kf_id, job.best, job.correction_m)
        return True

    def _inconsistent(self, T_wc_old: np.ndarray, T_wc_new: np.ndarray, loop: Edge) -> str | None:
        """Why the optimised poses do not carry out the loop constraint (None: they do): the
        loop edge must be met to within loop.max_residual_ratio of its disagreement before
        (plus 1 cm / 1 deg), and no keyframe may move more than loop.max_shift_ratio times
        that disagreement (plus 5 cm): a graph that "solves" by flinging poses away is refused."""
        cl = self.cfg.loop
        before_m, before_deg = guards.constraint_error(T_wc_old, loop.i, loop.j, loop.T_i_j)
        after_m, after_deg = guards.constraint_error(T_wc_new, loop.i, loop.j, loop.T_i_j)
        if after_m > cl.max_residual_ratio * before_m + 0.01 or after_deg > cl.max_residual_ratio * before_deg + 1.0:
            return (f"loop constraint not met after optimisation ({after_m:.3f} m / {after_deg:.2f} deg, "
                    f"was {before_m:.3f} m / {before_deg:.2f} deg)")
        # a rotation disagreement moves far keyframes by (distance x angle)
        extent_m = float(np.linalg.norm(T_wc_old[:, :3, 3] - T_wc_old[loop.j, :3, 3], axis=1).max())
        drift_m = before_m + extent_m * np.radians(before_deg)
        shift = max(float(np.linalg.norm(a[:3, 3] - b[:3, 3])) for a, b in zip(T_wc_old, T_wc_new))
        if shift > cl.max_shift_ratio * drift_m + 0.05:
            return f"a keyframe moved {shift:.3f} m for a loop disagreement of {before_m:.3f} m / {before_deg:.2f} deg"
        return None

    def _refuse(self, kf_idx: int, best: int, why: str) -> None:
        self._reject(kf_idx, best, why)

    def _reject(self, kf_idx: int, best: int, why: str) -> bool:
        self.n_rejected += 1
        self.last_rejection = why
        log.warning("loop closure kf %d <-> kf %d rejected: %s (map unchanged)", kf_idx, best, why)
        return False
