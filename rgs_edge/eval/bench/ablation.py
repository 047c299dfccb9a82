"""`rgs-edge bench ablation`: the paper's Table VI on one sequence (ATE RMSE per configuration).

Rows: no dynamic removal; removal (masks) without restoration; the full system (removal +
keyframe restoration + mapper) with the tracker fed masked images, and with it fed restored
ones; and, where the sequence has ground-truth masks, removal with those masks as the reference.
The detector of the removal rows is the profile's (the selfie segmenter on the CPU profile).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

from rgs_edge.errors import ConfigError
from rgs_edge.eval.bench.common import RunScore, dash, run_and_score
from rgs_edge.eval.masks import RECALL_HEADER, fmt_recall
from rgs_edge.eval.sequences import Generated, bench_sequence
from rgs_edge.io.atomic import atomic_write_json

log = logging.getLogger(__name__)

DEFAULT = Generated("people", frames=300, seed=1000)


def _with(cfg, section: str, **kw):
    return dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section), **kw)})


def ablation_configs(cfg) -> list[tuple[str, object]]:
    """The Table VI rows as (label, RunConfig); pure, for tests."""
    det = cfg.perception.detector
    if det in ("none", "external"):
        raise ConfigError(f"bench ablation: profile '{cfg.profile_name}' has perception.detector={det}; "
                          "use a profile with a model detector or --set perception.detector=selfie")
    off = _with(_with(cfg, "restoration", enabled=False, tracker_input="masked"), "mapper", enabled=False)
    full = _with(_with(cfg, "restoration", enabled=True), "mapper", enabled=True)
    return [
        ("no removal", _with(off, "perception", detector="none")),
        (f"removal ({det}), no restoration", off),
        ("full: removal + restoration, tracker on masked", _with(full, "restoration", tracker_input="masked")),
        ("full: removal + restoration, tracker on restored", _with(full, "restoration", tracker_input="restored")),
    ]


def _slug(label: str) -> str:
    """A configuration label -> a distinct output folder name."""
    return "".join(c if c.isalnum() else "_" for c in label).strip("_")


@dataclass
class AblationBench:
    sequence: str
    rows: list[tuple[str, RunScore]]  # (configuration, score)

    def to_dict(self) -> list[dict]:
        return [{"configuration": label, **r.to_dict()} for label, r in self.rows]


def bench_ablation(cfg, out: Path, source: str | None = None,
                 gen: Generated = DEFAULT, seq_root: Path | None = None) -> AblationBench:
    """The Table VI rows on `source` (tum:DIR/bonn:DIR with groundtruth.txt) or the generated `gen`."""
    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    if source is not None and not source.startswith(("tum:", "bonn:", "synth:")):
        raise ConfigError(f"bench ablation --source {source}: give tum:DIR or bonn:DIR with groundtruth.txt")
    seq = bench_sequence(source, gen, seq_root)
    rows = []
    for label, c in ablation_configs(cfg):
        log.info("ablation: %s", label)
        rows.append((label, run_and_score(c, seq, out / _slug(label), None)))
    if (seq / "masks_gt").is_dir():
        ext = _with(_with(_with(cfg, "perception", detector="external"), "restoration", enabled=False),
                    "mapper", enabled=False)
        rows.append(("removal (ground-truth masks)", run_and_score(ext, seq, out / "gt_masks", seq / "masks_gt")))
    res = AblationBench(str(seq), rows)
    atomic_write_json(out / "ablation.json", res.to_dict(), indent=2)
    return res


def format_ablation(res: AblationBench) -> str:
    lines = ["", f"Table VI (ablation) on {res.sequence}",
             f"{'configuration':52s} {'ATE RMSE cm':>12s} {RECALL_HEADER:>12s} {'lost':>6s} {'KFs':>5s}"]
    for label, r in res.rows:
        lines.append(f"{label:52s} {r.ate_rmse_cm:12.3f} {fmt_recall(r.masks):>12s} {dash(r.frames_lost):>6s} "
                     f"{dash(r.keyframes):>5s}")
    return "\n".join(lines)
