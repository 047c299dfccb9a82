"""One run, from the main thread: start the stage threads, watch them, stop them, finish.

The main thread only supervises: a stop request, signals (SIGINT/SIGTERM stop gracefully), the
drain deadline after a stop, errors of the stages (the first one aborts the run and is raised
after every output is written), progress, system probes and the periodic run.json.

`run_pipeline` (the CLI's entry) builds the parts from the config (runtime/build.py); `run_parts`
runs any set of parts (tests and benchmarks use it with their own stages).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from rgs_edge.core.clock import now_ns
from rgs_edge.errors import ConfigError, OutputError, StageError
from rgs_edge.observe.base import RunStart, RunStatus
from rgs_edge.runtime.build import PipelineParts, build_parts
from rgs_edge.runtime.gc_pauses import frozen_heap
from rgs_edge.runtime.graph import Graph
from rgs_edge.runtime.observing import system_readings
from rgs_edge.runtime.outputs import RunRecord, finalise, models_providers, prepare_out_dir, run_counts
from rgs_edge.runtime.progress import Progress, format_progress
from rgs_edge.runtime.signals import stop_on_signals

log = logging.getLogger(__name__)

POLL_S = 0.05  # main-thread supervision period


@dataclass(frozen=True, slots=True)
class RunSummary:
    out_dir: Path
    status: str  # "finished" (end of stream / max_frames) | "stopped" (signal or stop request)
    stop_reason: str
    frames_read: int  # delivered by the source
    frames_processed: int  # written (trajectory line if tracked)
    frames_tracked: int  # state OK or RELOCALIZED
    frames_lost: int
    frames_dropped: int  # real-time mode: stale frames dropped by the rings
    frames_skipped: int  # skipped by the source (unreadable files; source.counts)
    keyframes: int
    wall_s: float
    fps: float  # frames processed / wall time
    trajectory_path: Path
    keyframes_path: Path
    run_json_path: Path
    report_paths: tuple[Path, ...] = field(default_factory=tuple)

    def describe(self) -> str:
        return (f"{self.status}: {self.frames_processed} frames processed "
                f"({self.frames_tracked} tracked, {self.frames_lost} lost, {self.frames_dropped} dropped, "
                f"{self.frames_skipped} skipped), {self.keyframes} keyframes, "
                f"{self.wall_s:.1f} s, {self.fps:.1f} fps")


class Supervisor:
    """Runs one graph to its end (main thread; the graph's threads report through RunControl)."""

    def __init__(self, graph: Graph, record: RunRecord):
        self.graph = graph
        self.record = record

    def run(self, progress: bool, stop: threading.Event | None, handle_signals: bool) -> None:
        g, rec = self.graph, self.record
        ctl, prof_cfg, rt = g.control, g.prof_cfg, g.rt
        probe = None
        if prof_cfg.enabled:
            from rgs_edge.profiling.probes import SystemProbe

            probe = SystemProbe(g.names_by_tid, gpu=prof_cfg.gpu_probe)
            rec.gpu_backend = probe.gpu_backend
            if prof_cfg.plots:
                from rgs_edge.profiling.plots import preload

                preload()  # so the plots of a signal-driven stop are written well within 2 s
        from rgs_edge.runtime.malloc import apply_malloc_tuning
        from rgs_edge.runtime.threads import apply_thread_limits

        apply_thread_limits(rt.threads)  # the stages' libraries are imported by now
        apply_malloc_tuning(rt.malloc)
        bar = Progress(progress, rt.progress_log_period_s)
        self._output(rec.write)
        if g.observers:
            g.observers.start(RunStart(g.out_dir, g.parts.source_spec, tuple(g.stages), None,
                                       models_providers(g)))
        period = {"sample": int(prof_cfg.sample_period_s * 1e9),
                  "run_json": int(rt.run_json_period_s * 1e9), "flush": 500_000_000,
                  "progress": 250_000_000}
        last = dict.fromkeys(period, now_ns())
        # first system sample soon after the start: it primes the per-thread CPU counters
        last["sample"] -= max(0, period["sample"] - 200_000_000)
        with frozen_heap(rt.gc_freeze), stop_on_signals(ctl, enabled=handle_signals):
            for th in g.threads:
                th.start()
            try:
                while any(th.is_alive() for th in g.threads):
                    for th in g.threads:
                        th.join(POLL_S / len(g.threads))
                    t = now_ns()
                    if stop is not None and stop.is_set():
                        ctl.request_stop("stop requested")
                    if (ctl.stopping and not ctl.aborted and ctl.t_stop_ns
                            and t - ctl.t_stop_ns > rt.stop_drain_s * 1e9):
                        log.warning("queued frames not drained within %.1f s: discarded", rt.stop_drain_s)
                        ctl.abort("drain timeout")
                    if t - last["sample"] >= period["sample"] and (probe is not None or g.observers):
                        last["sample"] = t
                        sample = probe.sample() if probe is not None else None
                        if sample is not None:
                            g.profiler.sample({**sample, "occ": {r.name: len(r) for r in ctl.rings}})
                        if g.observers:
                            g.observers.status(self.observer_status(sample))
                    if t - last["flush"] >= period["flush"]:
                        last["flush"] = t
                        self._output(g.profiler.flush)
                    if t - last["run_json"] >= period["run_json"]:
                        last["run_json"] = t
                        self._output(rec.write)
                    if t - last["progress"] >= period["progress"]:
                        last["progress"] = t
                        bar.update(self.progress_text())
            except KeyboardInterrupt:  # signal handling off (not the main thread's handler)
                ctl.abort("interrupted")
                raise
            except BaseException:  # the supervisor itself failed: stop the stages before joining
                ctl.abort("supervisor error")
                raise
            finally:
                for th in g.threads:
                    th.join(timeout=2.0)
                    if th.is_alive():
                        log.error("thread %s did not stop (blocked in a native call?)", th.name)
                rec.t_end_ns = now_ns()
                bar.update(self.progress_text())
                bar.close()
                if probe is not None:
                    try:
                        g.profiler.sample({**probe.sample(), "occ": {r.name: len(r) for r in ctl.rings}})
                    finally:
                        probe.close()

    def observer_status(self, sample: dict | None = None) -> RunStatus:
        """The run as the observers see it now (reads counters the stage threads write)."""
        g = self.graph
        stats = g.mapper_thread.last_stats if g.mapper_thread is not None else None
        return RunStatus(
            t_host_ns=now_ns(), frames_in=g.source_thread.frames_read, frames_processed=g.writer.n_written,
            frames_dropped=g.frames_dropped(), frames_skipped=int(dict(g.parts.source.counts).get("skipped", 0) or 0),
            fps=float(g.profiler.agg.throughput_fps() or 0.0),
            tracking_state=g.writer.last_state if g.writer.last_frame_id is not None else "",
            keyframes=g.tracker.n_keyframes, n_gaussians=stats.n_gaussians if stats is not None else 0,
            ring_occupancy={r.name: len(r) for r in g.control.rings},
            ring_capacity={r.name: r.capacity for r in g.control.rings}, system=system_readings(sample),
            models=models_providers(g))

    def close_observers(self) -> StageError | None:
        """Last status, then flush and close the observers (after the threads ended); their
        failure, if any (logged here, raised by run_parts once the outputs are written)."""
        obs = self.graph.observers
        if not obs:
            return None
        try:
            obs.status(self.observer_status())
            obs.close()
        except StageError as e:
            log.error("%s", e)
            return e
        return None

    def _output(self, write) -> None:
        """An output write of the main thread; a full or read-only disk fails the run (the stages
        stop, everything already written stays) instead of killing the supervisor."""
        try:
            write()
        except OutputError as e:
            self.graph.control.fail(StageError("outputs", e))

    def progress_text(self) -> str:
        g = self.graph
        return format_progress(g.writer.n_written, g.frames_total(), g.profiler.agg.throughput_fps(),
                               g.writer.last_state, g.frames_dropped())


def run_parts(cfg, parts: PipelineParts, out_dir: Path, max_frames: int | None = None,
              progress: bool = True, save_masks: bool = False, stop: threading.Event | None = None,
              handle_signals: bool = True, overwrite: bool = False) -> RunSummary:
    """Run the given parts until the source ends, `max_frames`, a signal or `stop` is set.

    out_dir is locked for the run (io.outdir.OutDir); one that holds another run is refused
    (OutputError) unless `overwrite`, which removes that run's files first.
    Raises the first stage's StageError after every output (trajectory, reports, run.json) has
    been written; its `run_json` names the run.json that holds its traceback. SIGINT/SIGTERM (when `handle_signals` and called from the main thread) stop the
    run gracefully: it returns normally with status "stopped". A part that lacks a method of its
    Protocol is a TypeError before anything is written.
    """
    parts.check()  # a caller may have replaced parts since they were made
    held = prepare_out_dir(out_dir, overwrite=overwrite)
    out_dir = held.path
    try:
        started_at, t_start_ns = datetime.now(timezone.utc).isoformat(timespec="seconds"), now_ns()
        graph = Graph(cfg, parts, out_dir, max_frames, save_masks)
        record = RunRecord(graph, started_at, t_start_ns)
        supervisor = Supervisor(graph, record)
        try:
            supervisor.run(progress, stop, handle_signals)
        finally:
            reports = finalise(record)
            observer_error = supervisor.close_observers()
    finally:
        held.release()
    if graph.control.error is not None:
        err = graph.control.error
        err.run_json = out_dir / "run.json"
        raise err
    if observer_error is not None:  # the outputs are complete; an observer's failure is not hidden
        raise observer_error
    c = run_counts(graph)
    wall = record.wall_s()
    return RunSummary(
        out_dir=out_dir, status=record.status, stop_reason=graph.control.stop_reason,
        frames_read=c["frames_read"], frames_processed=c["frames_processed"],
        frames_tracked=c["frames_tracked"], frames_lost=c["frames_lost"],
        frames_dropped=c["frames_dropped"], frames_skipped=c["frames_skipped"],
        keyframes=c["keyframes"], wall_s=wall, fps=c["frames_processed"] / wall if wall > 0 else 0.0,
        trajectory_path=out_dir / "trajectory.txt", keyframes_path=out_dir / "keyframes.txt",
        run_json_path=out_dir / "run.json", report_paths=reports,
    )


def run_pipeline(cfg, source_spec: str, out_dir: Path, masks_dir: Path | None = None,
                 max_frames: int | None = None, progress: bool = True, save_masks: bool = False,
                 stop: threading.Event | None = None, handle_signals: bool = True,
                 overwrite: bool = False) -> RunSummary:
    """Run SLAM on `source_spec` with the stages `cfg` asks for, writing into `out_dir`:

    trajectory.txt (every processed frame, TUM, flushed per line; replaced at the end by the
    tracker's refined final_trajectory() when it offers one, the online poses then kept in
    trajectory_online.txt), keyframes.txt, run.json (rewritten atomically every
    runtime.run_json_period_s and at the end), masks/<frame name>.png (save_masks),
    timings.jsonl and the reports (report.json, report.md, PNG plots, trace.json).
    Raises StageError (a stage failed; outputs still written), SourceError/ConfigError (setup).
    """
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"max_frames: must be >= 1, got {max_frames}")
    parts = build_parts(cfg, source_spec, masks_dir, Path(out_dir))
    from rgs_edge.observe.factory import make_observers  # viewer when observe.* asks for one

    parts.observers = make_observers(cfg.observe, Path(out_dir))
    return run_parts(cfg, parts, Path(out_dir), max_frames=max_frames, progress=progress,
                     save_masks=save_masks, stop=stop, handle_signals=handle_signals, overwrite=overwrite)
