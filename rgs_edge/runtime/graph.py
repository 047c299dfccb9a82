"""The stage threads of one run and the bounded rings between them (DESIGN.md §1).

    source ─ring─▶ perception ─ring─▶ tracker ─ring─▶ writer          (per frame)
                    (optional)           └─keyframes─▶ restoration ─ring─▶ mapper  (optional)

* offline mode: frame rings `block` (capacity runtime.ring_capacity): every frame processed.
* real-time mode: frame rings `drop_oldest` (runtime.realtime_ring_capacity, default 1: a
  stage always takes the newest frame), recorded sequences paced at their timestamps; drops are
  counted per ring. The writer's ring always blocks: a frame that has a pose is always written.
* The keyframe ring is capped (runtime.keyframe_queue_capacity): offline the tracker waits for
  room, real-time the oldest keyframe is dropped.
* Pose feedback: the tracker stage reports every result into `parts.pose_feedback`, which the
  perception stage's scheduler and tracker input read (perception/pose_feedback.py).
* Observers (`parts.observers`, runtime/observing.py): the profiler tells them every timing,
  the writer every frame, restoration (or the tracker, without restoration) every keyframe,
  the mapper thread every map save; they only queue.

`Graph` builds everything and starts nothing; runtime/supervisor.py starts, watches and joins
the threads.
"""

from __future__ import annotations

import sys
from pathlib import Path

from rgs_edge.profiling.config import effective
from rgs_edge.profiling.recorder import Profiler
from rgs_edge.runtime.build import PipelineParts
from rgs_edge.runtime.control import RunControl
from rgs_edge.runtime.mapper_stage import KeyframeSink, MapperThread, RestorationWork
from rgs_edge.runtime.observing import keyframe_hook, restored_hook
from rgs_edge.runtime.ring import Ring
from rgs_edge.runtime.source_stage import Pacer, SourceThread
from rgs_edge.runtime.stage import StageThread
from rgs_edge.runtime.workers import PerceptionWork, TrackerWork, WriterWork


def cuda_sync() -> None:
    """torch.cuda.synchronize() when torch holds a CUDA context (GPU stages' end stamp)."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


class Graph:
    """One run's rings, stage works and threads, wired from the config and checked parts
    (PipelineParts.check) into an existing out_dir.

    Thread ownership: built and read by the main thread; each Work belongs to its stage thread,
    whose plain int counters the main thread only reads (progress, run.json)."""

    def __init__(self, cfg, parts: PipelineParts, out_dir: Path, max_frames: int | None = None,
                 save_masks: bool = False):
        self.cfg = cfg
        self.rt = rt = cfg.runtime
        self.prof_cfg = effective(cfg.profiling)
        self.parts = parts
        self.out_dir = Path(out_dir)
        self.realtime = realtime = rt.mode == "realtime"
        self.control = control = RunControl()
        sync = cuda_sync if self.prof_cfg.gpu_sync else None

        masking = parts.masks is not None or parts.detector is not None
        frame_stages = ["source"] + (["perception"] if masking else []) + ["tracker", "writer"]
        kf_stages = (["restoration"] if parts.restorer is not None else []) \
            + (["mapper"] if parts.mapper is not None else [])
        self.frame_stages, self.stages = frame_stages, frame_stages + kf_stages
        self.observers = observers = parts.observers
        self.profiler = profiler = Profiler(self.out_dir if self.prof_cfg.enabled else None,
                                            record=self.prof_cfg.record_timings,
                                            trace_max_records=self.prof_cfg.trace_max_records,
                                            frame_stages=tuple(frame_stages),
                                            on_stage=observers.timing if observers else None)

        self._frame_rings: set[str] = set()  # rings that carry frames (keyframe rings do not)

        def frame_ring(name: str) -> Ring:
            self._frame_rings.add(name)
            if realtime:
                return control.add_ring(Ring(name, rt.realtime_ring_capacity, "drop_oldest"))
            return control.add_ring(Ring(name, rt.ring_capacity, "block"))

        # the source stage
        pacer = Pacer() if realtime and rt.pace and not parts.live else None
        ring = frame_ring("source>" + frame_stages[1])
        self.source_thread = SourceThread(parts.source, ring, control, profiler,
                                          max_frames=max_frames, pacer=pacer)
        self.threads: list[SourceThread | StageThread | MapperThread] = [self.source_thread]
        max_age = rt.max_frame_age_ms if realtime else 0.0
        # perception
        self.perception: PerceptionWork | None = None
        if masking:
            self.perception = PerceptionWork(parts.masks, parts.detector, parts.tracker_input)
            nxt = frame_ring("perception>tracker")
            self.threads.append(StageThread(self.perception, ring, nxt, control, profiler,
                                            sync=sync, max_age_ms=max_age,
                                            max_stale_in_row=rt.max_stale_in_row))
            ring = nxt
        # keyframes -> [restoration] -> [mapper]
        self.kf_sink: KeyframeSink | None = None
        self.restoration: RestorationWork | None = None
        self.mapper_thread: MapperThread | None = None
        kf_ring = None
        if kf_stages:
            kf_policy = "drop_oldest" if realtime else "block"
            kf_ring = control.add_ring(Ring("keyframes", rt.keyframe_queue_capacity, kf_policy))
            # mapper.keyframes thins the keyframes for the mapper; restoration alone (feeding the
            # tracker, restoration.tracker_input) takes every one
            self.kf_sink = KeyframeSink(kf_ring, parts.mapper, profiler,
                                        cfg.mapper.keyframes if parts.mapper is not None else None)
            mapper_in = kf_ring
            if parts.restorer is not None:
                mapper_in = None if parts.mapper is None else control.add_ring(
                    Ring("restoration>mapper", rt.keyframe_queue_capacity, kf_policy))
                publish = parts.tracker_input.publish if parts.tracker_input is not None else None
                if observers:
                    publish = restored_hook(publish, observers.keyframe)
                self.restoration = RestorationWork(parts.restorer, on_restored=publish)
                self.threads.append(StageThread(self.restoration, kf_ring, mapper_in, control, profiler,
                                                sync=sync))
            if parts.mapper is not None:
                self.mapper_thread = MapperThread(parts.mapper, mapper_in, control, profiler,
                                                  rt.refine_slice_s, self.out_dir / "map.ply", sync=sync,
                                                  stall_s=rt.mapper_stall_s,
                                                  on_saved=observers.map_checkpoint if observers else None,
                                                  save_period_s=cfg.observe.map_period_s if cfg.observe.viewer_on else 0.0)
        # tracker -> writer (the writer's ring blocks in every mode)
        offer = self.kf_sink.offer if self.kf_sink else None
        if observers and self.restoration is None:  # keyframes reach the observers as tracked
            offer = keyframe_hook(offer, observers.keyframe)
        self.tracker = TrackerWork(parts.make_tracker, offer,
                                   pose_feedback=parts.pose_feedback, observers=tuple(parts.track_observers))
        writer_ring = control.add_ring(Ring("tracker>writer", max(rt.ring_capacity, 8), "block"))
        self.tracker_thread = StageThread(self.tracker, ring, writer_ring, control, profiler,
                                          max_age_ms=max_age, max_stale_in_row=rt.max_stale_in_row,
                                          also_close=(kf_ring,) if kf_ring is not None else (),
                                          after_output=self.tracker.after_output)
        self.threads.append(self.tracker_thread)
        self.writer = WriterWork(self.out_dir, profiler, save_masks=save_masks,
                                 on_frame=observers.frame if observers else None)
        self.threads.append(StageThread(self.writer, writer_ring, None, control, profiler))
        if self.mapper_thread is not None:
            self.threads.append(self.mapper_thread)
        for th in self.threads:
            th.nice = rt.threads.nice.for_stage(th.name.removeprefix("rgs-"))
            # the mapper's thread runs its own loop, never real-time
            if isinstance(th, StageThread) and rt.threads.realtime.in_mode(rt.mode):
                th.rt_priority = rt.threads.realtime.for_stage(th.name.removeprefix("rgs-"))

    def names_by_tid(self) -> dict[int, str]:
        """Stage thread ids (known once each thread runs) -> stage names ("rgs-<stage>")."""
        return {th.tid: th.name.removeprefix("rgs-") for th in self.threads if th.tid is not None}

    def frames_total(self) -> int | None:
        """Frames this run will read, when known (a recorded sequence, or max_frames)."""
        total = self.source_thread.total_frames
        mf = self.source_thread.max_frames
        if total is None:
            return mf
        return min(total, mf) if mf is not None else total

    def frames_dropped(self) -> int:
        """Frames the frame rings dropped (real-time mode); keyframes dropped on the way to
        restoration or the mapper are not frames (each was processed and written)."""
        # a frame ring's own drops, and frames a frame stage found stale ("tracker:stale")
        return sum(n for name, n in self.profiler.agg.drops.items()
                   if name in self._frame_rings or name.partition(":")[0] in self.frame_stages)
