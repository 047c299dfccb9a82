"""report.json (versioned schema) and report.md (the tables a person reads) of one run.

`build_report(agg, run_info)` turns a TimingAggregator plus the run's run.json content into one
dict; `write_reports(out_dir, ...)` writes report.json, report.md, the plots and trace.json.
`render_reports(out_dir)` does the same later from OUT/timings.jsonl and OUT/run.json alone
(what `rgs-edge report DIR` calls), streaming the records so memory stays bounded.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

from rgs_edge.errors import ConfigError
from rgs_edge.profiling.aggregate import SCHEMA_VERSION, TimingAggregator
from rgs_edge.profiling.recorder import TIMINGS_FILE, read_records
from rgs_edge.profiling.trace import build_trace, write_trace

log = logging.getLogger(__name__)

REPORT_SCHEMA = "rgs-edge.report"
REPORT_FILES = ("report.json", "report.md", "trace.json", "latency_hist.png", "fps_latency.png",
                "timeline.png")


def _r(v: float | None, nd: int = 2) -> float | None:
    return None if v is None or (isinstance(v, float) and (math.isnan(v) or math.isinf(v))) else round(v, nd)


def stage_order(agg: TimingAggregator, run_info: dict) -> list[str]:
    order = list(run_info.get("stages") or [])
    return order + [s for s in agg.stages if s not in order]


def build_report(agg: TimingAggregator, run_info: dict) -> dict:
    """Aggregated statistics + run.json content -> the report dict (schema rgs-edge.report v1)."""
    frame_stages = set(run_info.get("frame_stages") or agg.frame_stages or agg.stages)
    svc = agg.service_ms()
    per_frame = {n: v for n, v in svc.items() if n in frame_stages}
    bottleneck = max(per_frame, key=per_frame.get) if per_frame else None
    fps = agg.throughput_fps()
    bound = agg.pipeline_bound_fps(frame_stages)
    seq = agg.sequential_fps(frame_stages)
    wall_s = run_info.get("wall_s")
    per_item = agg.span_cpu_ms_per_item()
    rss = agg.rss_mb.as_dict(1)
    if rss is not None and agg.rss_first_mb is not None:
        rss["first"] = round(agg.rss_first_mb, 1)
    return {
        "schema": REPORT_SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "run": {k: run_info.get(k) for k in ("status", "stop_reason", "error", "source", "mode",
                                             "profile", "started_at", "wall_s")},
        "machine": run_info.get("machine"),
        "versions": run_info.get("versions"),
        "config": {k: (run_info.get("config") or {}).get(k) for k in ("runtime", "profiling")},
        "frames": {"processed": agg.frames_done, "states": dict(agg.states),
                   **{k: v for k, v in (run_info.get("counts") or {}).items() if k != "states"}},
        "throughput": {
            "fps": _r(fps), "fps_wall": _r(agg.frames_done / wall_s if wall_s else None),
            "pipeline_bound_fps": _r(bound), "bottleneck_stage": bottleneck,
            "sequential_fps": _r(seq),
            "efficiency": _r(fps / bound if fps and bound else None, 3),
        },
        "latency_ms": {
            "end_to_end": agg.e2e_ns.summary(1e-6),
            "stages": {n: {"run": agg.stages[n].run_ns.summary(1e-6),
                           "wait": agg.stages[n].wait_ns.summary(1e-6),
                           "cpu": agg.stages[n].cpu_ns.summary(1e-6) if agg.stages[n].cpu_ns.count else None,
                           "per_frame": n in frame_stages}
                       for n in stage_order(agg, run_info) if n in agg.stages},
            # Named parts of the stages' work: per occurrence, and CPU per item of their stage.
            "spans": {n: {"run": sp.run_ns.summary(1e-6), "cpu": sp.cpu_ns.summary(1e-6),
                          "items": sp.items, "cpu_ms_per_item": _r(per_item.get(n), 3)}
                      for n, sp in sorted(agg.spans.items())},
        },
        "rings": agg.rings,
        "drops": dict(agg.drops),
        "resources": {
            "cpu_pct": agg.cpu_pct.as_dict(1),
            "rss_mb": rss,
            "thread_cpu_pct": {n: m.as_dict(1) for n, m in agg.thread_cpu.items()},
            "gpu_backend": run_info.get("gpu_backend", "none"),
            "gpu": {k: m.as_dict(2) for k, m in agg.gpu.items()},
            "ring_occupancy": {k: m.as_dict(2) for k, m in agg.occupancy.items()},
        },
        "series": {"output": agg.done.points(), "drops": agg.drop_series.points()},
    }


def _cell(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


def render_markdown(rep: dict) -> str:
    run, thr = rep["run"], rep["throughput"]
    lines = ["# rgs-edge run report", "",
             f"* status: **{_cell(run.get('status'))}**"
             + (f" ({run['stop_reason']})" if run.get("stop_reason") else ""),
             f"* source: `{_cell(run.get('source'))}`, mode: {_cell(run.get('mode'))}, "
             f"profile: {_cell(run.get('profile'))}, wall time: {_cell(run.get('wall_s'))} s"]
    if run.get("error"):
        err = run["error"]
        lines.append(f"* error: `{err.get('message') if isinstance(err, dict) else err}`")
    lines += ["", "## Throughput", "",
              "| output fps | pipeline bound fps (1/max service) | bottleneck | sequential fps (1/sum) | efficiency |",
              "|---|---|---|---|---|",
              f"| {_cell(thr['fps'])} | {_cell(thr['pipeline_bound_fps'])} | {_cell(thr['bottleneck_stage'])} "
              f"| {_cell(thr['sequential_fps'])} | {_cell(thr['efficiency'])} |", "",
              "## Latency per stage (ms)", "",
              "| stage | items | run p50 | run p95 | run p99 | run max | wait p50 | wait p95 | wait p99 | wait max "
              "| thread CPU mean | thread CPU p50 |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, st in rep["latency_ms"]["stages"].items():
        r, w, c = st["run"], st["wait"], st.get("cpu") or {}
        lines.append(f"| {name}{'' if st['per_frame'] else ' (keyframes)'} | {r['count']} | "
                     + " | ".join(_cell(r[k]) for k in ("p50", "p95", "p99", "max")) + " | "
                     + " | ".join(_cell(w[k]) for k in ("p50", "p95", "p99", "max")) + " | "
                     + " | ".join(_cell(c.get(k)) for k in ("mean", "p50")) + " |")
    if rep["latency_ms"].get("spans"):
        lines += ["", "## Inside the stages (named parts, ms)", "",
                  "| part | runs | items | thread CPU per item | CPU p50 | CPU p99 | wall p50 | wall p99 |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, sp in rep["latency_ms"]["spans"].items():
            lines.append(f"| {name} | {sp['run']['count']} | {sp['items']} | {_cell(sp['cpu_ms_per_item'])} | "
                         + " | ".join(_cell(sp["cpu"][k]) for k in ("p50", "p99")) + " | "
                         + " | ".join(_cell(sp["run"][k]) for k in ("p50", "p99")) + " |")
    e = rep["latency_ms"]["end_to_end"]
    lines += ["", "End to end (frame arrival -> pose): "
              + ", ".join(f"{k} {_cell(e[k])}" for k in ("p50", "p95", "p99", "max")) + " ms", "",
              "## Frames and drops", "", "| counter | value |", "|---|---|"]
    for k, v in rep["frames"].items():
        lines.append(f"| {k} | {_cell(v if not isinstance(v, dict) else json.dumps(v))} |")
    lines += ["", "| ring | policy | capacity | puts | dropped | max occupancy | mean occupancy |",
              "|---|---|---|---|---|---|---|"]
    for ring in rep["rings"]:
        lines.append(f"| {ring['name']} | {ring['policy']} | {ring['capacity']} | {ring['puts']} | "
                     f"{ring['dropped']} | {ring['max_occupancy']} | {_cell(ring['mean_occupancy'])} |")
    res = rep["resources"]
    lines += ["", "## Resources", "", "| resource | mean | max | last |", "|---|---|---|---|"]

    def row(label: str, d: dict | None) -> None:
        if d:
            lines.append(f"| {label} | {_cell(d['mean'])} | {_cell(d['max'])} | {_cell(d['last'])} |")

    row("process CPU %", res["cpu_pct"])
    row("RSS MB", res["rss_mb"])
    for n, d in res["thread_cpu_pct"].items():
        row(f"thread {n} CPU %", d)
    for n, d in res["gpu"].items():
        row(f"GPU {n} ({res['gpu_backend']})", d)
    if not res["gpu"]:
        lines.append(f"| GPU | not measured ({res['gpu_backend']}) | | |")
    m = rep.get("machine") or {}
    lines += ["", "## Machine and profile", "", "| key | value |", "|---|---|"]
    lines += [f"| {k} | {_cell(v)} |" for k, v in m.items()]
    lines += [f"| version {k} | {_cell(v)} |" for k, v in (rep.get("versions") or {}).items()]
    for sec, d in rep["config"].items():
        for k, v in (d or {}).items():
            lines.append(f"| {sec}.{k} | {_cell(v)} |")
    lines += ["", "Plots: latency_hist.png, fps_latency.png, timeline.png. "
              "Trace: trace.json (open in https://ui.perfetto.dev or chrome://tracing).", ""]
    return "\n".join(lines)


def _atomic_text(path: Path, text: str) -> None:
    from rgs_edge.io.atomic import atomic_write_text

    atomic_write_text(path, text)


def write_reports(out_dir: Path, agg: TimingAggregator, run_info: dict, trace_records,
                  plots: bool = True) -> list[Path]:
    """Write report.json, report.md, trace.json and (if matplotlib is present) the PNG plots."""
    out_dir = Path(out_dir)
    rep = build_report(agg, run_info)
    paths = {"report.json": out_dir / "report.json", "report.md": out_dir / "report.md",
             "trace.json": out_dir / "trace.json"}
    _atomic_text(paths["report.json"], json.dumps(rep, indent=1))
    _atomic_text(paths["report.md"], render_markdown(rep))
    write_trace(paths["trace.json"], build_trace(trace_records, agg.t0_ns or 0, stage_order(agg, run_info),
                                                 agg.threads, title=f"rgs-edge {run_info.get('source', '')}"))
    if plots:
        from rgs_edge.profiling.plots import write_plots

        paths.update(write_plots(out_dir, agg, rep))
    return list(paths.values())


def load_run_info(out_dir: Path) -> dict:
    p = Path(out_dir) / "run.json"
    if not p.is_file():
        return {}
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        log.warning("%s unreadable (%s); report without run metadata", p, e)
        return {}


def render_reports(out_dir: Path, plots: bool = True, trace_max_records: int = 100000) -> list[Path]:
    """Re-render every report of a finished (or interrupted) run from its recorded files.

    Reads OUT/timings.jsonl (streamed: bounded memory) and OUT/run.json. Raises ConfigError when
    the directory has no timings.jsonl (not a run directory, or run with profiling.record off).
    """
    from collections import deque

    out_dir = Path(out_dir)
    path = out_dir / TIMINGS_FILE
    if not path.is_file():
        raise ConfigError(f"{path} not found: '{out_dir}' is not a run directory written with "
                          f"profiling.record_timings on; run `rgs-edge run/profile --out DIR` first")
    agg = TimingAggregator()
    trace: deque = deque(maxlen=max(1, trace_max_records))
    for rec in read_records(path):
        agg.add(rec)
        if rec.get("k") in ("stage", "span", "sys", "drop"):
            trace.append(rec)
    return write_reports(out_dir, agg, load_run_info(out_dir), trace, plots=plots)
