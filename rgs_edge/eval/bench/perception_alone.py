"""`rgs-edge bench pipeline`: the perception stage alone, on the poses of a run.

The mask scheduler of the run's config on this thread, no other stage running, fed the
sequence's frames and, in the tracker's place, the run's online poses (trajectory_online.txt) and
keyframe requests (keyframes.txt) with the run's pose lag: the work the stage did in that run
(detections on the same frames, motion checks against the same poses), less the tracker-residual
regions (the tracker's outliers are not saved; that part cost 0.1-0.3 ms per frame in the runs).
Its thread CPU per frame against the stage's in the run is what the other stages' memory traffic
and preemptions cost perception: the same code, the same work.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgs_edge.core.spans import thread_cpu_ns
from rgs_edge.core.types import Frame, Mask, Pose
from rgs_edge.sources.base import frames_of


@dataclass(frozen=True, slots=True)
class PerceptionAlone:
    frames: int
    p50_ms: float  # wall time of mask_for, median over frames
    cpu_ms_per_frame: float  # this thread's CPU time in mask_for, mean over frames


def _by_timestamp(path: Path) -> dict[float, Pose]:
    from rgs_edge.io.trajectory import read_tum_trajectory

    ts, poses = read_tum_trajectory(path)
    return {round(float(t), 6): p for t, p in zip(ts, poses)}


def perception_alone(cfg, source_spec: str, run_dir: Path, frames: int,
                     on_mask: Callable[[Frame, Mask], None] | None = None) -> PerceptionAlone:
    """The mask scheduler of `cfg` on this thread over `frames` frames of the source, with the poses
    and keyframes of the run in run_dir (module docstring); decoding is outside the timed part.
    on_mask(frame, mask) gets each mask (outside the timed part)."""
    from rgs_edge.perception.factory import build_detector, build_mask_scheduler
    from rgs_edge.sources.factory import open_source

    run_dir = Path(run_dir)
    poses = _by_timestamp(run_dir / "trajectory_online.txt")
    keyframes = set(_by_timestamp(run_dir / "keyframes.txt"))
    sched = build_mask_scheduler(cfg.perception, build_detector(cfg.perception))
    if sched is None:
        return PerceptionAlone(0, float("nan"), float("nan"))
    lag = cfg.perception.schedule.pose_lag_frames
    src = open_source(source_spec, cfg)
    src.open()
    seen: deque = deque()  # (frame_id, t_sensor_s) read, not yet reported, in reading order
    wall, cpu = [], 0
    try:
        sched.warmup()
        for frame in frames_of(src, frames):
            seen.append((frame.frame_id, frame.t_sensor_s))
            # the tracker's reports up to the frame the mask waits for (frame_id - lag; live,
            # lag 0, the previous frame's at best)
            while seen and seen[0][0] <= frame.frame_id - max(lag, 1):
                fid, t = seen.popleft()
                key = round(float(t), 6)
                sched.feedback.note_tracked(fid, poses.get(key), key in keyframes)
            t0, c0 = time.perf_counter_ns(), thread_cpu_ns()
            mask = sched.mask_for(frame)
            wall.append(time.perf_counter_ns() - t0)
            cpu += thread_cpu_ns() - c0
            if on_mask is not None:
                on_mask(frame, mask)
    finally:
        src.close()
        sched.close()
    return PerceptionAlone(len(wall), float(np.median(wall)) * 1e-6 if wall else float("nan"),
                           cpu * 1e-6 / max(1, len(wall)))
