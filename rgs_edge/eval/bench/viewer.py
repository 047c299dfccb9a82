"""`rgs-edge bench viewer`: throughput of a run with the rerun viewer on (its default rates,
recording to an .rrd) against the same run with it off, in the same process.

Runs alternate off, on, off, on... (`repeats` pairs) on one generated (or given) sequence in
offline mode, so machine load drifts over both alike. Per run: wall fps, process CPU seconds per
frame (time.process_time: rerun's own threads included), and the tracker stage's thread CPU per
frame (from timings.jsonl): the tracker's own work must not change, only what runs beside it.
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True, slots=True)
class ViewerRun:
    viewer: bool
    frames: int
    wall_s: float
    cpu_s: float  # process CPU time of the run
    tracker_cpu_ms: float  # tracker stage thread CPU per frame (mean)
    rrd_bytes: int

    @property
    def fps(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def cpu_ms_per_frame(self) -> float:
        return 1000.0 * self.cpu_s / self.frames if self.frames else 0.0


@dataclass(frozen=True, slots=True)
class ViewerBenchResult:
    source: str
    profile: str
    image_period_s: float
    image_scale: float
    runs: list[ViewerRun] = field(default_factory=list)

    def _median(self, viewer: bool, attr: str) -> float:
        vals = [getattr(r, attr) for r in self.runs if r.viewer == viewer]
        return statistics.median(vals) if vals else float("nan")

    @property
    def fps_ratio(self) -> float:
        """median fps with the viewer / without (>= 0.9: within 10 %)."""
        return self._median(True, "fps") / self._median(False, "fps")

    @property
    def cpu_ratio(self) -> float:
        return self._median(True, "cpu_ms_per_frame") / self._median(False, "cpu_ms_per_frame")

    @property
    def tracker_cpu_ratio(self) -> float:
        return self._median(True, "tracker_cpu_ms") / self._median(False, "tracker_cpu_ms")


def _tracker_cpu_ms(timings: Path) -> float:
    vals = []
    with open(timings, encoding="utf-8") as fh:
        for line in fh:
            rec = json.loads(line)
            if rec.get("k") == "stage" and rec.get("s") == "tracker" and rec.get("c", -1) >= 0:
                vals.append(rec["c"] / 1e6)
    return statistics.fmean(vals) if vals else float("nan")


def bench_viewer(cfg_overrides: list[str] | None = None, out: Path = Path("runs/bench/viewer"),
                 source: str | None = None, frames: int = 60, seed: int = 21, repeats: int = 2,
                 profile: str = "cpu") -> ViewerBenchResult:
    """Alternating viewer-off/on runs of `source` (default: a generated people sequence of
    `frames` frames at 320x240, seed `seed`). Needs rerun-sdk."""
    from rgs_edge.config.loader import load_config
    from rgs_edge.runtime.supervisor import run_pipeline

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if source is None:
        from rgs_edge.sources.synth import generate

        seq = Path(generate("people", out / "seq", n_frames=frames, seed=seed, width=320, height=240))
        source = f"tum:{seq}"
    base = ["profiling.plots=false", *(cfg_overrides or [])]
    cfg_on = load_config(profile, base + ["observe.viewer=rerun"])
    runs = []
    for i in range(repeats):
        for viewer in (False, True):
            run_dir = out / f"run{i}-{'on' if viewer else 'off'}"
            rrd = run_dir / "run.rrd"
            extra = ["observe.viewer=rerun", f"observe.rrd_path={rrd}"] if viewer else []
            cfg = load_config(profile, base + extra)
            c0, t0 = time.process_time(), time.perf_counter()
            s = run_pipeline(cfg, source, run_dir, max_frames=frames, progress=False, handle_signals=False,
                             overwrite=True)  # the bench's own scratch
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            runs.append(ViewerRun(viewer, s.frames_processed, wall, cpu, _tracker_cpu_ms(run_dir / "timings.jsonl"),
                                  rrd.stat().st_size if rrd.is_file() else 0))
    return ViewerBenchResult(source, profile, cfg_on.observe.image_period_s, cfg_on.observe.image_scale, runs)


def format_viewer(r: ViewerBenchResult) -> str:
    lines = [f"bench viewer: {r.source}, profile {r.profile}, viewer at images every {r.image_period_s:g} s, "
             f"scale {r.image_scale:g} (recording to .rrd), runs alternating off/on",
             f"{'run':>4} {'viewer':>6} {'frames':>6} {'wall s':>7} {'fps':>6} {'CPU ms/frame':>12} "
             f"{'tracker CPU ms':>14} {'rrd MB':>7}"]
    for i, run in enumerate(r.runs):
        lines.append(f"{i:>4} {'on' if run.viewer else 'off':>6} {run.frames:>6} {run.wall_s:>7.1f} {run.fps:>6.2f} "
                     f"{run.cpu_ms_per_frame:>12.1f} {run.tracker_cpu_ms:>14.1f} {run.rrd_bytes / 2**20:>7.1f}")
    verdict = "within 10 %" if r.fps_ratio >= 0.9 else "NOT within 10 %"
    lines.append(f"median ratios on/off: fps {r.fps_ratio:.3f} ({verdict}), process CPU per frame "
                 f"{r.cpu_ratio:.3f}, tracker thread CPU per frame {r.tracker_cpu_ratio:.3f}")
    return "\n".join(lines)
