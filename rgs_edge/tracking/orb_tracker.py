"""OrbTracker: the masked ORB RGB-D tracker (stateful shell over the pure pieces of this package).

Per frame: ORB (dynamic pixels dropped) -> constant-velocity prediction -> projection-guided
matching against the local map -> PnP-RANSAC -> robust (Huber) refinement -> (optionally,
pose.second_pass) a second matching pass at the refined pose -> keyframe rule. At a keyframe: new map points from depth, point
culling, windowed local BA, keyframe culling (kf_culling.py), loop detection and pose-graph
correction. Lost: relocalisation.

Thread ownership: every field is owned by the single thread that calls track() (and
final_trajectory / keyframe_poses / reset / close, which must come from that thread too).
Local BA runs either inline at the keyframe (`tracker.local_ba.mode: inline`: deterministic,
the keyframe's frame pays ~100 ms) or on the LocalBAWorker thread (`thread`, the default: the
job is cut from the map here, solved there on copies, and applied here at the start of a later
track(); see local_mapping.py). Loop closing follows the same mode: its expensive parts (the
descriptor matching of the loop candidates, then a verified loop's pose-graph solve on a
snapshot of the keyframe poses) run on the worker in thread mode; verification and applying
the correction, which read and rewrite the map, always run here. No map state is shared, so
the map needs no lock.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.core.geometry import invert_T, project, rotation_angle_deg
from rgs_edge.core.spans import span
from rgs_edge.core.types import Frame, Intrinsics, Mask, Pose, TrackResult, TrackState
from rgs_edge.errors import ShapeError
from rgs_edge.tracking import ba_kernels, guards
from rgs_edge.tracking.config import TrackerConfig
from rgs_edge.tracking.features import Features, OrbExtractor, keyframe_keypoints
from rgs_edge.tracking.frame_poses import FramePoses
from rgs_edge.tracking.keyframe_policy import KeyframeStats, need_keyframe
from rgs_edge.tracking.local_ba import (LocalBAJob, apply_local_ba, build_local_ba, job_problem, result_problem,
                                        run_local_ba)
from rgs_edge.tracking.kf_culling import PooledObservations, redundant_keyframes
from rgs_edge.tracking.local_map import (KeyframeData, MapPoints, alive_indices, compact_points, create_points,
                                         cull_points, fuse_by_projection, merge_points, new_point_candidates,
                                         select_local_kfs)
from rgs_edge.tracking.local_mapping import LocalBAWorker
from rgs_edge.tracking.loop_closing import LoopCloser, LoopScoreJob, PoseGraphJob, PoseGraphResult
from rgs_edge.tracking.matching import match_projection, predict_octave
from rgs_edge.tracking.pose_guard import find_spike, resolved_better
from rgs_edge.tracking.pose_opt import MotionPrior, Observations, pnp_ransac, refine_best_start
from rgs_edge.tracking.relocalization import relocalize

log = logging.getLogger(__name__)


class _DueKeyframe(NamedTuple):
    """A keyframe track() decided on, waiting for upkeep() (see OrbTracker.upkeep)."""

    frame: Frame
    feats: Features
    T_cw: np.ndarray  # (4,4) the pose track() returned
    point_ids: np.ndarray  # (N,) map point per keypoint, -1 = none
    pt_ids: np.ndarray  # (M,) the tracked point ids


class OrbTracker:
    """`track(frame, mask) -> TrackResult`; `keyframe_poses()`, `final_trajectory()`; `reset()`."""

    def __init__(self, cfg: TrackerConfig, intrinsics: Intrinsics):
        self.cfg = cfg
        self.intrinsics = intrinsics
        self.K = intrinsics.K
        self._extractor = OrbExtractor(cfg.features)
        self._inv_sigma_lv = 1.0 / cfg.features.scale_factor ** np.arange(cfg.features.n_levels)
        # the local mapping thread (thread mode; it also scores loop candidates then)
        self._ba_worker = (LocalBAWorker(self.K, nice=cfg.local_ba.thread_nice)
                           if cfg.local_ba.mode == "thread" else None)
        if cfg.local_ba.enabled:
            ba_kernels.warm()  # compile/load now, not at the first keyframe
        self.reset()

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        if getattr(self, "_ba_worker", None) is not None:
            self._ba_worker.wait()  # a job cut from the old map: drop its result
        self._ba_pending = False  # a keyframe's BA is due but waits for the worker
        self._loop_pending = None  # a LoopScoreJob due (the newest keyframe's) waiting for the worker
        self._graph_pending: PoseGraphJob | None = None  # a verified loop's graph waiting for the worker
        self._pose_epoch = 0  # bumped when a loop rewrites keyframe poses: older BA jobs are stale
        self.n_ba_applied = 0
        self.n_ba_dropped = 0
        self.n_ba_rejected = 0  # local BA refused by the numerical guards (map left unchanged)
        self.n_pose_rejected = 0  # frame poses refused by the guards (non-finite / non-rigid solve)
        self.n_pose_guard = 0  # spikes re-solved without the region that pulled them (pose_guard)
        self.n_loop_checks = 0  # loop scorings done on the worker (thread mode)
        self.points = MapPoints()
        self.kfs: list[KeyframeData] = []
        self._frames = FramePoses()  # every tracked frame, relative to its reference keyframe
        self.n_kfs_culled = 0  # keyframes removed as redundant (kf_culling.py)
        self.n_points_compacted = 0  # times the point table was compacted
        self._T_cw_last: np.ndarray | None = None
        self._velocity: np.ndarray | None = None  # T_cw(t) @ T_cw(t-1)^-1
        self._ref_kf = -1  # index into kfs of the reference keyframe (the newest)
        self._last_matched_ids = np.zeros(0, np.int64)
        # (kp idx, residual (M,2) px) of the last solve's outliers
        self._last_outliers: tuple[np.ndarray, np.ndarray] | None = None
        self._lost_since: int | None = None
        # bumped whenever keyframes' observations or points' good flags change (keyframe
        # insertion, culling, BA/loop results): keys the local-point cache below
        self._map_epoch = 0
        self._local_cache: tuple[tuple, np.ndarray] | None = None
        self._kf_geom_cache: tuple[int, np.ndarray, np.ndarray] | None = None
        self._loop = LoopCloser(self.cfg)
        self.n_loops = 0
        self.n_relocalisations = 0
        # A keyframe decided by the last track() whose insertion waits for upkeep() (thread mode:
        # nothing in it changes the pose already returned)
        self._kf_due: _DueKeyframe | None = None

    def close(self) -> None:
        """Stop the local BA thread (idempotent). Results not collected yet are dropped: call
        final_trajectory() / keyframe_poses() first; the tracker can still be read afterwards."""
        if self._ba_worker is not None:
            self._ba_worker.close()

    def upkeep(self) -> None:
        """Insert the keyframe the last track() decided on, with its map upkeep (new points,
        point and keyframe culling, the local BA and loop hand-off to the worker). With local BA
        on its thread none of it changes the pose track() returned, so that pose goes out
        first and the tracker stage calls this after handing it on (as ORB-SLAM's tracking
        thread hands a keyframe to local mapping): the pose's latency no longer holds a
        keyframe's 10-30 ms of map work. Optional: track() and the readers do what is due first."""
        if self._kf_due is None:
            return
        due, self._kf_due = self._kf_due, None
        self._insert_keyframe(*due)

    def flush(self) -> None:
        """Insert a keyframe still due (upkeep), then wait for the local BA in flight (and the one
        due after it) and apply them."""
        self.upkeep()
        while self._ba_worker is not None and not self._ba_worker.closed and (
                self._ba_worker.busy or self._ba_pending or self._loop_pending is not None
                or self._graph_pending is not None):
            self._collect_ba(block=True)

    def counts(self) -> dict[str, int]:
        """Counters of the tracker's map upkeep for run.json (tracker thread)."""
        return {"keyframes": len(self.kfs) - self.n_kfs_culled, "keyframes_culled": self.n_kfs_culled,
                "map_points": int(self.points.good[: self.points.n].sum()), "loop_closures": self.n_loops,
                "loop_closures_rejected": self._loop.n_rejected, "loop_checks": self.n_loop_checks,
                "ba_applied": self.n_ba_applied, "ba_dropped": self.n_ba_dropped, "ba_rejected": self.n_ba_rejected,
                "poses_rejected": self.n_pose_rejected, "pose_guard_rejections": self.n_pose_guard,
                "relocalisations": self.n_relocalisations}

    def keyframe_poses(self) -> list[tuple[int, float, Pose]]:
        """(frame_id, t_sensor_s, refined pose) of every keyframe not culled (after any BA in flight)."""
        self.flush()
        return [(kf.frame_id, kf.t_sensor_s, Pose(kf.T_wc)) for kf in self.kfs if not kf.culled]

    def final_trajectory(self) -> list[tuple[int, float, Pose]]:
        """Every tracked frame's pose after local BA and loop correction (each frame was stored
        relative to its reference keyframe, as ORB-SLAM does, and follows that keyframe's fixes;
        a culled keyframe's frames were re-anchored on its parent). Waits for the local BA in
        flight first."""
        self.flush()
        if not self.kfs:
            return []
        T_wc_kfs = np.stack([kf.T_wc for kf in self.kfs])
        return [(fid, t, Pose(T_wc)) for fid, t, T_wc in self._frames.world_poses(T_wc_kfs)]

    def track(self, frame: Frame, mask: Mask | None) -> TrackResult:
        """Track one frame. mask.dynamic (H,W) bool (dilated) or None (no dynamic mask)."""
        if (frame.rgb.shape[1], frame.rgb.shape[0]) != (self.intrinsics.width, self.intrinsics.height):
            raise ShapeError(f"tracker: frame {frame.frame_id} is {frame.rgb.shape[1]}x{frame.rgb.shape[0]} "
                             f"but the tracker was built for {self.intrinsics.width}x{self.intrinsics.height}")
        dynamic = None
        if mask is not None:
            dynamic = check_array(f"mask {mask.frame_id} dynamic", mask.dynamic, frame.depth_m.shape, np.bool_)
        self.upkeep()  # the previous frame's keyframe, when the caller did not insert it
        if self._ba_worker is not None:
            with span("tracker.ba_collect"):
                self._collect_ba(block=False)  # a finished BA improves this frame's map (ORB-SLAM3 does the same)
        with span("tracker.features"):
            gray = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
            feats = self._extractor.extract(gray, frame.depth_m, dynamic)
        if not self.kfs:
            return self._initialise(frame, feats)
        if self._lost_since is not None:
            return self._track_lost(frame, feats, dynamic)
        T_pred = self._T_cw_last if self._velocity is None else self._velocity @ self._T_cw_last
        prior = self._motion_prior(T_pred)
        res = self._track_local_map(feats, T_pred, prior=prior)
        if res is not None and self._velocity is not None and self.cfg.pose_guard.enabled:
            with span("tracker.pose_guard"):
                res = self._guard_spike(frame, feats, T_pred, res, prior)
        if res is None:
            res = self._track_fallback(feats, T_pred)
        if res is None:
            return self._declare_lost(frame, feats)
        return self._accept(frame, feats, dynamic, *res, state=TrackState.OK)

    # ------------------------------------------------------------------ stages
    def _initialise(self, frame: Frame, feats: Features) -> TrackResult:
        n_depth = int((feats.depth_m > 0).sum())
        if n_depth < self.cfg.local_map.min_init_points:
            log.debug("frame %d: %d keypoints with depth, need %d to initialise", frame.frame_id, n_depth,
                      self.cfg.local_map.min_init_points)
            return TrackResult(frame.frame_id, frame.t_sensor_s, TrackState.INITIALIZING, None, len(feats), 0, 0, False)
        T_cw = np.eye(4)
        kf = self._new_keyframe(frame, feats, T_cw, np.full(len(feats), -1, np.int64))
        kf.tracked_ids = kf.point_ids[kf.point_ids >= 0].copy()  # N_k of the first keyframe
        self._set_last(frame, T_cw, reset_velocity=True)
        return TrackResult(frame.frame_id, frame.t_sensor_s, TrackState.OK, Pose(invert_T(T_cw)), len(feats),
                           0, 0, True, kf.kf_id, keyframe_keypoints(feats))

    def _kf_geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Indices (A,) of the keyframes not culled, their centres (A,3) and optical axes (A,3)
        in world, cached per map epoch (poses change only with the map: per frame this was K
        matrix inversions)."""
        if self._kf_geom_cache is None or self._kf_geom_cache[0] != self._map_epoch:
            alive = alive_indices(self.kfs)
            T_cw = np.stack([self.kfs[i].T_cw for i in alive])
            R_cw, t_cw = T_cw[:, :3, :3], T_cw[:, :3, 3]
            centres = -np.einsum("kji,kj->ki", R_cw, t_cw)  # c_w = -R_cw^T t_cw
            axes = R_cw[:, 2, :]  # optical axis in world = row 3 of R_cw
            self._kf_geom_cache = (self._map_epoch, alive, centres, axes)
        return self._kf_geom_cache[1], self._kf_geom_cache[2], self._kf_geom_cache[3]

    def _local_kfs(self, T_cw: np.ndarray, covis_ids: np.ndarray) -> np.ndarray:
        """kf indices of the local keyframes at T_cw (select_local_kfs over those not culled);
        covisibility counts from the reference keyframes of the point ids covis_ids."""
        T_wc = invert_T(T_cw)
        alive, centres, axes = self._kf_geometry()
        covis = np.bincount(self.points.ref_kf[covis_ids], minlength=len(self.kfs))[: len(self.kfs)]
        return alive[select_local_kfs(centres, axes, covis[alive], T_wc[:3, 3], T_cw[2, :3], self.cfg.local_map)]

    def _local_points(self, T_cw: np.ndarray) -> np.ndarray:
        """Ids of good map points observed by the local keyframes (see select_local_kfs)."""
        local = self._local_kfs(T_cw, self._last_matched_ids)
        key = (self._map_epoch, local.tobytes())
        if self._local_cache is not None and self._local_cache[0] == key:
            return self._local_cache[1]  # same keyframes, unchanged map: the union is too
        # union by marking (sorted, as np.unique's): ~10x cheaper than unique on the concatenation,
        # and the local set changes at many frames (covisibility ranks move)
        mark = np.zeros(self.points.n, bool)
        for i in local:
            pid = self.kfs[i].point_ids
            mark[pid[pid >= 0]] = True
        ids = np.flatnonzero(mark & self.points.good[: self.points.n])
        self._local_cache = (key, ids)
        return ids

    def _project_and_match(self, feats: Features, ids: np.ndarray, T_cw: np.ndarray,
                           radius_px: float):
        """Project points `ids` at T_cw, match in the window. -> (point ids, kp idx, n visible ids)."""
        cf, intr = self.cfg.features, self.intrinsics
        p_w = np.take(self.points.p_w, ids, axis=0)  # take: far cheaper than fancy row indexing
        p_c = p_w @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv, z = project(p_c, self.K)
        vis = (z > cf.depth_min_m) & (z < cf.depth_max_m) & (uv[:, 0] >= 0) & (uv[:, 0] < intr.width) \
            & (uv[:, 1] >= 0) & (uv[:, 1] < intr.height)
        vis_idx = np.flatnonzero(vis)
        vis_ids = ids[vis_idx]
        p_v = np.take(p_c, vis_idx, axis=0)
        dist_m = np.sqrt(p_v[:, 0] ** 2 + p_v[:, 1] ** 2 + p_v[:, 2] ** 2)
        oct_pred = predict_octave(dist_m, self.points.ref_dist[vis_ids], self.points.ref_octave[vis_ids],
                                  cf.scale_factor, cf.n_levels)
        with span("tracker.match"):
            pi, ki, _ = match_projection(np.take(uv, vis_idx, axis=0), oct_pred,
                                         np.take(self.points.desc, vis_ids, axis=0), feats.uv, feats.octave,
                                         feats.desc, radius_px, cf.scale_factor, self.cfg.matching)
        return vis_ids[pi], ki, vis_ids

    def _observations(self, feats: Features, pt_ids: np.ndarray, kp_idx: np.ndarray) -> Observations:
        return Observations(np.take(self.points.p_w, pt_ids, axis=0), np.take(feats.uv, kp_idx, axis=0),
                            feats.depth_m[kp_idx], self._inv_sigma_lv[feats.octave[kp_idx]])

    def _motion_prior(self, T_pred: np.ndarray) -> MotionPrior | None:
        """The refinement's motion prior at the constant-velocity prediction T_pred (4,4); None
        without a velocity (the prediction is the last pose, not a motion model) or when off."""
        cp = self.cfg.pose
        if self._velocity is None or cp.motion_prior_m <= 0 or cp.motion_prior_deg <= 0:
            return None
        return MotionPrior.of(T_pred, cp.motion_prior_m, cp.motion_prior_deg)

    def _solve(self, feats: Features, pt_ids: np.ndarray, kp_idx: np.ndarray, T_init: np.ndarray,
               use_ransac: bool, prior: MotionPrior | None = None):
        """PnP-RANSAC (optional) + robust refinement (with the motion prior when given).
        -> (T_cw, inlier mask) or None."""
        obs = self._observations(feats, pt_ids, kp_idx)
        cp = self.cfg.pose
        starts: list[tuple[np.ndarray, np.ndarray | None]] = [(T_init, None)]
        if use_ransac:
            with span("tracker.pnp"):
                T_r, inl_r = pnp_ransac(obs.p_w, obs.uv, self.K, cp)
            if T_r is not None and inl_r.sum() >= cp.min_inliers:
                starts = [(T_r, inl_r)]
                # RANSAC far from the prediction: refine from both, keep the better supported
                # (a reprojection-only RANSAC can be pulled off by a few unmasked dynamic matches)
                d = invert_T(T_r) @ T_init
                if (np.linalg.norm(d[:3, 3]) > cp.restart_dist_m
                        or rotation_angle_deg(d[:3, :3]) > cp.restart_angle_deg):
                    starts.append((T_init, None))
        with span("tracker.refine"):
            T, inl = refine_best_start(starts, obs, self.K, cp, prior)
        if inl.sum() < self.cfg.pose.min_inliers:
            return None
        why = guards.rigid_problem(T, "frame pose")
        if why is not None:  # never hand a broken pose to the map or the trajectory
            self.n_pose_rejected += 1
            log.warning("pose refused: %s (frame treated as not tracked)", why)
            return None
        return T, inl

    def _track_local_map(self, feats: Features, T_pred: np.ndarray, use_ransac: bool = True,
                         prior: MotionPrior | None = None):
        """Match the local map at T_pred (wider window if needed), solve, re-match, re-solve.
        -> (T_cw, inlier point ids, their kp idx, n matches, visible ids) or None."""
        if len(feats) == 0:
            return None
        cm = self.cfg.matching
        ids = self._local_points(T_pred)
        pt, kp, vis = self._project_and_match(feats, ids, T_pred, cm.window_px)
        if pt.size < cm.min_matches:
            pt, kp, vis = self._project_and_match(feats, ids, T_pred, cm.wide_window_px)
        if pt.size < self.cfg.pose.min_inliers:
            return None
        sol = self._solve(feats, pt, kp, T_pred, use_ransac, prior)
        if sol is None:
            return None
        T, inl = sol
        n_matches = int(pt.size)
        if self.cfg.pose.second_pass:
            ids = self._local_points(T)
            pt2, kp2, vis = self._project_and_match(feats, ids, T, cm.window_px)
            if pt2.size >= pt.size * 0.8:
                sol2 = self._solve(feats, pt2, kp2, T, use_ransac=False, prior=prior)
                if sol2 is not None:
                    (T, inl), pt, kp, n_matches = sol2, pt2, kp2, int(pt2.size)
        self.points.n_visible[vis] += 1
        self.points.n_found[pt[inl]] += 1
        self._note_outliers(feats, T, pt[~inl], kp[~inl])
        return T, pt[inl], kp[inl], n_matches

    def _note_outliers(self, feats: Features, T_cw: np.ndarray, pt: np.ndarray, kp: np.ndarray) -> None:
        """Matches the accepted pose rejects, with their residuals (observed - reprojected px):
        TrackResult.outliers_px of this frame."""
        uv, _ = project(np.take(self.points.p_w, pt, axis=0) @ T_cw[:3, :3].T + T_cw[:3, 3], self.K)
        self._last_outliers = (kp, np.take(feats.uv, kp, axis=0) - uv)

    def _guard_spike(self, frame: Frame, feats: Features, T_pred: np.ndarray, res, prior: MotionPrior | None):
        """The pose-spike guard (pose_guard.py): a pose that jumped from the motion prediction,
        pulled by matches crowded in one region, is solved again from the prediction without that
        region; the map points that pulled it are culled (they moved). -> res or the re-solve."""
        T, pt, kp, _ = res
        intr = self.intrinsics
        spike = find_spike(T_pred, T, self._observations(feats, pt, kp), self.K, intr.width, intr.height,
                           self.cfg.pose, self.cfg.pose_guard)
        if spike is None:
            return res
        ids = self._local_points(T_pred)
        pt_all, kp_all, _ = self._project_and_match(feats, ids, T_pred, self.cfg.matching.window_px)
        keep = ~guards.inside_box(np.take(feats.uv, kp_all, axis=0), spike.region_px)
        keep &= ~np.isin(pt_all, pt[spike.drivers])
        if int(keep.sum()) < self.cfg.pose.min_inliers:
            return res
        sol = self._solve(feats, pt_all[keep], kp_all[keep], T_pred, use_ransac=True, prior=prior)
        if sol is None or not resolved_better(T_pred, spike, sol[0], self.cfg.pose_guard):
            return res
        T2, inl2 = sol
        self.n_pose_guard += 1
        self.points.good[pt[spike.drivers]] = False
        self._map_epoch += 1  # good flags changed: the local-point cache is stale
        log.info("frame %d: pose spike (%.1f cm, %.1f deg from the motion model) re-solved without region %s "
                 "(%d driving matches culled)", frame.frame_id, 100 * spike.jump_m, spike.jump_deg,
                 spike.region_px, int(spike.drivers.sum()))
        pt_k, kp_k = pt_all[keep], kp_all[keep]
        # The matches that drove the spike are what moves (the spike pose's outliers were the
        # static world).
        self._note_outliers(feats, T2, pt[spike.drivers], kp[spike.drivers])
        return T2, pt_k[inl2], kp_k[inl2], int(keep.sum())

    def _track_fallback(self, feats: Features, T_pred: np.ndarray):
        """Projection failed: brute-force match against the reference keyframe, then the local map."""
        T = relocalize(feats, [self.kfs[self._ref_kf]], self.points, self.K, self.cfg)
        if T is None:
            return None
        return self._track_local_map(feats, T)

    def _track_lost(self, frame: Frame, feats: Features, dynamic: np.ndarray | None) -> TrackResult:
        T = None
        if self.cfg.reloc.enabled:
            cands = self._reloc_candidates()
            T = relocalize(feats, cands, self.points, self.K, self.cfg)
        res = self._track_local_map(feats, T) if T is not None else None
        if res is None or res[1].size < self.cfg.reloc.min_inliers:
            return TrackResult(frame.frame_id, frame.t_sensor_s, TrackState.LOST, None, len(feats), 0, 0, False)
        log.info("frame %d: relocalised after %d lost frames", frame.frame_id, frame.frame_id - self._lost_since)
        self.n_relocalisations += 1
        self._lost_since = None
        self._velocity = None
        return self._accept(frame, feats, dynamic, *res, state=TrackState.RELOCALIZED)

    def _reloc_candidates(self) -> list[KeyframeData]:
        """Newest keyframes first: after a short loss the camera is most likely near them."""
        return [kf for kf in self.kfs[::-1] if not kf.culled][: self.cfg.reloc.max_candidates]

    def _declare_lost(self, frame: Frame, feats: Features) -> TrackResult:
        log.info("frame %d: tracking lost", frame.frame_id)
        self._lost_since = frame.frame_id
        self._velocity = None
        return TrackResult(frame.frame_id, frame.t_sensor_s, TrackState.LOST, None, len(feats), 0, 0, False)

    def _accept(self, frame: Frame, feats: Features, dynamic: np.ndarray | None, T_cw: np.ndarray,
                pt_ids: np.ndarray, kp_idx: np.ndarray, n_matches: int, state: TrackState) -> TrackResult:
        self._last_matched_ids = pt_ids
        with span("tracker.kf_decision"):
            stats = self._keyframe_stats(frame, feats, pt_ids, kp_idx, T_cw, dynamic)
            want = need_keyframe(stats, self.cfg.keyframe)
        kf_id, kps = None, None
        if want:
            point_ids = np.full(len(feats), -1, np.int64)
            point_ids[kp_idx] = pt_ids
            kf_id, kps = len(self.kfs), keyframe_keypoints(feats)  # the id _new_keyframe gives it
            if self._ba_worker is not None:  # nothing below changes T_cw: upkeep() inserts it later
                self._kf_due = _DueKeyframe(frame, feats, T_cw, point_ids, pt_ids)
            else:  # inline BA (and loop closing) refine the keyframe's pose, which is returned
                T_cw = self._insert_keyframe(frame, feats, T_cw, point_ids, pt_ids)
        else:
            self._set_last(frame, T_cw, reset_velocity=False)
        outliers = None
        if self._last_outliers is not None:
            out_kp, res_px = self._last_outliers
            ok = feats.depth_m[out_kp] > 0
            outliers = np.hstack([np.take(feats.uv, out_kp[ok], axis=0), res_px[ok]]).astype(np.float64)
        return TrackResult(frame.frame_id, frame.t_sensor_s, state, Pose(invert_T(T_cw)), len(feats), n_matches,
                           int(pt_ids.size), want, kf_id, kps, outliers)

    def _insert_keyframe(self, frame: Frame, feats: Features, T_cw: np.ndarray, point_ids: np.ndarray,
                         pt_ids: np.ndarray) -> np.ndarray:
        """The keyframe of a tracked frame (point_ids (N,) per keypoint, -1 = none; pt_ids the
        tracked point ids) and its map upkeep; the frame becomes the last tracked one, relative
        to it. Returns its (possibly refined) T_cw."""
        with span("tracker.keyframe"):
            kf = self._new_keyframe(frame, feats, T_cw, point_ids)
            kf.tracked_ids = pt_ids.copy()
            T_cw = self._after_keyframe(kf)
        self._set_last(frame, T_cw, reset_velocity=False)
        return T_cw

    def _visible(self, ids: np.ndarray, T_cw: np.ndarray, dynamic: np.ndarray | None) -> np.ndarray:
        """(len(ids),) bool: point in front, in depth range, inside the image, on a static pixel."""
        cf, intr = self.cfg.features, self.intrinsics
        p_c = np.take(self.points.p_w, ids, axis=0) @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv, z = project(p_c, self.K)
        vis = (z > cf.depth_min_m) & (z < cf.depth_max_m) & (uv[:, 0] >= 0) & (uv[:, 0] <= intr.width - 1) \
            & (uv[:, 1] >= 0) & (uv[:, 1] <= intr.height - 1)
        if dynamic is not None and vis.any():
            u = np.rint(uv[vis, 0]).astype(np.int64)
            v = np.rint(uv[vis, 1]).astype(np.int64)
            vis[np.flatnonzero(vis)[dynamic[v, u]]] = False
        return vis

    def _keyframe_stats(self, frame: Frame, feats: Features, pt_ids: np.ndarray, kp_idx: np.ndarray,
                        T_cw: np.ndarray, dynamic: np.ndarray | None) -> KeyframeStats:
        ref = self.kfs[self._ref_kf]
        ck = self.cfg.keyframe
        n_ref = 0
        close_t = close_u = 0
        if ck.rule == "orbslam3":
            min_obs = 2 if len(self.kfs) <= 2 else ck.orb_min_obs
            rp = ref.point_ids[ref.point_ids >= 0]
            # ORB-SLAM counts an observation with depth (stereo/RGB-D) twice: 2 per keyframe here
            n_ref = int((self.points.good[rp] & (2 * self.points.n_kf_obs[rp] >= min_obs)).sum())
            close = (feats.depth_m > 0) & (feats.depth_m < ck.orb_close_depth_m)
            tracked = np.zeros(len(feats), bool)
            tracked[kp_idx] = True
            close_t, close_u = int((close & tracked).sum()), int((close & ~tracked).sum())
        if ck.overlap == "matched":
            m_tk = int(np.isin(pt_ids, ref.tracked_ids).sum())
        else:
            m_tk = int(self._visible(ref.tracked_ids, T_cw, dynamic).sum())
        return KeyframeStats(
            n_tracked=int(pt_ids.size), n_matched_kf=m_tk,
            n_kf_tracked=int(ref.tracked_ids.size), frames_since_kf=frame.frame_id - ref.frame_id,
            n_ref_points=n_ref, n_tracked_close=close_t, n_untracked_close=close_u, n_keyframes=len(self.kfs))

    def _new_keyframe(self, frame: Frame, feats: Features, T_cw: np.ndarray, point_ids: np.ndarray) -> KeyframeData:
        kf = KeyframeData(len(self.kfs), frame.frame_id, frame.t_sensor_s, T_cw.copy(), feats, point_ids,
                          np.zeros(0, np.int64))
        if self.kfs:
            self._fuse(feats, T_cw, point_ids)
        seen = point_ids[point_ids >= 0]
        self.points.n_kf_obs[seen] += 1
        idx = np.flatnonzero(point_ids >= 0)
        self.points.desc[point_ids[idx]] = feats.desc[idx]  # newest appearance matches best next
        cand = new_point_candidates(feats, point_ids, frame.depth_m, self.cfg.local_map)
        create_points(self.points, kf, cand, self.K)
        self.kfs.append(kf)
        self._ref_kf = len(self.kfs) - 1
        self._map_epoch += 1
        return kf

    def _fuse(self, feats: Features, T_cw: np.ndarray, point_ids: np.ndarray) -> None:
        """Link unmatched keypoints of a new keyframe to local points projecting onto them, and
        merge local points that duplicate the one a keypoint already observes."""
        cl = self.cfg.local_map
        ids = self._local_points(T_cw)
        ids = ids[~np.isin(ids, point_ids)]
        p_c = self.points.p_w[ids] @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv, z = project(p_c, self.K)
        front = z > self.cfg.features.depth_min_m
        ids, uv, z = ids[front], uv[front], z[front]
        j, kp = fuse_by_projection(uv, z, self.points.desc[ids], feats, cl.fuse_radius_px,
                                   cl.fuse_depth_rel, cl.fuse_max_hamming)
        free = point_ids[kp] < 0
        point_ids[kp[free]] = ids[j[free]]
        dup, keep = ids[j[~free]], point_ids[kp[~free]]
        dup, first = np.unique(dup, return_index=True)
        merge_points(self.points, self.kfs, dup, keep[first])

    def _after_keyframe(self, kf: KeyframeData) -> np.ndarray:
        """Map upkeep at a keyframe; returns the keyframe's (possibly refined) T_cw."""
        cull_points(self.points, kf.kf_id, self.cfg.local_map)
        if self.cfg.local_ba.enabled and len(self.kfs) >= 2:
            if self.cfg.local_ba.mode == "inline":
                with span("tracker.ba"):
                    n_obs = run_local_ba(self.kfs, self.points, self.K, self.cfg)
                    if n_obs < 0:
                        self.n_ba_rejected += 1
                    elif n_obs > 0:
                        self.n_ba_applied += 1
            else:
                self._ba_pending = True  # the newest window is due; submitted now or when the worker frees
                self._submit_ba()
        if self.cfg.culling.enabled:
            with span("tracker.kf_culling"):
                self._cull_keyframes(kf)
        if self.cfg.loop.enabled:
            if self._ba_worker is None:
                with span("tracker.loop"):
                    if self._loop.maybe_close(self.kfs, self.points, self.K):
                        self.n_loops += 1
            else:
                job = self._loop.score_job(self.kfs)
                if job is not None:
                    self._loop_pending = job  # a newer keyframe's check replaces one not yet started
                    self._submit_ba()
        self._maybe_compact_points()
        self._map_epoch += 1  # culling, BA and loops changed points and poses: caches are stale
        return kf.T_cw.copy()

    # ------------------------------------------------------------------ keyframe culling
    def _cull_keyframes(self, new: KeyframeData) -> None:
        """Remove the local keyframes of `new` that are redundant (kf_culling.py). Never the
        first keyframe, the newest min_age_kfs ones, or one in an accepted loop edge."""
        cc = self.cfg.culling
        seen = new.point_ids[new.point_ids >= 0]
        pool = self._local_kfs(new.T_cw, seen[self.points.good[seen]])
        pool = np.union1d(pool, [new.kf_id])
        pinned = self._loop.pinned()
        cands = [int(i) for i in pool
                 if i != 0 and i not in pinned and self.kfs[i].kf_id <= new.kf_id - cc.min_age_kfs]
        if not cands:
            return
        cols = {k: [] for k in ("kf", "pid", "octave", "has_depth")}
        for i in pool:
            kf = self.kfs[i]
            kp = np.flatnonzero(kf.point_ids >= 0)
            kp = kp[self.points.good[kf.point_ids[kp]]]
            for name, val in (("kf", np.full(kp.size, i, np.int64)), ("pid", kf.point_ids[kp]),
                              ("octave", kf.feats.octave[kp].astype(np.int64)), ("has_depth", kf.feats.depth_m[kp] > 0)):
                cols[name].append(val)
        obs = PooledObservations(*(np.concatenate(cols[n]) for n in ("kf", "pid", "octave", "has_depth")))
        for c, parent in redundant_keyframes(obs, np.array(cands, np.int64), cc):
            self._remove_keyframe(c, parent)

    def _remove_keyframe(self, c: int, parent: int) -> None:
        """Cull keyframe c: its frames are re-anchored on `parent` (their world poses unchanged),
        its points lose its observation (those left with too few are culled) and take `parent`
        as reference keyframe if c was theirs; its features are freed (KeyframeData.release)."""
        kf, par = self.kfs[c], self.kfs[parent]
        pts = self.points
        pid = np.unique(kf.point_ids[kf.point_ids >= 0])
        pts.n_kf_obs[pid] -= 1
        pts.good[pid[pts.n_kf_obs[pid] < self.cfg.culling.min_point_kfs]] = False
        refs = np.flatnonzero(pts.ref_kf[: pts.n] == c)
        pts.ref_kf[refs] = parent
        T_p_c = par.T_cw @ kf.T_wc  # re-anchoring: T_parent_frame = T_parent_c . T_c_frame
        moved = self._frames.reanchor(c, parent, T_p_c)
        kf.release()
        self._loop.forget_keyframe(kf.kf_id)
        self.n_kfs_culled += 1
        self._map_epoch += 1
        log.debug("keyframe %d culled (redundant; %d frames re-anchored on keyframe %d)", c, moved, parent)

    def _maybe_compact_points(self) -> None:
        """Compact the point table once bad rows outnumber good ones (and compact_min_bad):
        ids are renumbered, so never while a local BA job (which holds point ids) is out."""
        pts = self.points
        n_good = int(pts.good[: pts.n].sum())
        n_bad = pts.n - n_good
        if n_bad <= max(self.cfg.culling.compact_min_bad, n_good):
            return
        if self._ba_worker is not None and self._ba_worker.busy:
            return  # the next keyframe tries again
        remap = compact_points(pts, self.kfs)
        m = remap[self._last_matched_ids]
        self._last_matched_ids = m[m >= 0]
        self._local_cache = None
        self.n_points_compacted += 1
        self._map_epoch += 1

    # ------------------------------------------------------------------ local BA thread hand-off
    def _submit_ba(self) -> None:
        """Give the idle worker the job due: a verified loop's graph first (the map drifts until
        it is applied), then the newest window's BA, then loop scoring."""
        if self._ba_worker.busy or self._ba_worker.closed:
            return
        if self._graph_pending is not None:
            job, self._graph_pending = self._graph_pending, None
            self._ba_worker.submit(job, self._pose_epoch)
            return
        if self._ba_pending:
            self._ba_pending = False
            job = build_local_ba(self.kfs, self.points, self.K, self.cfg)
            if job is not None:
                self._ba_worker.submit(job, self._pose_epoch)
                return
        if self._loop_pending is not None:
            job, self._loop_pending = self._loop_pending, None
            self._ba_worker.submit(job, self._pose_epoch)

    def _collect_ba(self, block: bool) -> None:
        """Apply a finished job (a BA only if its map is still current), then submit the next."""
        done = self._ba_worker.wait() if block else self._ba_worker.poll()
        if done is not None:
            job, res, epoch = done
            if not self.kfs:
                pass  # reset since: the job belongs to the old map
            elif isinstance(job, PoseGraphJob):
                self._apply_loop(job, res)
            elif not isinstance(job, LocalBAJob):
                self._verify_loop(job, res)
            elif (why := job_problem(job) or result_problem(res)) is not None:
                self.n_ba_rejected += 1
                log.warning("local BA skipped: %s (map unchanged)", why)
            elif epoch == self._pose_epoch:
                apply_local_ba(job, res, self.kfs, self.points)
                self._map_epoch += 1
                self.n_ba_applied += 1
                self._refresh_last_pose()
            else:
                self.n_ba_dropped += 1
        self._submit_ba()

    def _verify_loop(self, job: LoopScoreJob, scores: np.ndarray) -> None:
        """Verify the best-scored candidate (tracker thread: it reads the map) and hand its pose
        graph to the worker: the solve no longer stalls tracking when a loop closes."""
        self.n_loop_checks += 1
        found = self._loop.verify(self.kfs, self.points, self.K, job, scores)
        if found is not None:
            self._graph_pending = self._loop.graph_job(self.kfs, job.new_kf, *found)

    def _apply_loop(self, job: PoseGraphJob, res: PoseGraphResult) -> None:
        """Correct keyframes, points and the frames that follow them (tracker thread: it
        rewrites every pose; BA jobs built before are stale)."""
        if self._loop.apply(self.kfs, self.points, job, res):
            self.n_loops += 1
            self._pose_epoch += 1
            self._map_epoch += 1
            self._refresh_last_pose()

    def _refresh_last_pose(self) -> None:
        """Re-derive the last frame's pose from its (maybe just refined) reference keyframe, as
        ORB-SLAM3's UpdateLastFrame: the motion model then predicts in the refined map."""
        if self._T_cw_last is None or not len(self._frames):
            return
        k, T_ref_c = self._frames.last()
        self._T_cw_last = invert_T(T_ref_c) @ self.kfs[k].T_cw

    def _set_last(self, frame: Frame, T_cw: np.ndarray, reset_velocity: bool) -> None:
        if self._T_cw_last is not None and not reset_velocity:
            self._velocity = T_cw @ invert_T(self._T_cw_last)
        self._T_cw_last = T_cw.copy()
        ref = self.kfs[self._ref_kf]
        self._frames.append(frame.frame_id, frame.t_sensor_s, self._ref_kf, ref.T_cw @ invert_T(T_cw))
