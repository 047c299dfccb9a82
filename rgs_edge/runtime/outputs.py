"""Files written beside a run: run.json, the refined final trajectory, keyframes, the reports.

Every write goes through io/atomic.py (temp + fsync + rename), so a reader, or a run killed
mid-write, only ever sees a complete old or a complete new file, and a good file is never
removed or renamed before its replacement is durable. `RunRecord` is run.json (what the run is,
gathered once; how it goes, rewritten by the supervisor); `finalise` writes what a run leaves
when its threads have ended, run.json last. A full or read-only disk fails the run (OutputError,
status `failed` with the reason) and keeps everything written before.
"""

from __future__ import annotations

import dataclasses
import logging
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from rgs_edge.core.clock import now_ns
from rgs_edge.core.types import Pose
from rgs_edge.errors import OutputError, StageError
from rgs_edge.io.atomic import (SpaceReserve, atomic_write_json, atomic_write_text, durable_link_copy,
                                write_with_reserve)

if TYPE_CHECKING:
    from rgs_edge.runtime.graph import Graph

log = logging.getLogger(__name__)

RUN_SCHEMA = "rgs-edge.run"
RUN_SCHEMA_VERSION = 2  # 2: `error` is an object (message, stage, frame_id, bug, traceback)


def write_tum_atomic(path: Path, poses: list[tuple[int, float, Pose]]) -> int:
    """Write (frame_id, t_sensor_s, pose) rows as a TUM file atomically; -> rows written."""
    from rgs_edge.io.trajectory import TUM_HEADER, format_tum_line

    rows = sorted(poses, key=lambda r: r[1])
    atomic_write_text(Path(path), TUM_HEADER + "\n" + "".join(f"{format_tum_line(t_s, pose)}\n"
                                                            for _f, t_s, pose in rows))
    return len(rows)


def finalize_trajectories(out_dir: Path, final: list | None, keyframes: list | None) -> dict:
    """Replace the online outputs by the tracker's refined ones when it offered them.

    OUT/trajectory_online.txt becomes a durable copy of the online trajectory (a hard link: no
    space needed), then the refined trajectory replaces OUT/trajectory.txt atomically, and
    OUT/keyframes.txt is rewritten with the refined keyframe poses. If any step fails (a full
    disk: OutputError), trajectory.txt still holds the online poses. -> {name: rows} replaced.
    """
    out_dir = Path(out_dir)
    done: dict = {}
    traj = out_dir / "trajectory.txt"
    if final:
        if traj.exists():
            durable_link_copy(traj, out_dir / "trajectory_online.txt")
            done["trajectory_online.txt"] = "online poses"
        done["trajectory.txt"] = write_tum_atomic(traj, final)
    if keyframes:
        done["keyframes.txt"] = write_tum_atomic(out_dir / "keyframes.txt", keyframes)
    return done


def error_info(err: BaseException | None) -> dict | None:
    """run.json's `error`: message, stage, frame, cause type, whether it is a bug, traceback."""
    if err is None:
        return None
    info = {"message": " ".join(str(err).split()), "type": type(err).__name__}
    if isinstance(err, StageError):
        cause = err.cause
        while isinstance(cause, StageError):
            cause = cause.cause
        info.update(stage=err.stage, frame_id=err.frame_id, cause=type(cause).__name__, bug=err.is_bug,
                    traceback=err.traceback)
    else:
        import traceback

        info.update(bug=False, traceback="".join(traceback.format_exception(type(err), err, err.__traceback__)))
    return info


def prepare_out_dir(out_dir: Path, overwrite: bool = False):
    """Claim OUT for a run: created, locked for the run's life, refused if it holds another run
    unless overwrite (which removes that run's files first). -> the held io.outdir.OutDir."""
    from rgs_edge.io.outdir import OutDir

    held = OutDir(Path(out_dir), overwrite=overwrite)
    held.acquire()
    return held


def run_counts(graph: Graph) -> dict:
    """The run's counters for run.json and the summary (plain ints the stage threads write)."""
    st = graph.writer.states
    src_counts = dict(graph.parts.source.counts)
    out = {
        "frames_read": graph.source_thread.frames_read,
        "frames_processed": graph.writer.n_written,
        "poses_written": graph.writer.n_poses,  # lines of the online trajectory
        "frames_tracked": st.get("OK", 0) + st.get("RELOCALIZED", 0),
        "frames_lost": st.get("LOST", 0),
        "frames_initializing": st.get("INITIALIZING", 0),
        "frames_relocalized": st.get("RELOCALIZED", 0),
        "frames_dropped": graph.frames_dropped(),
        "frames_skipped": int(src_counts.get("skipped", 0) or 0),
        "frames_late": graph.source_thread.frames_late,
        "keyframes": graph.tracker.n_keyframes,
        "drops_by_ring": dict(graph.profiler.agg.drops),
        "states": dict(st),
        "source_counts": src_counts,
    }
    if graph.kf_sink is not None:
        out["keyframes_offered"] = graph.kf_sink.offered
        out["keyframes_not_mapped"] = graph.kf_sink.skipped  # too close to the last one handed on
    if graph.mapper_thread is not None:
        out["keyframes_mapped"] = graph.mapper_thread.inserted
        out["refine_slices"] = graph.mapper_thread.refines
        out["refine_interrupted"] = graph.mapper_thread.interrupted
        out["keyframes_forced"] = graph.mapper_thread.forced
    tracker = graph.tracker.tracker  # the tracker the stage built, None before it exists
    if tracker is not None:
        out["tracker_counts"] = {k: int(v) for k, v in tracker.counts().items()}
    parts = graph.parts
    for key, part in (("perception_counts", parts.detector), ("restoration_counts", parts.restorer),
                      ("external_masks_counts", parts.masks), ("tracker_input_counts", parts.tracker_input)):
        if part is not None:
            out[key] = {k: int(v) for k, v in dict(part.counts).items()}
    return out


class RunRecord:
    """run.json of one run. The supervisor sets `status`, `gpu_backend` and `t_end_ns` as the
    run goes (main thread only); versions, machine and models are gathered once."""

    def __init__(self, graph: Graph, started_at: str | None = None, t_start_ns: int | None = None):
        self.graph = graph
        self.path = graph.out_dir / "run.json"
        self.started_at = started_at or datetime.now(timezone.utc).isoformat(timespec="seconds")
        self.t_start_ns = now_ns() if t_start_ns is None else t_start_ns
        self.t_end_ns: int | None = None
        self.status = "running"  # then "finished" | "stopped" | "failed" (finalise)
        self.gpu_backend = "none"
        self._static: dict | None = None
        self.reserve: SpaceReserve | None = None  # room for the last run.json on a full disk

    def wall_s(self) -> float:
        return ((self.t_end_ns or now_ns()) - self.t_start_ns) * 1e-9

    def info(self) -> dict:
        from rgs_edge.config.loader import to_dict
        from rgs_edge.profiling.machine import machine_info, package_versions

        g = self.graph
        if self._static is None:
            self._static = {"versions": package_versions(), "machine": machine_info(),
                            "models": _models(g)}
        err = g.control.error
        return {
            "schema": RUN_SCHEMA, "schema_version": RUN_SCHEMA_VERSION,
            "status": self.status, "stop_reason": g.control.stop_reason or None,
            "error": error_info(err),
            "source": g.parts.source_spec or g.parts.source.name,
            "mode": g.rt.mode, "profile": g.cfg.profile_name, "out_dir": str(g.out_dir),
            "started_at": self.started_at, "wall_s": round(self.wall_s(), 3),
            "stages": g.stages, "frame_stages": g.frame_stages,
            "gpu_backend": self.gpu_backend,
            "counts": run_counts(g),
            "timing": g.profiler.snapshot(),
            # the resolved config, with the profiling settings in effect (`detailed` expanded)
            "config": to_dict(dataclasses.replace(g.cfg, profiling=g.prof_cfg)),
            **self._static,
        }

    def write(self) -> dict:
        """Write run.json (OutputError on a full/read-only disk: the old one stays). On a full
        disk the space reserve is released once for it."""
        info = self.info()
        write_with_reserve(lambda: atomic_write_json(self.path, info), self.reserve)
        if self.reserve is None:
            self.reserve = SpaceReserve(self.graph.out_dir, max(64 * 1024, 3 * self.path.stat().st_size))
        return info


def _models(graph: Graph) -> dict:
    """The models this run's stages really opened, with their manifest sha256 (DESIGN §4)."""
    parts = graph.parts
    if parts.detector is None and parts.restorer is None:
        return {}
    from rgs_edge.perception.factory import models_loaded

    return models_loaded(parts.detector, parts.restorer)


def models_providers(graph: Graph) -> dict[str, str]:
    """model name -> execution provider it runs on (for the observers)."""
    return {str(name): str(m.get("provider", "")) for name, m in _models(graph).items() if isinstance(m, dict)}


def _fail_output(ctl, e: BaseException, what: str) -> None:
    """An output of finalise failed: the run fails with this reason (the first error wins)."""
    if isinstance(e, OutputError):
        log.error("%s: %s", what, e)
    else:
        log.error("%s: %s", what, e, exc_info=e)
    ctl.fail(StageError("outputs", e))


def finalise(record: RunRecord) -> tuple[Path, ...]:
    """After the threads ended: refined trajectory, timings, reports, then run.json last, so it
    tells what happened to the others. A failure on the way (a full disk) fails the run with
    its reason and keeps every file written before; the final run.json may use the space
    reserved for it. Only frames the writer wrote go into the refined files, so trajectory.txt
    holds exactly run.json's poses_written. -> the report files written."""
    g = record.graph
    ctl = g.control
    paths: tuple[Path, ...] = ()
    try:
        written = g.writer.written_ids
        final = [r for r in (g.tracker.final_trajectory or []) if r[0] in written]
        kfs = [r for r in (g.tracker.keyframe_poses or []) if r[0] in written]
        replaced = finalize_trajectories(g.out_dir, final, kfs)
        if replaced:
            log.info("refined outputs written: %s", ", ".join(replaced))
    except Exception as e:  # noqa: BLE001 - recorded in run.json, raised by run_parts
        _fail_output(ctl, e, "refined trajectory not written (trajectory.txt keeps the online poses)")
    try:
        g.profiler.rings([dataclasses.asdict(r.stats()) for r in ctl.rings])
        g.profiler.end("failed" if ctl.error else ("stopped" if ctl.stopping else "finished"))
        g.profiler.close()
    except Exception as e:  # noqa: BLE001
        _fail_output(ctl, e, "timings.jsonl not completed")
    record.status = "failed" if ctl.error else ("stopped" if ctl.stopping else "finished")
    if g.prof_cfg.enabled:
        from rgs_edge.profiling.report import write_reports

        t0 = now_ns()
        try:
            paths = tuple(write_reports(g.out_dir, g.profiler.agg, record.info(), g.profiler.trace_records(),
                                        plots=g.prof_cfg.plots))
            log.info("reports written in %.2f s: %s", (now_ns() - t0) * 1e-9, g.out_dir / "report.md")
        except Exception as e:  # noqa: BLE001
            _fail_output(ctl, e, "reports not written")
            paths = ()
    record.status = "failed" if ctl.error else ("stopped" if ctl.stopping else "finished")
    try:
        record.write()
    except OutputError as e:
        log.error("final run.json not written: %s", e)
        ctl.fail(StageError("outputs", e))
    finally:
        if record.reserve is not None:
            record.reserve.release()
    return paths
