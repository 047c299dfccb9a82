"""Small fake stages for the runtime tests: a frame source, a tracker and a mapper with
configurable service times and failures. They implement the real protocols (Source, Tracker,
Mapper), so the pipeline under test is the real one."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from rgs_edge.core.clock import now_ns
from rgs_edge.core.types import Frame, Intrinsics, MapStats, Pose, TrackResult, TrackState
from rgs_edge.errors import EndOfStream


class FakeSource:
    """n frames of (h, w) at `fps` sensor rate; read costs `read_s`; raises at frame `fail_at`."""

    def __init__(self, n: int = 50, width: int = 64, height: int = 48, fps: float = 30.0,
                 read_s: float = 0.0, fail_at: int | None = None, t0_s: float = 1000.0):
        self.n, self.fps, self.read_s, self.fail_at, self.t0_s = n, fps, read_s, fail_at, t0_s
        self._intr = Intrinsics(50.0, 50.0, width / 2, height / 2, width, height)
        self._rgb = np.zeros((height, width, 3), np.uint8)
        self._depth = np.ones((height, width), np.float32)
        self._i = 0
        self.opened = self.closed = False
        self.read_threads: set[str] = set()
        self.counts = {"read": 0, "skipped": 0, "skip_reasons": {}}

    @property
    def intrinsics(self) -> Intrinsics:
        return self._intr

    @property
    def name(self) -> str:
        return "fake"

    @property
    def frame_names(self) -> list[str]:
        return [self.frame_name(i) for i in range(self.n)]

    def frame_name(self, i: int) -> str:
        return f"{self.t0_s + i / self.fps:.6f}"

    def open(self) -> None:
        self.opened = True
        self._i = 0

    def read(self, timeout_s: float | None = None) -> Frame | None:
        self.read_threads.add(threading.current_thread().name)
        if self._i >= self.n:
            raise EndOfStream("fake: end")
        if self.fail_at is not None and self._i == self.fail_at:
            raise OSError(f"fake read failure at frame {self._i}")
        if self.read_s:
            time.sleep(self.read_s)
        i = self._i
        self._i += 1
        self.counts["read"] += 1
        return Frame(i, self.t0_s + i / self.fps, now_ns(), self._rgb, self._depth, self._intr,
                     name=self.frame_name(i))

    def close(self) -> None:
        self.closed = True


def pose_x(x: float) -> Pose:
    T = np.eye(4)
    T[0, 3] = x
    return Pose(T)


class FakeTracker:
    """Pose x = frame_id * 0.01; every `kf_every`-th frame is a keyframe; sleeps `track_s`."""

    def __init__(self, intrinsics: Intrinsics, track_s: float = 0.0, fail_at: int | None = None,
                 kf_every: int = 5, final: bool = False):
        self.intrinsics, self.track_s, self.fail_at, self.kf_every = intrinsics, track_s, fail_at, kf_every
        self.threads: set[str] = set()
        self.seen: list[int] = []
        self.upkeeps: list[int | None] = []  # the frame tracked last at each upkeep() call
        self._final = final
        self._kfs: list[tuple[int, float, Pose]] = []
        self._all: list[tuple[int, float, Pose]] = []
        self.closed = False

    def track(self, frame: Frame, mask) -> TrackResult:
        self.threads.add(threading.current_thread().name)
        if self.fail_at is not None and frame.frame_id == self.fail_at:
            raise ValueError(f"fake tracker failure at frame {frame.frame_id}")
        if self.track_s:
            time.sleep(self.track_s)
        self.seen.append(frame.frame_id)
        pose = pose_x(frame.frame_id * 0.01)
        kf = frame.frame_id % self.kf_every == 0
        kf_id = len(self._kfs) if kf else None
        if kf:
            self._kfs.append((frame.frame_id, frame.t_sensor_s, pose_x(frame.frame_id * 0.01 + 1.0)))
        self._all.append((frame.frame_id, frame.t_sensor_s, pose_x(frame.frame_id * 0.01 + 2.0)))
        state = TrackState.INITIALIZING if frame.frame_id == 0 else TrackState.OK
        return TrackResult(frame.frame_id, frame.t_sensor_s, state, pose, 100, 80, 60, kf, kf_id)

    def upkeep(self) -> None:
        self.upkeeps.append(self.seen[-1] if self.seen else None)

    def reset(self) -> None:
        pass

    def keyframe_poses(self):
        return list(self._kfs)

    def counts(self) -> dict[str, int]:
        return {"keyframes": len(self._kfs)}

    def final_trajectory(self):
        """The refined trajectory only when asked for (`final`); None keeps the online one."""
        return list(self._all) if self._final else None

    def close(self) -> None:
        self.closed = True


class FakeMapper:
    """Records the Mapper calls; `insert_s`/`refine_s` service times; refine honours interrupt;
    like the real mapper, it accepts the next keyframe only after `min_refines` refine slices."""

    def __init__(self, insert_s: float = 0.0, refine_s: float = 0.01, min_refines: int = 0,
                 fail_on_insert: int | None = None):
        self.insert_s, self.refine_s, self.min_refines, self.fail_on_insert = insert_s, refine_s, min_refines, fail_on_insert
        self._refines_since_insert = 0
        self.inserted_after_refines: list[int] = []
        self.inserted: list[int] = []
        self.refines = 0
        self.interrupts = 0
        self.saved: Path | None = None
        self.finished = False
        self._interrupt = threading.Event()
        self.threads: set[str] = set()

    def warmup(self):
        pass

    def accepts_keyframes(self) -> bool:
        return not self.inserted or self._refines_since_insert >= self.min_refines

    def insert_keyframe(self, kf) -> None:
        self.threads.add(threading.current_thread().name)
        if self.fail_on_insert is not None and len(self.inserted) == self.fail_on_insert:
            raise RuntimeError("fake mapper failure")
        if self.insert_s:
            time.sleep(self.insert_s)
        self.inserted.append(kf.kf_id)
        self.inserted_after_refines.append(self._refines_since_insert)
        self._refines_since_insert = 0

    def refine(self, budget_s: float) -> MapStats:
        self.threads.add(threading.current_thread().name)
        self.refines += 1
        self._refines_since_insert += 1
        interrupted = self._interrupt.wait(min(budget_s, self.refine_s))
        self._interrupt.clear()
        return MapStats(0, 1, 0.0, 0.0, interrupted)

    def interrupt(self) -> None:
        self.interrupts += 1
        self._interrupt.set()

    def finish(self) -> None:
        self.finished = True

    def save(self, path: Path) -> None:
        self.saved = Path(path)
        Path(path).write_text("ply\n")
