"""Keyframes to the mapper, with DESIGN.md's back-pressure (ORB-SLAM's local-mapping contract).

* The tracker offers each new keyframe through `KeyframeSink.offer` (tracker thread). The
  keyframe queue is capped: offline, the tracker waits for room (every keyframe is mapped);
  real-time, the oldest queued keyframe is dropped (counted, ring "keyframes").
* A new keyframe calls `mapper.interrupt()`, so a refinement slice in progress returns early
  (the mapper honours it once the current keyframe had its minimum iterations).
* `MapperThread` owns the mapper: it takes the next queued keyframe only when
  `mapper.accepts_keyframes()` says so (queued keyframes wait meanwhile), and otherwise refines
  in slices of runtime.refine_slice_s; at the end `mapper.finish()` and
  `mapper.save(OUT/map.ply)`.
* `RestorationWork` (optional, between the two) restores the keyframe's dynamic pixels.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rgs_edge.core.clock import now_ns
from rgs_edge.core import spans
from rgs_edge.core.spans import thread_cpu_ns
from rgs_edge.core.types import Keyframe, MapStats, StageTiming
from rgs_edge.errors import StageError
from rgs_edge.mapping.base import Mapper
from rgs_edge.mapping.config import MapKeyframeConfig
from rgs_edge.mapping.keyframe_select import mapping_keyframe_due
from rgs_edge.observe.base import MapCheckpoint
from rgs_edge.perception.base import Restorer
from rgs_edge.profiling.recorder import Profiler
from rgs_edge.runtime.control import RunControl
from rgs_edge.runtime.packet import KeyframePacket
from rgs_edge.runtime.threads import lower_this_thread_priority
from rgs_edge.runtime.ring import Ring, RingClosed, RingTimeout
from rgs_edge.runtime.stage import put_counting_drops

log = logging.getLogger(__name__)


class KeyframeSink:
    """Tracker side of the hand-off (called in the tracker thread only). Keyframes that are too
    close to the last one handed on (`select`: mapper.keyframes, mapping/keyframe_select.py;
    None = every keyframe) are not queued at all: neither restored nor mapped (counted as
    skipped)."""

    def __init__(self, ring: Ring, mapper: Mapper | None, profiler: Profiler,
                 select: MapKeyframeConfig | None = None):
        self.ring = ring
        self.mapper = mapper  # None when only restoration runs (profiling it without a mapper)
        self.profiler = profiler
        self.select = select if select is not None else MapKeyframeConfig()
        self.offered = 0
        self.skipped = 0
        self._last: tuple[np.ndarray, float] | None = None  # (T_wc, t_sensor_s) last handed on

    def offer(self, kf: Keyframe, t_arrival_ns: int) -> bool:
        self.offered += 1
        T_wc, t_s = np.asarray(kf.pose.T_wc, np.float64), kf.frame.t_sensor_s
        last_T, last_t = self._last if self._last is not None else (None, None)
        if not mapping_keyframe_due(T_wc, t_s, last_T, last_t, self.select):
            self.skipped += 1
            return False
        self._last = (T_wc, t_s)
        if self.mapper is not None:
            self.mapper.interrupt()  # a refinement slice in progress yields to the new keyframe
        return put_counting_drops(self.ring, KeyframePacket(kf, t_arrival_ns), self.profiler)


class RestorationWork:
    """Restore the dynamic pixels of a keyframe (the keyframe restorer: temporal fill from
    earlier keyframes, then Telea/LaMa; perception.factory.build_restorer).
    Owned by the restoration thread; `on_restored` (the restored tracker input's `publish`) is
    called here with each restored keyframe and locks its own state."""

    name = "restoration"

    def __init__(self, restorer: Restorer, on_restored: Callable[[Keyframe], None] | None = None):
        self.restorer = restorer
        self.on_restored = on_restored

    def setup(self) -> None:
        self.restorer.warmup()

    def process(self, pkt: KeyframePacket) -> KeyframePacket:
        pkt.keyframe = self.restorer.restore(pkt.keyframe)
        if self.on_restored is not None:
            self.on_restored(pkt.keyframe)
        return pkt

    def teardown(self) -> None:
        pass


class MapperThread(threading.Thread):
    """Owns the mapper: keyframes first, refinement slices in between, save at the end."""

    STAGE = "mapper"

    def __init__(self, mapper: Mapper, inbox: Ring, control: RunControl, profiler: Profiler,
                 refine_slice_s: float, save_path: Path | None,
                 sync: Callable[[], None] | None = None, stall_s: float = 5.0,
                 on_saved: Callable[[MapCheckpoint], None] | None = None, save_period_s: float = 0.0):
        super().__init__(name="rgs-mapper", daemon=True)
        self.mapper = mapper
        self.inbox = inbox
        self.control = control
        self.profiler = profiler
        self.refine_slice_s = refine_slice_s
        self.save_path = save_path
        self.sync = sync
        self.stall_s = stall_s
        # Observers are told of each save; with save_period_s > 0 the map is also saved that
        # often during the run (here, between slices: never concurrently with refinement).
        self.on_saved = on_saved
        self.save_period_s = save_period_s
        self._last_save_ns = now_ns()
        self.forced = 0  # keyframes inserted although the mapper did not accept them (stall)
        self.inserted = 0
        self.refines = 0
        self.interrupted = 0
        self.last_stats: MapStats | None = None
        self.tid: int | None = None
        self.nice = 0  # nice increment of this thread (runtime.threads.nice), set by the graph

    def _stamp(self, stage: str, frame_id: int, t_put: int, t_start: int, cpu_start_ns: int) -> None:
        if self.sync is not None:
            self.sync()
        self.profiler.stage(StageTiming(stage, frame_id, t_put, t_start, now_ns(),
                                        cpu_ns=thread_cpu_ns() - cpu_start_ns, spans=tuple(spans.take())))

    def _refine(self, last_fid: int) -> int:
        """One refinement slice -> iterations done (0: the mapper had nothing to do)."""
        t0, c0 = now_ns(), thread_cpu_ns()
        self.last_stats = self.mapper.refine(self.refine_slice_s)
        self.refines += 1
        self.interrupted += bool(self.last_stats.interrupted)
        self._stamp(f"{self.STAGE}.refine", last_fid, t0, t0, c0)
        return int(self.last_stats.iterations)

    def _save(self) -> None:
        self.mapper.save(self.save_path)
        self._last_save_ns = now_ns()
        if self.on_saved is not None:
            n = self.last_stats.n_gaussians if self.last_stats is not None else 0
            self.on_saved(MapCheckpoint(self.save_path, n, self._last_save_ns))

    def _periodic_save(self) -> None:
        if (self.save_period_s > 0 and self.save_path is not None and self.inserted
                and now_ns() - self._last_save_ns >= self.save_period_s * 1e9):
            self._save()

    def run(self) -> None:
        self.tid = threading.get_native_id()
        if self.nice:
            lower_this_thread_priority(self.nice)
        self.profiler.thread(self.STAGE, self.tid)
        spans.begin()  # the mapper's `mapper.step` spans go with the slice that ran them
        last_fid = -1
        idle = False  # the last slice did no work: wait for a keyframe instead of polling
        refused_idle_since: int | None = None  # refusing keyframes while doing no work
        try:
            while not self.control.aborted:
                accepts = self.inserted == 0 or self.mapper.accepts_keyframes()
                forcing = False
                if not accepts and refused_idle_since is not None \
                        and now_ns() - refused_idle_since > self.stall_s * 1e9:
                    # A mapper that neither accepts nor works would stall the run: insert anyway.
                    accepts = forcing = True
                if not accepts:
                    if self.control.stopping and self.inbox.closed:
                        break  # stopped by a signal: queued keyframes are not mapped
                    self._periodic_save()
                    if self._refine(last_fid) == 0:  # no work done and no keyframe wanted: back off
                        refused_idle_since = refused_idle_since or now_ns()
                        self.control.abort_event.wait(self.refine_slice_s)
                    else:
                        refused_idle_since = None
                    continue
                try:
                    # Nothing to refine: wait for a keyframe (a slice at most). Else only look.
                    timeout = None if self.inserted == 0 else (self.refine_slice_s if idle else 0.0)
                    pkt, t_put = self.inbox.get(timeout_s=timeout)
                except RingTimeout:
                    self._periodic_save()
                    idle = self._refine(last_fid) == 0
                    continue
                except RingClosed:
                    break
                t0, c0 = now_ns(), thread_cpu_ns()
                last_fid = pkt.frame_id
                if forcing:
                    self.forced += 1
                    log.warning("mapper refused keyframes for %.1f s without refining; inserting "
                                "keyframe %d anyway", self.stall_s, pkt.keyframe.kf_id)
                self.mapper.insert_keyframe(pkt.keyframe)
                self.inserted += 1
                idle, refused_idle_since = False, None
                self._stamp(self.STAGE, last_fid, t_put, t0, c0)
                self._periodic_save()
            self.mapper.finish()
            if self.save_path is not None and self.inserted:
                self._save()
        except Exception as e:
            self.control.fail(StageError(self.STAGE, e, last_fid if last_fid >= 0 else None))
