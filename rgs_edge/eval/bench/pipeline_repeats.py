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


def _cell(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def format_repeats(rep: PipelineRepeats) -> str:
    """Every repeat's key figures per run kind, then the median and the range (min-max)."""
    res = rep.results
    heads = [label for label, _ in RUN_FIGURES]
    widths = [max(len(h), 8) for h in heads]
    dec = [r.decode_fps for r in res]
    lines = [f"bench pipeline, {len(res)} repeats in a row on {res[0].source} ({res[0].frames} frames): "
             "each repeat's ratios against its own decode floor and tracker alone", ""]
    for kind in run_kinds(res):
        off = kind == "off"  # the alone ratios belong to run 'off'
        figs = [run_figures(r, kind) for r in res]
        ratios = [(tracker_ratio(r), perception_ratio(r)) for r in res] if off else []
        indent = " " * len(f"[{kind}] ")

        def row(name: str, decode: str, cells: list[str], alone: tuple = ()) -> str:
            tail = "".join(f" {a:>{w}s}" for a, w in zip(alone, (9, 10)))
            return f"{name:>8s} {decode:>10s} " + " ".join(f"{c:>{w}s}" for c, w in zip(cells, widths)) + tail

        def cells(fig: dict) -> list[str]:
            return [_cell(fig[h], f) for h, f in RUN_FIGURES]

        lines.append(f"[{kind}] " + row("repeat", "decode fps", heads, ("trk/alone", "perc/alone") if off else ()))
        for i, fig in enumerate(figs):
            alone = tuple(_cell(v, ".2f") for v in ratios[i]) if off else ()
            lines.append(indent + row(str(i + 1), f"{dec[i]:.1f}", cells(fig), alone))
        med = {h: _median([fig[h] for fig in figs]) for h in heads}
        alone = tuple(_cell(_median([r[j] for r in ratios]), ".2f") for j in (0, 1)) if off else ()
        lines.append(indent + row("median", f"{_median(dec):.1f}", cells(med), alone))
        spans = []
        for h, f in RUN_FIGURES:
            v = [fig[h] for fig in figs if fig[h] is not None]
            spans.append(f"{format(min(v), f)}-{format(max(v), f)}" if v else "-")
        lines.append(indent + row("range", f"{min(dec):.1f}-{max(dec):.1f}", spans))
        lines.append("")
    return "\n".join(lines)
