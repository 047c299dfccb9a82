"""Stage threads: a thin shell that moves packets ring -> work -> ring and times each item.

A `Work` holds one stage's state and is used only by its own thread (setup, process, teardown
all run there: an ONNX session or a tracker is created, used and released by one thread).
The shell stamps StageTiming per item (queue wait = t_start - t_put; run = until the result is
ready, GPU stages synchronise first; with the thread CPU time of the work, its follow-up after the
result went on included, and its named sub-spans, core.spans), and turns
any exception into a StageError naming the stage and the frame, handed to RunControl, which aborts the run: a failing stage ends the run, never hangs it.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Protocol

from rgs_edge.core import spans
from rgs_edge.core.clock import now_ns
from rgs_edge.core.scheduling import use_realtime_scheduling
from rgs_edge.core.types import StageTiming
from rgs_edge.errors import StageError
from rgs_edge.profiling.recorder import Profiler
from rgs_edge.runtime.control import RunControl
from rgs_edge.runtime.packet import Packet
from rgs_edge.runtime.threads import lower_this_thread_priority
from rgs_edge.runtime.ring import Ring, RingClosed

log = logging.getLogger(__name__)


class Work(Protocol):
    name: str

    def setup(self) -> None: ...

    def process(self, packet: Packet) -> Packet | None: ...

    def teardown(self) -> None: ...


def put_counting_drops(ring: Ring, item: Packet, profiler: Profiler) -> bool:
    """Put into `ring`; a frame pushed out by drop_oldest is recorded. False if the ring closed."""
    try:
        dropped = ring.put(item)
    except RingClosed:
        return False
    if dropped is not None:
        profiler.drop(ring.name, dropped.frame_id)
    return True


class StageThread(threading.Thread):
    """inbox -> work.process -> outbox, until the inbox is closed and drained (or abort)."""

    def __init__(self, work: Work, inbox: Ring, outbox: Ring | None, control: RunControl,
                 profiler: Profiler, sync: Callable[[], None] | None = None, max_age_ms: float = 0.0,
                 max_stale_in_row: int = 1, also_close: tuple[Ring, ...] = (), after_output: Callable[[], None] | None = None):
        super().__init__(name=f"rgs-{work.name}", daemon=True)
        self.work = work
        self.inbox = inbox
        self.outbox = outbox
        self.control = control
        self.profiler = profiler
        self.sync = sync
        self.max_age_ns = int(max_age_ms * 1e6)
        # stale frames dropped one after another at most (then the next one is processed however
        # old): a run of them is a gap in the stream as long as the overload
        self.max_stale_in_row = max_stale_in_row
        self._stale_run = 0
        self.also_close = also_close  # side outputs fed by the work (the tracker's keyframe ring)
        # the work's own follow-up once an item's result is handed on (the tracker's map upkeep):
        # on this thread before the next item, outside the item's run time, inside its CPU time
        self.after_output = after_output
        self.items = 0
        self.stale_dropped = 0
        self.tid: int | None = None
        self.nice = 0  # nice increment of this thread (runtime.threads.nice), set by the graph
        self.rt_priority = 0  # its SCHED_RR priority (runtime.threads.realtime), 0 = normal; by the graph

    @property
    def stage(self) -> str:
        return self.work.name

    def run(self) -> None:
        self.tid = threading.get_native_id()
        if self.nice:
            lower_this_thread_priority(self.nice)
        # Refused is not an error (a user's shell has RLIMIT_RTPRIO 0): the run goes on, said once.
        if self.rt_priority and not use_realtime_scheduling(self.rt_priority):
            log.info("%s stage: SCHED_RR priority %d refused (no CAP_SYS_NICE, RLIMIT_RTPRIO too low): it "
                     "runs under the normal scheduler; give the process LimitRTPRIO=%d (systemd, ulimit -r) "
                     "or set runtime.threads.realtime.%s: 0", self.stage, self.rt_priority, self.rt_priority,
                     self.stage)
        self.profiler.thread(self.stage, self.tid)
        frame_id: int | None = None
        try:
            self.work.setup()
            spans.begin()
            while not self.control.aborted:
                try:
                    pkt, t_put_ns = self.inbox.get()
                except RingClosed:
                    break
                frame_id = pkt.frame_id
                t_start = now_ns()
                if self.max_age_ns and t_start - pkt.t_arrival_ns > self.max_age_ns and \
                        self._stale_run < self.max_stale_in_row:
                    self._stale_run += 1
                    self.stale_dropped += 1
                    self.profiler.drop(f"{self.stage}:stale", frame_id)
                    continue
                self._stale_run = 0
                spans.take()  # nothing from before this item
                c_start = spans.thread_cpu_ns()
                out = self.work.process(pkt)
                if self.sync is not None:
                    self.sync()
                t_end = now_ns()
                handed_on = out is None or self.outbox is None or put_counting_drops(self.outbox, out, self.profiler)
                if handed_on and self.after_output is not None:
                    self.after_output()
                cpu = spans.thread_cpu_ns() - c_start
                self.profiler.stage(StageTiming(self.stage, frame_id, t_put_ns, t_start, t_end,
                                                cpu_ns=cpu, spans=tuple(spans.take())))
                self.items += 1
                if not handed_on:  # the outbox closed
                    break
            frame_id = None
        except Exception as e:  # every failure ends the run with the stage's name, never a hang
            self.control.fail(StageError(self.stage, e, frame_id))
        finally:
            self._finish()

    def _finish(self) -> None:
        try:
            self.work.teardown()
        except Exception as e:
            self.control.fail(StageError(self.stage, e))
        finally:
            for ring in (self.outbox, *self.also_close):
                if ring is not None:
                    ring.close()
