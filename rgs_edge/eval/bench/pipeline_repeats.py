"""`rgs-edge bench pipeline --repeat N`: the whole bench N times in a row, and the median.

On a shared machine (a VM beside other tenants, a robot's own software) one bench's wall-clock
figures move by 10-20 % from one minute to the next: the decode floor, the stage CPU times and
the tracker's p50 alike. Each repeat is a complete bench (decode before, every run, the tracker
alone, decode after), so each repeat's ratios are read against its own decode floor and tracker
alone; the summary prints every repeat's key figures, then their median and range.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Figures of one run kind, as (label, width.precision), in table order.
RUN_FIGURES = (("fps", ".2f"), ("/decode", ".3f"), ("perception CPU", ".2f"), ("tracker CPU", ".2f"),
               ("e2e p99", ".1f"), ("dropped", ".0f"))


@dataclass
class PipelineRepeats:
    """Results of repeated benches on one sequence, in the order they ran."""

    results: list = field(default_factory=list)  # PipelineBenchResult each

    def to_dict(self) -> dict:
        return {"repeats": [r.to_dict() for r in self.results],
                "median": {kind: median_figures(self.results, kind) for kind in run_kinds(self.results)},
                "tracker_ratio_median": _median([tracker_ratio(r) for r in self.results]),
                "perception_ratio_median": _median([perception_ratio(r) for r in self.results])}


def run_kinds(results: list) -> list[str]:
    """The run kinds of the first repeat (every repeat runs the same)."""
    return [r.kind for r in results[0].runs] if results else []


def run_figures(res, kind: str) -> dict[str, float | None]:
    """One repeat's key figures of run `kind` (RUN_FIGURES labels); None where not measured."""
    r = res.run(kind)
    if r is None:
        return {label: None for label, _ in RUN_FIGURES}
    dec = res.decode_fps
    return {"fps": r.fps, "/decode": r.fps / dec if r.fps and dec else None,
            "perception CPU": r.stage_cpu_ms.get("perception"), "tracker CPU": r.stage_cpu_ms.get("tracker"),
            "e2e p99": r.e2e_ms.get("p99"), "dropped": float(r.dropped)}


def tracker_ratio(res) -> float | None:
    """The tracker's p50 in run 'off' over its p50 alone, in one repeat."""
    off, ta = res.run("off"), res.tracker_alone
    p50 = off.stage_p50_ms.get("tracker") if off is not None else None
    return p50 / ta.p50_ms if p50 and ta is not None and ta.p50_ms else None


def perception_ratio(res) -> float | None:
    """Perception's thread CPU per frame in run 'off' over the same work alone, in one repeat."""
    off, pa = res.run("off"), res.perception_alone
    cpu = off.stage_cpu_ms.get("perception") if off is not None else None
    return cpu / pa.cpu_ms_per_frame if cpu and pa is not None and pa.cpu_ms_per_frame else None


def _median(values: list[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.median(v)) if v else None


def median_figures(results: list, kind: str) -> dict[str, float | None]:
    """The median over repeats of each key figure of run `kind`."""
    per = [run_figures(r, kind) for r in results]
    return {label: _median([p[label] for p in per]) for label, _ in RUN_FIGURES}


def _cell(v: float | None, fmt: str, width: int) -> str:
    return f"{'-' if v is None else format(v, fmt):>{width}s}"


def format_repeats(rep: PipelineRepeats) -> str:
    """Every repeat's key figures per run kind, then the median and the range (min-max)."""
    res = rep.results
    heads = [label for label, _ in RUN_FIGURES]
    widths = [max(len(h), 8) for h in heads]
    lines = [f"bench pipeline, {len(res)} repeats in a row on {res[0].source} ({res[0].frames} frames): "
             "each repeat's ratios against its own decode floor and tracker alone", ""]
    for kind in run_kinds(res):
        lines.append(f"[{kind}] {'repeat':>8s} {'decode fps':>10s} " + " ".join(f"{h:>{w}s}" for h, w in zip(heads, widths))
                     + (f" {'trk/alone':>9s} {'perc/alone':>10s}" if kind == "off" else ""))
        rows = []
        for i, r in enumerate(res):
            fig = run_figures(r, kind)
            rows.append((fig, tracker_ratio(r)))
            lines.append(f"{'':{len(kind) + 2}s} {i + 1:>8d} {r.decode_fps:10.1f} "
                         + " ".join(_cell(fig[h], f, w) for (h, f), w in zip(RUN_FIGURES, widths))
                         + (" " + _cell(tracker_ratio(r), ".2f", 9) + " " + _cell(perception_ratio(r), ".2f", 10)
                            if kind == "off" else ""))
        med = median_figures(res, kind)
        lines.append(f"{'':{len(kind) + 2}s} {'median':>8s} {_median([r.decode_fps for r in res]):10.1f} "
                     + " ".join(_cell(med[h], f, w) for (h, f), w in zip(RUN_FIGURES, widths))
                     + (" " + _cell(_median([t for _, t in rows]), ".2f", 9) + " "
                        + _cell(_median([perception_ratio(r) for r in res]), ".2f", 10) if kind == "off" else ""))
        rng = []
        for (h, f), w in zip(RUN_FIGURES, widths):
            v = [fig[h] for fig, _ in rows if fig[h] is not None]
            rng.append(f"{(format(min(v), f) + '-' + format(max(v), f)) if v else '-':>{w}s}")
        dec = [r.decode_fps for r in res]
        lines.append(f"{'':{len(kind) + 2}s} {'range':>8s} {format(min(dec), '.1f') + '-' + format(max(dec), '.1f'):>10s} "
                     + " ".join(rng))
        lines.append("")
    return "\n".join(lines)

