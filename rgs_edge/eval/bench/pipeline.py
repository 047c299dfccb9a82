"""`rgs-edge bench pipeline`: the pipeline against its decode floor, and where its CPU goes.

In one run, on one sequence (`--source`, `--frames`, `--set source.synth_seed=S`):

* decode: the source's frames read and decoded alone on this thread (the cheapest any pipeline
  on this sequence can be), once before and once after the pipeline runs, page cache warm;
* pipeline runs, each a whole offline run of the profile (`runs`): "off" = mapping off,
  "on" = mapping on (mapper and restoration enabled), "realtime" = real-time mode paced at the
  sequence's timestamps with local BA on its thread, mapping off (end-to-end latency, drops),
  its frames decoded ahead by the source thread on the same cores as the stages; "camera" = the
  same with the frames decoded before the run (source.preload_max_mb), as a live camera
  delivers them: the runtime's own latency, without the replay's PNG decoding (~15-20 ms of
  CPU per frame here, a third of the 30 Hz budget of two cores);
* for each run: frames/s against the decode-only rate, per-stage thread CPU ms per frame, and
  the named parts inside perception and tracking (core.spans: CPU ms per frame);
* the tracker alone: the same tracker config fed the masks the "off" run used (saved by it),
  on this thread with no other stage running: its p50 against the tracker's p50 in that run.
* perception alone: the same mask scheduler fed the "off" run's poses and keyframe requests
  on this thread (perception_alone.py): its CPU per frame against the stage's in that run.

Wall-clock figures depend on what else runs on the machine; thread CPU times much less: both are
printed. Nothing here asserts.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rgs_edge.core.spans import thread_cpu_ns
from rgs_edge.errors import BenchError, ConfigError
from rgs_edge.eval.bench.perception_alone import PerceptionAlone, perception_alone
from rgs_edge.eval.bench.pipeline_repeats import PipelineRepeats, format_repeats, perception_ratio, tracker_ratio
from rgs_edge.eval.sequences import Generated, run_spec
from rgs_edge.io.atomic import atomic_write_json
from rgs_edge.sources.base import frames_of

log = logging.getLogger(__name__)

RUN_KINDS = ("off", "on", "realtime", "camera")
LATENCY_KINDS = ("realtime", "camera")  # paced runs: where latency accumulates, drops
# camera run: the preload cap when the run's frames are not known (~1.5 MB per 640x480 frame)
CAMERA_PRELOAD_MB = 8192.0
DEFAULT = Generated("static", frames=200, seed=0)
DEFAULT_SETS = ["profiling.plots=false"]  # before the user's --set


@dataclass(frozen=True, slots=True)
class DecodeResult:
    frames: int
    wall_s: float
    cpu_s: float  # this thread's CPU time

    @property
    def fps(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def cpu_ms_per_frame(self) -> float:
        return 1e3 * self.cpu_s / max(1, self.frames)


@dataclass(frozen=True, slots=True)
class PipelineRun:
    kind: str  # one of RUN_KINDS
    frames: int  # processed
    dropped: int
    fps: float | None  # steady-state output rate (report.json throughput.fps)
    fps_wall: float | None  # processed / wall time of the whole run
    process_cpu_s: float  # CPU time of the whole process during the run (every thread)
    stage_cpu_ms: dict[str, float]  # thread CPU ms per processed frame, per stage
    stage_p50_ms: dict[str, float]  # wall run time p50 per item, per stage
    span_cpu_ms: dict[str, float]  # thread CPU ms per item of its stage, per named part
    e2e_ms: dict[str, float | None]  # end-to-end latency p50, p99, max
    ate_rmse_cm: float | None
    recall_pooled: float | None  # paced runs: over the frames they processed (dropped ones never tracked)
    out_dir: str
    # where latency accumulates: per stage, wall ms an item waited in the ring before the stage
    # took it and ms the stage ran on it (p50, p99 each)
    stage_wait_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    stage_run_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    drops: dict[str, int] = field(default_factory=dict)  # frames dropped, by ring or stage:stale


@dataclass(frozen=True, slots=True)
class TrackerAlone:
    frames: int
    p50_ms: float
    cpu_ms_per_frame: float


@dataclass
class PipelineBenchResult:
    source: str
    frames: int
    decode_before: DecodeResult
    decode_after: DecodeResult | None = None
    runs: list[PipelineRun] = field(default_factory=list)
    tracker_alone: TrackerAlone | None = None
    perception_alone: PerceptionAlone | None = None

    @property
    def decode_fps(self) -> float:
        """The decode-only rate: the better of before and after (the floor the machine allows)."""
        rates = [d.fps for d in (self.decode_before, self.decode_after) if d is not None]
        return max(rates)

    @property
    def decode_cpu_ms(self) -> float:
        return min(d.cpu_ms_per_frame for d in (self.decode_before, self.decode_after) if d is not None)

    def run(self, kind: str) -> PipelineRun | None:
        return next((r for r in self.runs if r.kind == kind), None)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["decode_fps"] = self.decode_fps
        return d


def decode_only(cfg, source_spec: str, frames: int) -> DecodeResult:
    """Read and decode `frames` frames of the source on this thread; nothing else."""
    from rgs_edge.sources.factory import open_source

    src = open_source(source_spec, cfg)
    src.open()
    n = 0
    t0, c0 = time.perf_counter_ns(), thread_cpu_ns()
    try:
        for _ in frames_of(src, frames):
            n += 1
    finally:
        src.close()
    return DecodeResult(n, (time.perf_counter_ns() - t0) * 1e-9, (thread_cpu_ns() - c0) * 1e-9)


def frames_mb(cfg, source_spec: str, frames: int) -> float:
    """MB of `frames` decoded frames of the source (colour and 16-bit depth): the camera run
    preloads the frames it runs, not a whole long sequence."""
    from rgs_edge.sources.factory import open_source

    intr = open_source(source_spec, cfg).intrinsics
    return frames * intr.width * intr.height * 5 / 2**20


def warm_page_cache(cfg, source_spec: str, frames: int) -> Path | None:
    """Read the sequence's image files once (bytes only), so decode and pipeline runs all start
    with a warm page cache. -> the sequence directory (None for a live source)."""
    from rgs_edge.sources.factory import open_source

    src = open_source(source_spec, cfg)
    index = getattr(src, "index", None)
    if index is None:
        return None
    for e in index.entries[:frames]:
        for p in (e.rgb_path, e.depth_path):
            Path(p).read_bytes()
    return Path(index.root)


def run_config(cfg, kind: str, camera_preload_mb: float = CAMERA_PRELOAD_MB):
    """The profile's config for one kind of run (see the module docstring); camera_preload_mb:
    the camera run's source.preload_max_mb."""
    rep = dataclasses.replace
    if kind == "off":
        return rep(cfg, runtime=rep(cfg.runtime, mode="offline"), mapper=rep(cfg.mapper, enabled=False),
                   restoration=rep(cfg.restoration, enabled=False))
    if kind == "on":
        return rep(cfg, runtime=rep(cfg.runtime, mode="offline"), mapper=rep(cfg.mapper, enabled=True),
                   restoration=rep(cfg.restoration, enabled=True))
    if kind in LATENCY_KINDS:
        trk = rep(cfg.tracker, local_ba=rep(cfg.tracker.local_ba, mode="thread"))
        src = rep(cfg.source, preload_max_mb=camera_preload_mb) if kind == "camera" else cfg.source
        return rep(cfg, runtime=rep(cfg.runtime, mode="realtime", pace=True), tracker=trk, source=src,
                   mapper=rep(cfg.mapper, enabled=False), restoration=rep(cfg.restoration, enabled=False))
    raise ConfigError(f"bench pipeline: unknown run {kind!r}; give some of {', '.join(RUN_KINDS)}")


def pipeline_run(cfg, kind: str, source_spec: str, out: Path, frames: int,
                 seq_dir: Path | None) -> PipelineRun:
    from rgs_edge.runtime.supervisor import run_pipeline

    c0 = time.process_time()
    preload_mb = frames_mb(cfg, source_spec, frames) if kind == "camera" else CAMERA_PRELOAD_MB
    summary = run_pipeline(run_config(cfg, kind, preload_mb), source_spec, out, max_frames=frames, progress=False,
                           save_masks=True, overwrite=True)  # the benchmark's own scratch
    proc_cpu = time.process_time() - c0
    rep = json.loads((out / "report.json").read_text())
    lat = rep["latency_ms"]
    n = max(1, summary.frames_processed)
    stage_cpu, stage_p50, stage_wait, stage_run = {}, {}, {}, {}
    for name, st in lat["stages"].items():
        if st.get("cpu"):
            stage_cpu[name] = st["cpu"]["mean"] * st["cpu"]["count"] / n
        stage_p50[name] = st["run"]["p50"]
        stage_run[name] = {k: st["run"][k] for k in ("p50", "p99")}
        if st.get("wait"):
            stage_wait[name] = {k: st["wait"][k] for k in ("p50", "p99")}
    spans = {name: sp["cpu_ms_per_item"] for name, sp in (lat.get("spans") or {}).items()}
    ate = recall = None
    if seq_dir is not None and (seq_dir / "groundtruth.txt").is_file() and summary.frames_tracked:
        from rgs_edge.eval.masks import score_mask_dir
        from rgs_edge.eval.trajectory_metrics import evaluate_trajectory

        ate = evaluate_trajectory(seq_dir / "groundtruth.txt", out / "trajectory.txt").rmse_cm
        ms = score_mask_dir(out / "masks", seq_dir / "masks_gt", only_used=kind in LATENCY_KINDS)
        recall = ms.recall_pooled if ms else None
    e2e = lat["end_to_end"]
    return PipelineRun(kind, summary.frames_processed, summary.frames_dropped, rep["throughput"]["fps"],
                       rep["throughput"]["fps_wall"], proc_cpu, stage_cpu, stage_p50, spans,
                       {k: e2e.get(k) for k in ("p50", "p99", "max")}, ate, recall, str(out), stage_wait,
                       stage_run, dict(rep.get("drops") or {}))


def tracker_alone(cfg, source_spec: str, masks_dir: Path, frames: int) -> TrackerAlone:
    """The tracker of `cfg` on this thread, fed the saved masks of a run: per-frame wall and CPU
    time of track() only (decoding and mask reading are outside the timed part)."""
    from rgs_edge.io.masks import ExternalMasks
    from rgs_edge.sources.factory import open_source
    from rgs_edge.tracking import OrbTracker

    src = open_source(source_spec, cfg)
    masks = ExternalMasks(masks_dir)
    src.open()
    tracker = None
    wall, cpu = [], 0
    try:
        for frame in frames_of(src, frames):
            mask = masks.get(frame)
            if tracker is None:
                tracker = OrbTracker(cfg.tracker, frame.intrinsics)
            t0, c0 = time.perf_counter_ns(), thread_cpu_ns()
            tracker.track(frame, mask)
            wall.append(time.perf_counter_ns() - t0)
            cpu += thread_cpu_ns() - c0
    finally:
        src.close()
        if tracker is not None:
            tracker.close()
    return TrackerAlone(len(wall), float(np.median(wall)) * 1e-6 if wall else float("nan"),
                        cpu * 1e-6 / max(1, len(wall)))


def bench_pipeline(cfg, out: Path, source: str | None = None, gen: Generated = DEFAULT,
                   seq_root: Path | None = None, runs: tuple[str, ...] = RUN_KINDS,
                   repeat: int = 1) -> PipelineBenchResult | PipelineRepeats:
    """The bench on `source` (any run spec) or the generated `gen`, gen.frames frames at most;
    writes OUT/bench_pipeline.json. repeat > 1: the whole bench that many times in a row (repeat
    i's runs in OUT/rep<i>/), one JSON with every repeat and the medians (pipeline_repeats.py)."""
    if repeat < 1:
        raise BenchError(f"bench pipeline: --repeat must be >= 1, got {repeat}")
    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    spec = run_spec(source, gen, seq_root)
    if repeat == 1:
        res = pipeline_figures(cfg, spec, out, gen.frames, runs)
    else:
        res = PipelineRepeats()
        for i in range(repeat):
            log.info("bench pipeline: repeat %d of %d", i + 1, repeat)
            res.results.append(pipeline_figures(cfg, spec, out / f"rep{i + 1}", gen.frames, runs))
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "bench_pipeline.json", res.to_dict(), indent=1)
    return res


def pipeline_figures(cfg, source_spec: str, out: Path, frames: int,
                     runs: tuple[str, ...] = RUN_KINDS) -> PipelineBenchResult:
    """Decode floor, pipeline runs and the tracker alone on one sequence (module docstring)."""
    from rgs_edge.runtime.threads import apply_thread_limits

    for k in runs:
        run_config(cfg, k)  # an unknown run kind fails before anything runs
    # The same library pools for decode and the tracker alone as inside the runs.
    import rgs_edge.perception.factory  # noqa: F401  (its libraries loaded before the limits)
    apply_thread_limits(cfg.runtime.threads)
    out = Path(out)
    seq_dir = warm_page_cache(cfg, source_spec, frames)
    res = PipelineBenchResult(source_spec, frames, decode_only(cfg, source_spec, frames))
    for kind in runs:
        log.info("bench pipeline: run %s", kind)
        res.runs.append(pipeline_run(cfg, kind, source_spec, out / kind, frames, seq_dir))
    off = res.run("off")
    if off is not None:
        res.tracker_alone = tracker_alone(run_config(cfg, "off"), source_spec, Path(off.out_dir) / "masks",
                                          frames)
        res.perception_alone = perception_alone(run_config(cfg, "off"), source_spec, Path(off.out_dir), frames)
    res.decode_after = decode_only(cfg, source_spec, frames)
    return res


def _f(v, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def format_pipeline(res: PipelineBenchResult | PipelineRepeats) -> str:
    if isinstance(res, PipelineRepeats):
        return format_repeats(res)
    dec = res.decode_fps
    lines = [f"bench pipeline on {res.source} ({res.frames} frames)",
             f"decode only, one thread: {_f(res.decode_before.fps, '.1f')} frames/s before, "
             f"{_f(res.decode_after.fps if res.decode_after else None, '.1f')} after "
             f"(thread CPU {res.decode_cpu_ms:.2f} ms/frame, {1e3 / max(res.decode_cpu_ms, 1e-9):.1f} frames/s of CPU)",
             "",
             f"{'run':9s} {'frames':>6s} {'fps':>7s} {'/decode':>8s} {'fps wall':>8s} {'proc CPU ms/fr':>14s} "
             f"{'CPU fps':>7s} {'e2e p50':>8s} {'e2e p99':>8s} {'dropped':>7s} {'ATE cm':>7s} {'recall':>6s}"]
    for r in res.runs:
        cpu_ms = 1e3 * r.process_cpu_s / max(1, r.frames)
        lines.append(f"{r.kind:9s} {r.frames:6d} {_f(r.fps, '7.2f')} "
                     f"{_f(r.fps / dec if r.fps and dec else None, '8.3f')} {_f(r.fps_wall, '8.2f')} "
                     f"{cpu_ms:14.1f} {1e3 / cpu_ms if cpu_ms else 0:7.1f} "
                     f"{_f(r.e2e_ms.get('p50'), '8.1f')} {_f(r.e2e_ms.get('p99'), '8.1f')} {r.dropped:7d} "
                     f"{_f(r.ate_rmse_cm, '7.3f')} {_f(r.recall_pooled, '6.3f')}")
    lines.append("(fps: steady output rate; /decode: against the decode-only rate; CPU fps: frames per "
                 "second of the whole process's CPU time, the rate two free cores would give at most x2; "
                 "recall of the paced runs: over the frames they processed)")
    for r in res.runs:
        lines += ["", f"[{r.kind}] thread CPU ms per frame by stage, and wall p50 ms per item:"]
        for name in r.stage_p50_ms:
            lines.append(f"  {name:22s} CPU {_f(r.stage_cpu_ms.get(name), '7.2f')}   p50 {_f(r.stage_p50_ms[name], '7.2f')}")
        if r.kind in LATENCY_KINDS and r.stage_wait_ms:
            lines.append("  where end-to-end latency accumulates (wall ms p50 / p99): waiting in the ring, "
                         "then running")
            for name, w in r.stage_wait_ms.items():
                run = r.stage_run_ms.get(name, {})
                lines.append(f"    {name:20s} wait {_f(w.get('p50'), '7.1f')} / {_f(w.get('p99'), '7.1f')}   run "
                             f"{_f(run.get('p50'), '7.1f')} / {_f(run.get('p99'), '7.1f')}")
            drops = ", ".join(f"{k} {v}" for k, v in sorted(r.drops.items())) or "none"
            lines.append(f"  frames dropped ({r.dropped} of {r.frames + r.dropped}; frame rings drop the oldest, "
                         f"a stage drops a frame older than runtime.max_frame_age_ms): {drops}")
        parts = {n: v for n, v in r.span_cpu_ms.items() if n.split(".")[0] in ("perception", "tracker")}
        if parts:
            lines.append("  inside (thread CPU ms per item of the stage):")
            for name, v in sorted(parts.items()):
                lines.append(f"    {name:24s} {_f(v, '7.2f')}")
    ta, off = res.tracker_alone, res.run("off")
    if ta is not None and off is not None:
        p50_pipe = off.stage_p50_ms.get("tracker")
        lines += ["", f"tracker alone (same config, the masks of run 'off', {ta.frames} frames): "
                  f"p50 {ta.p50_ms:.2f} ms, CPU {ta.cpu_ms_per_frame:.2f} ms/frame; in the pipeline: "
                  f"p50 {_f(p50_pipe)} ms, CPU {_f(off.stage_cpu_ms.get('tracker'))} ms/frame; "
                  f"pipeline/alone p50 {_f(tracker_ratio(res), '.2f')}x"]
    pa = res.perception_alone
    if pa is not None and off is not None and pa.frames:
        lines += [f"perception alone (same config, the poses and keyframes of run 'off', {pa.frames} frames, "
                  f"without the tracker-residual regions): CPU {pa.cpu_ms_per_frame:.2f} ms/frame, p50 "
                  f"{pa.p50_ms:.2f} ms; in the pipeline: CPU {_f(off.stage_cpu_ms.get('perception'))} ms/frame; "
                  f"pipeline/alone CPU {_f(perception_ratio(res), '.2f')}x"]
    return "\n".join(lines)
