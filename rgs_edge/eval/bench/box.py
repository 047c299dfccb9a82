"""`rgs-edge bench box`: a moving object that is not a person (the motion check's benchmark).

On the generated `box` sequence (a seed no test uses), the class-only removal of the paper (the
person segmenter cannot know a box) runs beside class-or-motion and motion alone: the ATE of
each and the recall of the masks the tracker used against the box's ground-truth masks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rgs_edge.config.loader import apply_overrides
from rgs_edge.eval.bench.common import RunScore, run_and_score
from rgs_edge.eval.masks import RECALL_HEADER, fmt_recall
from rgs_edge.eval.sequences import Generated, bench_sequence
from rgs_edge.io.atomic import atomic_write_json

BENCH_SEED = 1000
DEFAULT = Generated("box", frames=300, seed=BENCH_SEED)
# Tracking alone: no mapper, no restoration (applied before the user's --set, which may turn them on).
DEFAULT_SETS = ["mapper.enabled=false", "restoration.enabled=false"]
FLOW_PX = 2.0  # the optical-flow motion test's threshold when the profile leaves it off


@dataclass
class BoxBench:
    sequence: str
    rows: list[tuple[str, RunScore]]  # (masks, score)

    def to_dict(self) -> list[dict]:
        return [{"masks": label, **r.to_dict()} for label, r in self.rows]


def box_configs(cfg) -> list[tuple[str, list[str]]]:
    """The rows as (label, overrides on cfg); pure."""
    rows = [("no removal", ["perception.detector=none"]),
            ("class only (paper)", ["perception.combine=class"]),
            ("class or motion", ["perception.combine=class_or_motion"]),
            ("motion only", ["perception.combine=motion"])]
    # The flow test is what sees a box sliding sideways: when the profile has it off, the
    # rows with it on are shown too.
    if cfg.perception.motion.flow_px == 0:
        flow = [f"perception.motion.flow_px={FLOW_PX}"]
        rows += [(f"class or motion +flow {FLOW_PX:g}px", flow + ["perception.combine=class_or_motion"]),
                 (f"motion only +flow {FLOW_PX:g}px", flow + ["perception.combine=motion"])]
    return rows


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label).strip("_")


def bench_box(cfg, out: Path, source: str | None = None,
              gen: Generated = DEFAULT, seq_root: Path | None = None) -> BoxBench:
    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    seq = bench_sequence(source, gen, seq_root)
    cfg = apply_overrides(cfg, ["profiling.plots=false"])
    rows = [(label, run_and_score(apply_overrides(cfg, ov), seq, out / _slug(label), None))
            for label, ov in box_configs(cfg)]
    res = BoxBench(str(seq), rows)
    atomic_write_json(out / "box.json", res.to_dict(), indent=2)
    return res


def format_box(res: BoxBench) -> str:
    lines = ["", f"Moving box (not a person) on {res.sequence}",
             f"{'masks':28s} {'ATE RMSE cm':>12s} {'box ' + RECALL_HEADER:>16s} {'IoU':>7s}"]
    for label, r in res.rows:
        iou = "-" if r.masks is None else f"{r.masks.iou_pooled:.3f}"
        lines.append(f"{label:28s} {r.ate_rmse_cm:12.3f} {fmt_recall(r.masks):>16s} {iou:>7s}")
    return "\n".join(lines)
