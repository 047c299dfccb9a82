"""The source stage thread: opens, reads and closes the Source, and paces recorded sequences.

Pacing (real-time mode on a recorded sequence): frame k is released at
t_host_0 + (t_sensor_k - t_sensor_0), the moment a sensor would have delivered it; the frame is
read *before* its release (a camera delivers decoded frames), and that release time is its
arrival, the base of its end-to-end latency. Without pacing the arrival is Frame.t_host_ns
(stamped by the source when it produced the frame; live sources convert their device clock).
"""

from __future__ import annotations

import logging
import threading

from rgs_edge.core.clock import now_ns
from rgs_edge.core.spans import thread_cpu_ns
from rgs_edge.core.types import StageTiming
from rgs_edge.errors import EndOfStream, RgsEdgeError, StageError
from rgs_edge.profiling.recorder import Profiler
from rgs_edge.runtime.control import RunControl
from rgs_edge.runtime.packet import Packet
from rgs_edge.runtime.threads import lower_this_thread_priority
from rgs_edge.runtime.ring import Ring
from rgs_edge.runtime.stage import put_counting_drops
from rgs_edge.sources.base import Source

log = logging.getLogger(__name__)

STAGE = "source"
READ_TIMEOUT_S = 0.25  # a live read returns None after this, so a stop request is seen quickly


class Pacer:
    """Release times of frames at their own sensor timestamps (speed 1 = real time)."""

    def __init__(self, speed: float = 1.0):
        self.speed = speed
        self._t_host0_ns: int | None = None
        self._t_sensor0_s: float | None = None

    def release_ns(self, t_sensor_s: float, t_now_ns: int) -> int:
        if self._t_host0_ns is None or self._t_sensor0_s is None:
            self._t_host0_ns, self._t_sensor0_s = t_now_ns, t_sensor_s
            return t_now_ns
        return self._t_host0_ns + int(round((t_sensor_s - self._t_sensor0_s) / self.speed * 1e9))


def arrival_ns(t_host_ns: int, t_now_ns: int) -> int:
    """Frame.t_host_ns when it is a plausible past monotonic time, else now."""
    return t_host_ns if 0 < t_host_ns <= t_now_ns else t_now_ns


class SourceThread(threading.Thread):
    def __init__(self, source: Source, outbox: Ring, control: RunControl, profiler: Profiler,
                 max_frames: int | None = None, pacer: Pacer | None = None):
        super().__init__(name="rgs-source", daemon=True)
        self.source = source
        self.outbox = outbox
        self.control = control
        self.profiler = profiler
        self.max_frames = max_frames
        self.pacer = pacer
        self.frames_read = 0
        self.frames_late = 0  # paced frames read after their release time (source too slow)
        self.total_frames: int | None = None  # known length of a recorded sequence (for ETA)
        self.end_of_stream = False
        self.opened = threading.Event()
        self.tid: int | None = None
        self.nice = 0  # nice increment of this thread (runtime.threads.nice), set by the graph

    def run(self) -> None:
        self.tid = threading.get_native_id()
        if self.nice:
            lower_this_thread_priority(self.nice)
        self.profiler.thread(STAGE, self.tid)
        frame_id: int | None = None
        try:
            self.source.open()
            names = self.source.frame_names
            if names is not None:
                self.total_frames = len(names)
            self.opened.set()
            while not self.control.stopping:
                if self.max_frames is not None and self.frames_read >= self.max_frames:
                    break
                t0, c0 = now_ns(), thread_cpu_ns()
                frame_id = None  # a failed read has no frame id; the source's error names the file
                try:
                    frame = self.source.read(timeout_s=READ_TIMEOUT_S)
                except EndOfStream:
                    self.end_of_stream = True
                    break
                t1 = now_ns()
                if frame is None:
                    continue
                frame_id = frame.frame_id
                self.frames_read += 1
                self.profiler.stage(StageTiming(STAGE, frame_id, t0, t0, t1, cpu_ns=thread_cpu_ns() - c0))
                if self.pacer is not None:
                    release = self.pacer.release_ns(frame.t_sensor_s, t1)
                    delay_s = (release - now_ns()) * 1e-9
                    if delay_s > 0 and self.control.stop_event.wait(delay_s):
                        break  # stop requested while waiting: this frame was never "delivered"
                    if delay_s <= 0 and self.frames_read > 1:
                        self.frames_late += 1
                    arrival = max(release, t1) if delay_s <= 0 else release
                else:
                    arrival = arrival_ns(frame.t_host_ns, now_ns())
                if not put_counting_drops(self.outbox, Packet(frame, arrival), self.profiler):
                    break
            frame_id = None
        except RgsEdgeError as e:  # bad input (a frame that cannot be read): keep what was read
            self.control.fail(StageError(STAGE, e, frame_id), drain=True)
        except Exception as e:
            self.control.fail(StageError(STAGE, e, frame_id))
        finally:
            self.opened.set()
            try:
                self.source.close()
            except Exception as e:
                self.control.fail(StageError(STAGE, e))
            finally:
                self.outbox.close()
