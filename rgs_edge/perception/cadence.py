"""Detection cadence and mask propagation: the perception stage's stateful shell.

`MaskScheduler.mask_for(frame)` returns a mask for every frame without waiting for the detector
more than the cadence requires: the detector runs on due frames (every N frames, or after the
tracker asked for a keyframe), the frames between get the newest detection carried over with
the tracked camera motion and depth (perception/propagation.py), and moving regions from the
geometric check (perception/motion.py) are joined as `perception.combine` says.

Thread ownership:
* `mask_for` — the perception stage thread only (it owns the detector, the last detection and
  the depth history). With `schedule.detect_async` the detector runs on one worker thread owned
  by the scheduler; its errors are re-raised (or handled by on_model_error) in the perception
  thread.
* `feedback` (perception/pose_feedback.py) — the tracker thread reports poses and keyframe
  requests into it (the only shared state, under its lock). With
  perception.schedule.pose_lag_frames > 0 (offline runs) `mask_for` waits, bounded by
  schedule.pose_wait_s, until the tracker has reported frame `frame_id - lag`, and uses exactly
  the poses up to it: the masks, hence the run, no longer depend on thread timing. The tracker
  never waits for the perception stage's detector.
* `counts`, `last_ms` — written by the perception thread; others may read them (ints/floats).
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.geometry import invert_T
from rgs_edge.core.spans import span
from rgs_edge.core.types import Frame, Mask
from rgs_edge.errors import ModelError
from rgs_edge.perception.base import Detector
from rgs_edge.perception.config import PerceptionConfig
from rgs_edge.perception.masks import dilate, regions_not_covered, trim_behind
from rgs_edge.perception.motion import combine_masks, motion_mask
from rgs_edge.perception.motion_flow import DisSettings
from rgs_edge.perception.pose_feedback import PoseFeedback, predict_T_wc
from rgs_edge.perception.coarse import (RegionFlow, downscale_gray, downscale_mask, grid_intrinsics,
                                        mask_depth, nearest_depth, propagate_coarse)
from rgs_edge.perception.kept_regions import confident_parts, standing_out
from rgs_edge.perception.residual_regions import residual_region
from rgs_edge.perception.still_blobs import StillBlobs
from rgs_edge.perception.surfaces import surface_segments
from rgs_edge.perception.propagation import mask_flow, propagate_mask

log = logging.getLogger(__name__)
_DEPTHS_KEPT = 12
# A lost region is kept while at least this share of the depth around it lies behind it.
_KEPT_MIN_SHARE = 0.5
# At most this many groups of lost regions are followed (the newest); each costs a propagation
# per detection.
_KEPT_GROUPS = 4


def detection_due(frame_id: int, last_detection_id: int | None, cfg: PerceptionConfig,
                  keyframe_requested: bool) -> bool:
    """Pure cadence rule: detect now?"""
    if last_detection_id is None:
        return True
    age = frame_id - last_detection_id
    if cfg.cadence == "every_n":
        return age >= cfg.schedule.every_n
    return keyframe_requested or age >= cfg.schedule.max_mask_age_frames


@dataclass
class _Detected:
    frame_id: int
    mask: Mask
    depth_m: np.ndarray
    gray: np.ndarray | None  # full resolution (propagate.flow, propagate.scale 1)
    # On the propagation grid (propagate.scale > 1): mask, depth and grey image of its frame.
    coarse: np.ndarray | None = None
    depth_s: np.ndarray | None = None
    gray_s: np.ndarray | None = None
    t_s: float = 0.0  # the frame's sensor time


class MaskScheduler:
    """Per-frame masks at a detection cadence (see module docstring for thread ownership)."""

    def __init__(self, cfg: PerceptionConfig, detector: Detector | None,
                 feedback: PoseFeedback | None = None):
        self.cfg = cfg
        self.detector = detector
        # The tracker's poses (shared with the tracker thread and the restored tracker input;
        # a scheduler used on its own gets its own).
        self.feedback = feedback if feedback is not None else PoseFeedback()
        # Perception thread only:
        self._last: _Detected | None = None  # newest detection (with detect.memory: the union)
        self._last_raw: _Detected | None = None  # detect.memory: newest raw detection
        # detect.memory_max_s: regions the detector lost and that still stand out, each group
        # as (sensor time last detected, recorded at the newest detection frame)
        self._kept: list[tuple[float, _Detected]] = []
        # Motion check: (frame_id, depth_m, rgb) of the newest frames (references, no copies).
        self._depths: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=_DEPTHS_KEPT)
        self._motion_cache: tuple[int, np.ndarray] | None = None
        # ... and that check on the propagation grid (the check's mask, its grid mask, mask
        # depth and, with motion.propagate_flow, its frame's grid grey image), kept for the
        # frames it is carried to (offline two: it runs every 2nd frame)
        self._motion_coarse: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None] | None = None
        self._motion_deferred = False  # the last due motion check waited for a detection frame
        self._pending: tuple[Frame, Future] | None = None
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="rgs-detector") \
            if (cfg.schedule.detect_async and detector is not None) else None
        self._error_logged = False
        self._motion_reject_logged = False
        self._flow = RegionFlow() if cfg.propagate.flow and cfg.propagate.scale > 1 else None
        self._flow_dis = DisSettings(cfg.motion.flow_preset, cfg.motion.flow_patch_stride,
                                     cfg.motion.flow_refine_iterations)  # the motion check's flow test
        self._gray_s: tuple[int, np.ndarray] | None = None  # (frame_id, grid grey image) of the newest frame
        self._grays: dict[int, np.ndarray] = {}  # frame_id -> full-resolution grey image (_gray)
        self._residual_regions: dict[int, np.ndarray] = {}  # tracked frame -> its residual region
        self._still = StillBlobs(cfg.still) if cfg.still.enabled else None
        self.counts: Counter = Counter()
        self.last_ms: dict[str, float] = {}

    # ---------------------------------------------------------------- perception thread
    def warmup(self) -> None:
        if self.detector is not None:
            self.detector.warmup()
        # The numba kernels of the surface segmentation (snap, motion check) and of the motion
        # check load, or on first use compile, here rather than on the first frames.
        d, g = np.ones((24, 32), np.float32), np.zeros((24, 32), np.uint8)
        surface_segments(d, np.eye(3))
        motion_mask(d, d, np.eye(4), np.array([[30.0, 0, 16], [0, 30, 12], [0, 0, 1]]), 0.1, 1,
                    gray_cur=g, gray_ref=g, flow_px=1.0, flow_fb_px=0.5)

    def close(self) -> None:
        """Ends any wait for poses and the async detector's worker (not the detector itself)."""
        self.feedback.release()
        if self._pool is not None:
            self._pool.shutdown(wait=True)

    def mask_for(self, frame: Frame) -> Mask:
        """The dynamic mask of `frame` (H,W): detected, propagated, motion, or empty ("none")."""
        t0 = time.perf_counter_ns()
        lag = self.cfg.schedule.pose_lag_frames
        # Reproducible offline runs (lag > 0): this frame's mask uses exactly the poses of frames
        # <= frame_id - lag, waiting for the tracker to report them (bounded, and ended at once
        # when the tracker stops). The perception stage may wait for the tracker, never the
        # tracker for the detector.
        got = self.feedback.poses_for_mask(frame.frame_id - lag if lag > 0 else None,
                                           self.cfg.schedule.pose_wait_s)
        if got.timed_out:
            self.counts["pose_wait_timeouts"] += 1
        poses, kf_req = got.poses, got.keyframe_requested
        h, w = frame.depth_m.shape
        K = frame.intrinsics.K
        prev_raw = self._last_raw
        detected = self._run_detector(frame, kf_req, poses) if self.detector is not None else None
        if detected is not None and self.cfg.detect.memory and prev_raw is not None \
                and prev_raw.frame_id < detected.frame_id and self._last is not None:
            # The previous raw detection, carried here, joins the new one, and the union is what
            # the frames up to the next detection get: a person the detector misses on one
            # detection but saw on the one before stays masked. Not chained (the next union
            # uses this raw detection), so a false positive lasts two periods at most.
            carried = self._propagate(prev_raw, frame, poses, K).dynamic
            # With detect.memory_max_overlap < 1 only what the new detection missed entirely
            # joins it: a carried copy of a person found again is the same person, older and
            # shifted, and only widens the mask beside the person.
            carried = regions_not_covered(carried, detected.dynamic, self.cfg.detect.memory_max_overlap,
                                          self.cfg.detect.memory_apart_px)
            union = detected.dynamic | carried
            if self.cfg.detect.memory_max_s > 0:
                with span("perception.kept"):
                    kept = self._kept_regions(frame, poses, K, detected.dynamic, carried, prev_raw)
                if kept is not None:
                    union |= kept
            detected = Mask(frame.frame_id, union, detected.detections, detected.source)
            self._last = self._record(frame, detected, self._last.gray, self._last.gray_s)
        t1 = time.perf_counter_ns()
        cls: Mask | None = detected
        if cls is None and self._last is not None:
            cls = self._propagate(self._last, frame, poses, K)
        if cls is not None:
            # Only what a frame's mask shows is trimmed: detections are kept (and propagated)
            # whole, their spill a margin for the propagation's own error.
            cls = Mask(cls.frame_id, self._trimmed(cls.dynamic, frame.depth_m), cls.detections, cls.source)
        t2 = time.perf_counter_ns()
        motion = None
        if self.cfg.combine != "class":
            with span("perception.motion"):
                motion = self._sane_motion(frame, self._motion(frame, poses, K, detected is not None), cls)
            if motion is not None:
                if self.cfg.motion.dilate_px > 0:
                    motion = dilate(motion, self.cfg.motion.dilate_px)
                if self.cfg.motion.classless_dilate_px > 0 and motion.any():
                    motion = self._classless_margin(motion, cls)
                # The check's grid and its growth to surfaces spill past a moving object's outline too.
                motion = self._trimmed(motion, frame.depth_m)
        residual = None
        if self.cfg.residual.enabled:
            with span("perception.residual"):
                residual = self._residual(frame, poses, got.outliers_px, K)
        self._depths.append((frame.frame_id, frame.depth_m, frame.rgb))
        kept = {f for f, _, _ in self._depths}
        self._grays = {f: g for f, g in self._grays.items() if f in kept}
        t3 = time.perf_counter_ns()
        self.last_ms = {"detect": (t1 - t0) / 1e6, "propagate": (t2 - t1) / 1e6, "motion": (t3 - t2) / 1e6}
        if cls is None and motion is None and residual is None:
            self.counts["empty"] += 1
            return Mask.empty(frame.frame_id, h, w)
        with span("perception.combine"):
            dyn = combine_masks(cls.dynamic if cls is not None else None, motion, self.cfg.combine,
                                self.cfg.motion.region_fraction) if cls is not None or motion is not None \
                else np.zeros((h, w), bool)
            if residual is not None:
                dyn |= residual
        source = "motion" if self.cfg.combine == "motion" or cls is None else cls.source
        self.counts[source] += 1
        return Mask(frame.frame_id, dyn, cls.detections if cls is not None else (), source)

    def _kept_regions(self, frame: Frame, poses: dict[int, np.ndarray], K: np.ndarray,
                      detected: np.ndarray, lost: np.ndarray, prev_raw: _Detected) -> np.ndarray | None:
        """Regions lost by the detector, kept while they stand out (perception/kept_regions.py).

        When the previous detection's carried regions lost something (`lost` (H,W) bool), the
        parts of that detection the detector was sure of (detect.memory_min_score) that this
        one did not find again start a group; older groups are carried here. A group's regions
        are dropped where `detected` (H,W) bool found them again, past detect.memory_max_s
        since they were last detected, or where they no longer stand in front of their
        surroundings. -> the older groups' regions kept (`lost` joins the mask anyway, as the
        one-period memory has it), or None."""
        dc = self.cfg.detect
        t = frame.t_sensor_s
        # (time last detected, record to carry here, an older group)
        groups: list[tuple[float, _Detected, bool]] = []
        sure = confident_parts(prev_raw.mask.dynamic, prev_raw.mask.detections, dc.memory_min_score) \
            if lost.any() else None
        if sure is not None and sure.any():
            groups.append((prev_raw.t_s, self._part_of(prev_raw, sure), False))
        groups += [(t_seen, rec, True) for t_seen, rec in self._kept if t - t_seen <= dc.memory_max_s]
        self._kept = []
        out = None
        gray, gray_s = self._grays_for(frame)
        for t_seen, rec, older in groups:
            carried = self._propagate(rec, frame, poses, K).dynamic
            lost_here = regions_not_covered(carried, detected, dc.memory_max_overlap, dc.memory_apart_px)
            region = standing_out(lost_here, frame.depth_m, dc.flush_jump_m, _KEPT_MIN_SHARE)
            if not region.any():
                continue
            self._kept.append((t_seen, self._record(frame, Mask(frame.frame_id, region), gray, gray_s)))
            if older:
                out = region if out is None else out | region
        del self._kept[_KEPT_GROUPS:]  # the newest groups come first
        self.counts["kept_regions"] += len(self._kept)
        return out

    def _sane_motion(self, frame: Frame, motion: np.ndarray | None, cls: Mask | None) -> np.ndarray | None:
        """The motion regions, or None when what they add beyond the class mask covers more
        than perception.motion.max_fraction of the image or max_free_fraction of the pixels
        the class mask leaves. The check measures motion against the tracked pose, so a pose
        error makes the static world "move"; masking it would take the tracker's static
        features and make the next pose worse, a feedback loop (the test drives it with a
        wrong pose). Counted as motion_rejected, logged once."""
        mc = self.cfg.motion
        if motion is None or (mc.max_fraction >= 1.0 and mc.max_free_fraction >= 1.0):
            return motion
        extra = motion & ~cls.dynamic if cls is not None else motion
        n_extra = np.count_nonzero(extra)
        frac = n_extra / extra.size
        free = extra.size - (np.count_nonzero(cls.dynamic) if cls is not None else 0)
        free_frac = n_extra / max(free, 1)
        if frac <= mc.max_fraction and free_frac <= mc.max_free_fraction:
            return motion
        self.counts["motion_rejected"] += 1
        if not self._motion_reject_logged:
            log.warning("frame %d (%s): motion check flags %.0f %% of the image, %.0f %% of what the class "
                        "mask leaves (perception.motion.max_fraction %.2f, max_free_fraction %.2f): taken "
                        "as a pose error, not used; further rejections counted "
                        "(perception_counts.motion_rejected)", frame.frame_id, frame.name or "-", 100 * frac,
                        100 * free_frac, mc.max_fraction, mc.max_free_fraction)
            self._motion_reject_logged = True
        return None

    def detect(self, frame: Frame) -> Mask:
        """Detector protocol: the scheduler can stand where a raw detector is expected."""
        return self.mask_for(frame)

    def _run_detector(self, frame: Frame, kf_req: bool, poses: dict[int, np.ndarray]) -> Mask | None:
        last_id = self._last.frame_id if self._last is not None else None
        if self._pool is None:
            if not detection_due(frame.frame_id, last_id, self.cfg, kf_req):
                return None
            with span("perception.detect"):
                mask = self._guarded(lambda: self.detector.detect(frame), frame)
            if mask is not None:
                mask = self._spared(frame, mask, poses)
                self._keep(frame, mask)
            return mask
        # Async: collect a finished detection (of an earlier frame), submit when due and idle.
        got = None
        if self._pending is not None and self._pending[1].done():
            f, fut = self._pending
            self._pending = None
            got = self._guarded(fut.result, f)
            if got is not None:
                got = self._spared(f, got, poses)
                self._keep(f, got)
        pending_id = self._pending[0].frame_id if self._pending is not None else None
        due = detection_due(frame.frame_id, pending_id if pending_id is not None else last_id,
                            self.cfg, kf_req)
        if self._pending is None and due:
            self._pending = (frame, self._pool.submit(self.detector.detect, frame))
        return got if got is not None and got.frame_id == frame.frame_id else None

    def _spared(self, frame: Frame, mask: Mask, poses: dict[int, np.ndarray]) -> Mask:
        """The detection without its blobs that never moved (perception.still; still_blobs.py).
        Before the frame's pose is known (no tracked frame yet) the blobs are not followed."""
        if self._still is None:
            return mask
        T_wc = predict_T_wc(poses, frame.frame_id)
        if T_wc is None:
            return mask
        # The newest motion check (a frame or two old: close enough to tell a blob moves)
        motion = self._motion_cache[1] if self._motion_cache is not None else None
        with span("perception.still"):
            dyn, n = self._still.spare(mask, frame.depth_m, frame.intrinsics.K, T_wc, frame.t_sensor_s, motion)
        if n == 0:
            return mask
        self.counts["still_blobs_spared"] += n
        return Mask(mask.frame_id, dyn, mask.detections, mask.source)

    def _guarded(self, call, frame: Frame) -> Mask | None:
        try:
            return call()
        except ModelError as e:
            if self.cfg.on_model_error == "stop":
                raise
            self.counts["model_errors"] += 1
            if not self._error_logged:
                log.error("frame %d (%s): %s; perception.on_model_error=fallback: carrying on with "
                          "the propagated mask (further errors counted, not logged)",
                          frame.frame_id, frame.name or "-", e)
                self._error_logged = True
            return None

    def _trimmed(self, dynamic: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """(H,W) bool without the background past its outline (perception.trim; masks.trim_behind)."""
        tc = self.cfg.trim
        if tc.behind_m <= 0:
            return dynamic
        with span("perception.trim"):
            return trim_behind(dynamic, depth_m, tc.band_px, tc.inner_px, tc.behind_m, tc.step)

    def _grays_for(self, frame: Frame) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(full-resolution, grid) grey images a record of `frame` needs for the region flow."""
        if not self.cfg.propagate.flow:
            return None, None
        if self.cfg.propagate.scale > 1:
            return None, self._grid_gray(frame)
        return cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY), None

    def _keep(self, frame: Frame, mask: Mask) -> None:
        gray, gray_s = self._grays_for(frame)
        self._last = self._record(frame, mask, gray, gray_s)
        # the same record (never mutated): _last may be replaced by the union (detect.memory)
        self._last_raw = self._last if self.cfg.detect.memory else None

    def _record(self, frame: Frame, mask: Mask, gray, gray_s) -> _Detected:
        return self._recorded(frame.frame_id, mask, frame.depth_m, gray, gray_s, frame.t_sensor_s)

    def _part_of(self, rec: _Detected, dynamic: np.ndarray) -> _Detected:
        """The record `rec` with part of its mask only: dynamic (H,W) bool within rec's mask."""
        return self._recorded(rec.frame_id, Mask(rec.frame_id, dynamic), rec.depth_m, rec.gray, rec.gray_s, rec.t_s)

    def _recorded(self, frame_id: int, mask: Mask, depth_m: np.ndarray, gray, gray_s, t_s: float) -> _Detected:
        """A mask of frame `frame_id` as propagation needs it (on the grid when propagate.scale > 1)."""
        s = self.cfg.propagate.scale
        if s == 1:
            return _Detected(frame_id, mask, depth_m, gray, t_s=t_s)
        return _Detected(frame_id, mask, depth_m, None, downscale_mask(mask.dynamic, s),
                         mask_depth(depth_m, mask.dynamic, s), gray_s, t_s)

    def _grid_gray(self, frame: Frame) -> np.ndarray:
        """The frame's grey image on the propagation grid (computed once per frame)."""
        if self._gray_s is None or self._gray_s[0] != frame.frame_id:
            gray = self._gray(frame.frame_id, frame.rgb)
            self._gray_s = (frame.frame_id, downscale_gray(gray, self.cfg.propagate.scale))
        return self._gray_s[1]

    def _gray(self, frame_id: int, rgb: np.ndarray) -> np.ndarray:
        """A frame's full-resolution grey image, converted once: the propagation grid takes it
        on the frame itself, the motion check again when the frame is its newest tracked frame
        or its reference. Kept for the frames the motion check keeps (self._depths)."""
        gray = self._grays.get(frame_id)
        if gray is None:
            gray = self._grays[frame_id] = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        return gray

    def _propagate(self, last: _Detected, frame: Frame, poses: dict[int, np.ndarray], K: np.ndarray) -> Mask:
        age = frame.frame_id - last.frame_id
        if not self.cfg.propagate.enabled:
            return Mask(frame.frame_id, last.mask.dynamic, last.mask.detections, "propagated")
        # The detection frame's own pose may not be reported yet (schedule.pose_lag_frames):
        # predicted too.
        T_wc_prev, T_wc_cur = predict_T_wc(poses, last.frame_id), predict_T_wc(poses, frame.frame_id)
        T_prev_cur = invert_T(T_wc_prev) @ T_wc_cur if T_wc_prev is not None and T_wc_cur is not None \
            else np.eye(4)  # no tracked motion yet: keep the mask in place, grown below
        grow = int(round(self.cfg.propagate.grow_px_per_frame * max(age, 0)))
        s = self.cfg.propagate.scale
        if s > 1:
            shifts = None
            if self._flow is not None and last.gray_s is not None:
                with span("perception.flow"):
                    shifts = self._flow.shifts(last.gray_s, self._grid_gray(frame), last.coarse)
            with span("perception.propagate"):
                return propagate_coarse(last.coarse, last.depth_s, T_prev_cur, grid_intrinsics(K, s),
                                        frame.depth_m.shape, s, frame.frame_id, last.mask.detections,
                                        shifts, grow, border_cells=-(-self.cfg.propagate.border_px // s),
                                        flow_mode=self.cfg.propagate.flow_mode)
        flow = None
        if self.cfg.propagate.flow and last.gray is not None:
            with span("perception.flow"):
                flow = mask_flow(last.gray, cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY), last.mask.dynamic)
        with span("perception.propagate"):
            return propagate_mask(last.mask, last.depth_m, T_prev_cur, K, frame.frame_id, flow, grow,
                                  border_px=self.cfg.propagate.border_px)

    def _residual(self, frame: Frame, poses: dict[int, np.ndarray], outliers: dict[int, np.ndarray],
                  K: np.ndarray) -> np.ndarray | None:
        """Regions of clustered tracker outliers (perception/residual_regions.py) of the newest
        perception.residual.frames tracked frames, each carried to `frame` with its pose and
        depth; None when there are none."""
        rc = self.cfg.residual
        depths = {f: d for f, d, _ in self._depths}
        out = None
        T_wc_cur = predict_T_wc(poses, frame.frame_id)
        h, w = frame.depth_m.shape
        recent = sorted(f for f in outliers if f in poses and f in depths)[-rc.frames:]
        # A tracked frame's region is the same for every frame it is carried to: made once.
        self._residual_regions = {f: self._residual_regions[f] if f in self._residual_regions else
                                  residual_region(outliers[f], h, w, rc.radius_px, rc.min_points, rc.residual_tol_px)
                                  for f in recent}
        for f in recent:
            reg = self._residual_regions[f]
            if not reg.any():
                continue
            self.counts["residual_regions"] += 1
            T = invert_T(poses[f]) @ T_wc_cur if T_wc_cur is not None else np.eye(4)
            moved = propagate_mask(Mask(f, reg), depths[f], T, K, frame.frame_id).dynamic
            out = moved if out is None else out | moved
        return out

    def _classless_margin(self, motion: np.ndarray, cls: Mask | None) -> np.ndarray:
        """motion (H,W) bool plus a margin of motion.classless_dilate_px around its regions that
        the class mask cls covers for at most classless_max_overlap (all of them without one)."""
        cm = self.cfg.motion
        free = motion if cls is None else regions_not_covered(motion, cls.dynamic, cm.classless_max_overlap)
        return motion | dilate(free, cm.classless_dilate_px) if free.any() else motion

    def _motion(self, frame: Frame, poses: dict[int, np.ndarray], K: np.ndarray,
                detected_now: bool = False) -> np.ndarray | None:
        """Moving regions at the newest frame whose pose is known, carried to `frame`.

        A check that falls due on a frame the detector ran on waits one frame (once): the two
        together make that frame the pipeline's slowest, and the one after it, with neither,
        the fastest. Offline, where the tracker's poses arrive a fixed lag behind, the two
        alternate by themselves; live they often meet."""
        depths = {f: d for f, d, _ in self._depths}
        rgbs = {f: c for f, _, c in self._depths}
        depths[frame.frame_id] = frame.depth_m
        rgbs[frame.frame_id] = frame.rgb
        tracked = sorted(f for f in depths if f in poses)
        if not tracked:
            return None
        L = tracked[-1]
        every = self.cfg.motion.every
        cached = self._motion_cache is not None and self._motion_cache[0] in depths and \
            self._motion_cache[0] in poses
        age = L - self._motion_cache[0] if cached else None
        due = not cached or age >= every
        defer = due and detected_now and not self._motion_deferred and (not cached or age <= every)
        self._motion_deferred = defer
        if cached and (not due or defer):
            L = self._motion_cache[0]  # recent enough: propagate it instead of recomputing
        elif defer:
            return None  # the first check waits too: nothing to carry yet
        refs = [f for f in tracked if f <= L - self.cfg.motion.ref_gap]
        if not refs:
            return None
        if self._motion_cache is None or self._motion_cache[0] != L:
            R = refs[-1]
            T_ref_cur = invert_T(poses[R]) @ poses[L]
            flow = self.cfg.motion.flow_px > 0
            gray = lambda f: self._gray(f, rgbs[f]) if flow else None
            mov = motion_mask(depths[L], depths[R], T_ref_cur, K, self.cfg.motion.residual_m,
                              self.cfg.motion.min_region_px, self.cfg.motion.downscale,
                              self.cfg.motion.surface_fraction, gray_cur=gray(L), gray_ref=gray(R),
                              flow_px=self.cfg.motion.flow_px,
                              flow_min_eig=self.cfg.motion.flow_min_eig,
                              flow_surface_fraction=self.cfg.motion.flow_surface_fraction,
                              flow_fb_px=self.cfg.motion.flow_fb_px,
                              flow_dis=self._flow_dis, flow_fb_rel=self.cfg.motion.flow_fb_rel,
                              flow_from_prediction=self.cfg.motion.flow_from_prediction)
            self._motion_cache = (L, mov)
        mov = self._motion_cache[1]
        if L == frame.frame_id:
            return mov
        T_wc_cur = predict_T_wc(poses, frame.frame_id)
        T = invert_T(poses[L]) @ T_wc_cur if T_wc_cur is not None else np.eye(4)
        s = self.cfg.propagate.scale
        if s > 1:
            if self._motion_coarse is None or self._motion_coarse[0] is not mov:
                mov_s, depth_s = downscale_mask(mov, s), mask_depth(depths[L], mov, s)
                gray_s = downscale_gray(self._gray(L, rgbs[L]), s) if self._flow is not None and \
                    self.cfg.motion.propagate_flow else None
                mov_s.flags.writeable = depth_s.flags.writeable = False  # shared by two frames
                self._motion_coarse = (mov, mov_s, depth_s, gray_s)
            _, mov_s, depth_s, gray_s = self._motion_coarse
            behind = self.cfg.motion.left_behind_m
            seen_s = nearest_depth(frame.depth_m, s) if behind > 0 and mov_s.any() else None
            if gray_s is None or not mov_s.any():
                return propagate_coarse(mov_s, depth_s, T, grid_intrinsics(K, s), mov.shape, s,
                                        frame.frame_id, seen_s=seen_s, behind_m=behind).dynamic
            # What moves moved on since frame L: each region goes where its own flow takes it,
            # past the image edge too, as the detector's masks do (camera motion alone carries
            # nothing beyond the edge).
            with span("perception.flow"):
                shifts = self._flow.shifts(gray_s, self._grid_gray(frame), mov_s)
            return propagate_coarse(mov_s, depth_s, T, grid_intrinsics(K, s), mov.shape, s, frame.frame_id,
                                    shifts=shifts, border_cells=-(-self.cfg.propagate.border_px // s),
                                    flow_mode=self.cfg.propagate.flow_mode, seen_s=seen_s, behind_m=behind).dynamic
        return propagate_mask(Mask(L, mov), depths[L], T, K, frame.frame_id).dynamic
