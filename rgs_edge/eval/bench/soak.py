"""`rgs-edge bench soak`: 10,000 frames (default) through the real stages, RSS growth and throughput.

A short generated sequence (small frames) replayed back and forth (continuous motion, fresh frame
ids and timestamps); prints the RSS after warm-up, its growth to the end, the tracker's keyframes kept and culled,
its loop closures made and refused by its guards, and the throughput figures (throughput against 1/max(stage service time) and the sequential bound).
Mapping and restoration are off (the soak measures the tracker's upkeep over a long run; the
mapper's own growth is bounded by its Gaussian cap, `rgs-edge bench mapper`); `--set
mapper.enabled=true restoration.enabled=true` puts them back. `--frames 50000` is the long soak.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from rgs_edge.core.clock import now_ns
from rgs_edge.core.types import Frame
from rgs_edge.errors import EndOfStream
from rgs_edge.eval.sequences import Generated, run_spec
from rgs_edge.io.atomic import atomic_write_json

SOAK_FRAMES = 10_000
WARMUP_FRACTION = 0.1
# The replayed sequence: 60 small frames (the soak's length is its own frame count).
DEFAULT_SEQUENCE = Generated("static", frames=60, seed=0, width=160, height=120)
TRACKER_COUNTS = ("keyframes", "keyframes_culled", "map_points", "loop_closures", "loop_closures_rejected",
                  "ba_applied", "ba_rejected", "poses_rejected")
# Applied before the user's --set: RSS samples twice a second over a long run; mapping off.
DEFAULT_SETS = ["profiling.sample_period_s=0.5", "mapper.enabled=false", "restoration.enabled=false"]


class PingPongSource:
    """A recorded sequence read once into memory and replayed forward, backward, forward...
    for `n_frames` frames, with fresh frame ids and timestamps at the sequence's frame rate."""

    def __init__(self, inner, n_frames: int):
        self.inner = inner
        self.n_frames = n_frames
        self.counts: dict[str, int] = {}  # Source protocol: it skips nothing
        self._frames: list[Frame] = []
        self._i = 0
        self._dt_s = 1 / 30

    @property
    def intrinsics(self):
        return self.inner.intrinsics

    @property
    def name(self) -> str:
        return f"pingpong({self.inner.name})"

    @property
    def frame_names(self) -> list[str]:
        return [f"soak{i:06d}" for i in range(self.n_frames)]

    def open(self) -> None:
        self.inner.open()
        try:
            while True:
                fr = self.inner.read()
                if fr is not None:
                    self._frames.append(fr)
        except EndOfStream:
            pass
        self.inner.close()
        if len(self._frames) < 2:
            raise EndOfStream(f"{self.name}: needs at least 2 frames, got {len(self._frames)}")
        self._dt_s = (self._frames[-1].t_sensor_s - self._frames[0].t_sensor_s) / (len(self._frames) - 1)

    def read(self, timeout_s: float | None = None) -> Frame:
        if self._i >= self.n_frames:
            raise EndOfStream(f"{self.name}: end after {self.n_frames} frames")
        n = len(self._frames)
        k = self._i % (2 * n - 2)
        src = self._frames[k if k < n else 2 * n - 2 - k]
        fr = Frame(self._i, self._frames[0].t_sensor_s + self._i * self._dt_s, now_ns(), src.rgb,
                   src.depth_m, src.intrinsics, name=f"soak{self._i:06d}")
        self._i += 1
        return fr

    def close(self) -> None:
        pass


def rss_growth(timings: Path, warmup_frames: int, n_frames: int | None = None) -> dict:
    """RSS at the end of warm-up (first sample after the warmup_frames-th output) and the
    largest growth beyond it, in MB, from a run's timings.jsonl; with n_frames (the run's length)
    also the RSS after each quarter of it and the largest growth over its second half. The
    second half is the figure for a run with mapping: its keyframe store and Gaussians fill up
    over a longer warm-up than the tracker's (their caps bound them), so RSS then still grows
    past the first tenth by design."""
    from rgs_edge.profiling.recorder import read_records

    marks = {} if n_frames is None else {q: max(1, n_frames * q // 4) for q in (1, 2, 3, 4)}
    done, t_warm, rss_warm, rss_max, rss_last, rss_first = 0, None, None, None, None, None
    t_mark: dict[int, int] = {}
    at_mark: dict[int, float] = {}
    max_after_half = None
    for rec in read_records(timings):
        if rec["k"] == "frame":
            done += 1
            if done == warmup_frames:
                t_warm = rec["p"]
            for q, n in marks.items():
                if done == n:
                    t_mark[q] = rec["p"]
        elif rec["k"] == "sys" and rec.get("rss") is not None:
            mb = rec["rss"] / 2**20
            rss_first = mb if rss_first is None else rss_first
            rss_last = mb
            if t_warm is not None and rec["t"] >= t_warm:
                rss_warm = mb if rss_warm is None else rss_warm
                rss_max = mb if rss_max is None else max(rss_max, mb)
            for q, t in t_mark.items():
                if q not in at_mark and rec["t"] >= t:
                    at_mark[q] = mb
            if 2 in at_mark:
                max_after_half = mb if max_after_half is None else max(max_after_half, mb)
    out = {"rss_start_mb": rss_first, "rss_after_warmup_mb": rss_warm, "rss_max_after_warmup_mb": rss_max,
           "rss_end_mb": rss_last,
           "growth_after_warmup_mb": None if rss_warm is None else round(rss_max - rss_warm, 1)}
    if n_frames is not None:
        out["rss_quarters_mb"] = [None if q not in at_mark else round(at_mark[q], 1) for q in (1, 2, 3, 4)]
        out["growth_second_half_mb"] = (None if max_after_half is None
                                        else round(max_after_half - at_mark[2], 1))
    return out


def format_throughput(rep: dict) -> str:
    thr, frames = rep["throughput"], rep["frames"]
    stages = rep["latency_ms"]["stages"]
    lines = [f"{'stage':14s} {'service ms':>10s} {'p99 ms':>8s} {'wait p50 ms':>11s}"]
    for name, st in stages.items():
        if st["per_frame"]:
            lines.append(f"{name:14s} {st['run']['mean']:10.2f} {st['run']['p99']:8.2f} {st['wait']['p50']:11.2f}")

    def f(v):
        return "-" if v is None else f"{v:.2f}"
    eff = thr["efficiency"]
    lines += [
        f"pipeline throughput        {f(thr['fps'])} fps ({frames['processed']} frames)",
        f"bound 1/max(service)       {f(thr['pipeline_bound_fps'])} fps (bottleneck: {thr['bottleneck_stage']})",
        f"sequential 1/sum(service)  {f(thr['sequential_fps'])} fps",
        f"throughput / bound         {'-' if eff is None else f'{100 * eff:.1f} %'}",
        f"frames dropped             {frames.get('frames_dropped', 0)}",
    ]
    return "\n".join(lines)


def read_report(run_dir: Path) -> dict:
    return json.loads((Path(run_dir) / "report.json").read_text())


@dataclass
class SoakBench:
    frames: int
    wall_s: float
    source: str
    rss: dict  # rss_growth's figures (MB)
    report: dict  # the run's report.json
    tracker: dict  # the run's tracker counts named in TRACKER_COUNTS (None where a tracker has none)
    mapping: bool = False  # the mapper ran


def bench_soak(cfg, out: Path, n_frames: int = SOAK_FRAMES, source: str | None = None,
               gen: Generated = DEFAULT_SEQUENCE, seq_root: Path | None = None) -> SoakBench:
    """n_frames through cfg's stages (offline), `source` (or the generated `gen`) replayed back and forth."""
    from rgs_edge.runtime.build import build_parts
    from rgs_edge.runtime.supervisor import run_parts

    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    source_spec = run_spec(source, gen, seq_root)
    cfg = dataclasses.replace(cfg, runtime=dataclasses.replace(cfg.runtime, mode="offline"))
    run_dir = out / "run"
    parts = build_parts(cfg, source_spec, None, run_dir)
    parts.source = PingPongSource(parts.source, n_frames)
    parts.source_spec = f"pingpong:{source_spec}"
    # progress on stderr (a terminal line, else a log line every runtime.progress_log_period_s): the
    # long soak runs for many minutes
    summary = run_parts(cfg, parts, run_dir, progress=True, overwrite=True)  # the bench's own scratch
    rss = rss_growth(run_dir / "timings.jsonl", max(1, int(n_frames * WARMUP_FRACTION)), summary.frames_processed)
    # what the tracker's guards did over the run (loop closures made / refused, BA refused)
    tc = json.loads((run_dir / "run.json").read_text()).get("counts", {}).get("tracker_counts", {})
    res = SoakBench(summary.frames_processed, round(summary.wall_s, 1), source_spec, rss, read_report(run_dir),
                    {k: tc.get(k) for k in TRACKER_COUNTS}, mapping=bool(cfg.mapper.enabled))
    atomic_write_json(out / "soak.json", {"frames": res.frames, "wall_s": res.wall_s, "source": res.source,
                                          "mapping": res.mapping,
                                          **res.rss, **res.tracker})
    return res


def format_soak(res: SoakBench) -> str:
    def f(v):
        return "-" if v is None else f"{v:.1f}"
    r, t = res.rss, res.tracker
    return "\n".join([
        f"soak: {res.frames} frames in {res.wall_s} s ({res.source}, replayed back and forth; "
        f"mapping {'on' if res.mapping else 'off'})",
        f"RSS start                  {f(r['rss_start_mb'])} MB",
        f"RSS after warm-up ({int(WARMUP_FRACTION * 100)} %)    {f(r['rss_after_warmup_mb'])} MB",
        f"RSS max after warm-up      {f(r['rss_max_after_warmup_mb'])} MB",
        f"RSS at the end             {f(r['rss_end_mb'])} MB",
        f"growth after warm-up       {f(r['growth_after_warmup_mb'])} MB  (target < 50 MB)",
        f"RSS after 25/50/75/100 %   {' / '.join(f(v) for v in r.get('rss_quarters_mb') or [])} MB",
        f"growth over the 2nd half   {f(r.get('growth_second_half_mb'))} MB"
        + ("  (mapping on: its stores fill over the first half, their caps bound them)" if res.mapping else ""),
        f"keyframes                  {t.get('keyframes')} kept, {t.get('keyframes_culled')} culled as redundant; "
        f"{t.get('map_points')} map points",
        f"loop closures              {t.get('loop_closures')} made, {t.get('loop_closures_rejected')} rejected",
        f"local BA                   {t.get('ba_applied')} applied, {t.get('ba_rejected')} rejected; "
        f"{t.get('poses_rejected')} frame poses rejected",
        format_throughput(res.report),
    ])
