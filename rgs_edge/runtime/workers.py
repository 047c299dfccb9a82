"""The per-frame stage work: perception (dynamic masks), tracker, writer.

Each `*Work` is owned by its stage thread (see runtime.stage): its fields are single-thread,
except the plain int counters, which the main thread only reads (progress, run.json).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rgs_edge.core.checks import check_image_pair
from rgs_edge.core.clock import now_ns
from rgs_edge.core.contracts import require
from rgs_edge.core.types import Intrinsics, Keyframe, Mask, TrackResult, TrackState
from rgs_edge.perception.base import Detector, GivenMasks, TrackerInput
from rgs_edge.perception.pose_feedback import PoseFeedback
from rgs_edge.observe.base import FrameEvent
from rgs_edge.profiling.recorder import Profiler
from rgs_edge.runtime.packet import Packet
from rgs_edge.tracking.base import PoseRows, Tracker

log = logging.getLogger(__name__)


class PerceptionWork:
    """Dynamic mask of each frame, and what the tracker sees.

    Mask: external masks (masks_dir: they bypass the scheduler, no cadence, no propagation),
    else the mask scheduler (perception/cadence.py: the detector at its cadence, the newest
    detection propagated with the tracked motion in between, the motion check). The tracker
    never waits for the detector: it waits for this stage, which always has a mask at hand
    (propagated between detections; with perception.schedule.detect_async the detector runs on the
    scheduler's own worker thread and this stage never blocks on it).

    Tracker input (restoration.tracker_input): "masked" = the frame and its mask; "restored" =
    `tracker_input.prepare` fills the dynamic region from restored keyframes first.

    Thread ownership: this object, the scheduler's `mask_for` side and `tracker_input.prepare`
    belong to the perception thread. Both read the tracker's poses from the run's one
    PoseFeedback, which the tracker stage reports into (TrackerWork); `tracker_input.publish` is
    called by the restoration thread. Shared state is under the owners' locks.
    """

    name = "perception"

    def __init__(self, masks: GivenMasks | None = None, detector: Detector | None = None,
                 tracker_input: TrackerInput | None = None):
        self.masks = masks  # external masks: they bypass the detector
        self.detector = detector  # the MaskScheduler (or any Detector)
        self.tracker_input = tracker_input  # None: the tracker gets the masked frame
        self.n_masked = 0

    def setup(self) -> None:
        if self.detector is not None:
            self.detector.warmup()

    def process(self, pkt: Packet) -> Packet:
        mask: Mask | None = None
        if self.masks is not None:
            mask = self.masks.get(pkt.frame)
        elif self.detector is not None:
            mask = self.detector.detect(pkt.frame)
        if mask is not None:
            check_image_pair(f"frame {pkt.frame_id} ({pkt.frame.name}) rgb/mask", pkt.frame.rgb, mask.dynamic)
            self.n_masked += 1
        pkt.mask = mask
        if self.tracker_input is not None:
            frame, tmask = self.tracker_input.prepare(pkt.frame, mask)
            if frame is not pkt.frame:
                pkt.tracker_frame, pkt.tracker_mask = frame, tmask
        return pkt

    def teardown(self) -> None:
        if self.detector is not None:  # the mask scheduler's async detector pool, pose waits
            self.detector.close()


def static_depth(depth_m: np.ndarray, mask: Mask | None) -> np.ndarray:
    """depth (H,W) float32 with the dynamic pixels set to 0 (invalid) for the mapper."""
    if mask is None:
        return depth_m
    out = np.array(depth_m, dtype=np.float32, copy=True)
    out[mask.dynamic] = 0.0
    return out


class TrackerWork:
    """Runs the tracker. The tracker is created here, in the stage thread, from the first
    frame's intrinsics, and never touched by any other thread (ORB-SLAM's tracking thread)."""

    name = "tracker"

    def __init__(self, make_tracker: Callable[[Intrinsics], Tracker],
                 on_keyframe: Callable[[Keyframe, int], None] | None = None,
                 pose_feedback: PoseFeedback | None = None,
                 observers: tuple[Callable[[TrackResult], None], ...] = ()):
        self.make_tracker = make_tracker
        self.on_keyframe = on_keyframe  # hands keyframes to restoration/mapping (back-pressure)
        # Perception's view of the tracker (its own lock): every result is reported after
        # track(), and the stage's end for any reason, so no mask waits for a pose that will
        # never come.
        self.pose_feedback = pose_feedback
        self.observers = observers  # called here after every track() (the service's watchdog)
        self.tracker: Tracker | None = None
        self._next_kf_id = 0
        self.n_keyframes = 0
        # Filled in teardown, in this thread: BA/loop-refined outputs when the tracker offers them.
        self.final_trajectory: PoseRows | None = None
        self.keyframe_poses: PoseRows | None = None

    def setup(self) -> None:
        pass

    def process(self, pkt: Packet) -> Packet:
        if self.tracker is None:
            tracker = self.make_tracker(pkt.frame.intrinsics)
            require(tracker, Tracker, "the tracker")
            self.tracker = tracker
        if pkt.tracker_frame is not None:  # restoration.tracker_input=restored, something filled
            res = self.tracker.track(pkt.tracker_frame, pkt.tracker_mask)
        else:
            res = self.tracker.track(pkt.frame, pkt.mask)
        pkt.result = res
        pkt.t_pose_ns = now_ns()
        if self.pose_feedback is not None:
            self.pose_feedback.note_tracked(res.frame_id, res.pose, res.want_keyframe, res.outliers_px)
        for observe in self.observers:
            observe(res)
        # The keyframe carries the frame as observed and its whole dynamic mask (restoration
        # and the mapper work from the observation, never from the tracker's filled view).
        if res.pose is not None and (res.kf_id is not None or res.want_keyframe):
            pkt.kf_id = res.kf_id if res.kf_id is not None else self._next_kf_id
            self._next_kf_id = max(self._next_kf_id, pkt.kf_id + 1)
            self.n_keyframes += 1
            if self.on_keyframe is not None:
                mask = pkt.mask or Mask.empty(pkt.frame_id, *pkt.frame.depth_m.shape)
                kf = Keyframe(pkt.kf_id, pkt.frame, res.pose, mask,
                              depth_static_m=static_depth(pkt.frame.depth_m, pkt.mask),
                              keypoints_px=res.keypoints_px)
                self.on_keyframe(kf, pkt.t_arrival_ns)
        return pkt

    def after_output(self) -> None:
        """The tracker's map upkeep, once the frame's pose went on to the writer (the stage
        thread calls this between frames)."""
        if self.tracker is not None:
            self.tracker.upkeep()

    def teardown(self) -> None:
        if self.pose_feedback is not None:
            self.pose_feedback.tracker_stopped()
        if self.tracker is None:
            return
        try:
            final = self.tracker.final_trajectory()
            self.final_trajectory = None if final is None else list(final)
            kfs = self.tracker.keyframe_poses()
            self.keyframe_poses = None if kfs is None else list(kfs)
        finally:
            self.tracker.close()  # the tracker's own worker threads (local BA) end with the stage


def mask_png_name(pkt: Packet) -> str:
    return f"{pkt.frame.name or f'frame{pkt.frame_id:06d}'}.png"


class WriterWork:
    """Writes each processed frame as it comes: trajectory line (flushed), keyframe line, mask
    PNG (save_masks: the dynamic mask the perception stage produced for this very frame, i.e.
    detected, propagated or external as used; all-zero when the frame had none), and the
    frame's end-to-end latency to the profiler."""

    name = "writer"

    def __init__(self, out_dir: Path, profiler: Profiler, save_masks: bool = False,
                 on_frame: Callable[[FrameEvent], None] | None = None):
        self.out_dir = Path(out_dir)
        self.profiler = profiler
        self.save_masks = save_masks
        self.on_frame = on_frame  # the observers (queue only), after the frame's outputs
        self.traj = None
        self.kf_writer = None
        self.states: dict[str, int] = {s.value: 0 for s in TrackState}
        self.n_written = 0  # frames processed
        self.n_poses = 0  # trajectory lines (frames with a pose)
        self.written_ids: set[int] = set()  # frame ids of those lines (the refined files keep only these)
        self.n_keyframes = 0
        self.last_state = "-"
        self.last_frame_id: int | None = None

    def setup(self) -> None:
        from rgs_edge.io.trajectory import TumTrajectoryWriter

        self.traj = TumTrajectoryWriter(self.out_dir / "trajectory.txt")
        self.kf_writer = TumTrajectoryWriter(self.out_dir / "keyframes.txt")
        if self.save_masks:
            (self.out_dir / "masks").mkdir(parents=True, exist_ok=True)

    def process(self, pkt: Packet) -> None:
        res = pkt.result
        state = res.state.value if res is not None else "NONE"
        if res is not None and res.pose is not None:
            self.traj.write(res.t_sensor_s, res.pose)
            self.n_poses += 1
            self.written_ids.add(pkt.frame_id)
            if pkt.kf_id is not None:
                self.kf_writer.write(res.t_sensor_s, res.pose)
                self.n_keyframes += 1
        if self.save_masks:
            from rgs_edge.io.masks import write_mask

            dynamic = pkt.mask.dynamic if pkt.mask is not None else np.zeros(pkt.frame.depth_m.shape, bool)
            write_mask(self.out_dir / "masks" / mask_png_name(pkt), dynamic)
        self.states[state] = self.states.get(state, 0) + 1
        self.n_written += 1
        self.last_state = state
        self.last_frame_id = pkt.frame_id
        self.profiler.frame_done(pkt.frame_id, pkt.t_arrival_ns, pkt.t_pose_ns or now_ns(), state)
        if self.on_frame is not None and res is not None:
            self.on_frame(FrameEvent(pkt.frame, pkt.mask, res))
        return None

    def teardown(self) -> None:
        for w in (self.traj, self.kf_writer):
            if w is not None:
                w.close()
