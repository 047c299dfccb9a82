"""`rgs-edge bench ablation`: the paper's Table VI on one sequence (ATE RMSE per configuration).

Rows: no dynamic removal; removal (masks) without restoration; the full system (removal +
keyframe restoration + mapper) with the tracker fed masked images, and with it fed restored
ones; and, where the sequence has ground-truth masks, removal with those masks as the reference.
The detector of the removal rows is the profile's (the selfie segmenter on the CPU profile).
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

from rgs_edge.errors import ConfigError
from rgs_edge.eval.runs import RECALL_HEADER, fmt_recall, run_and_score

log = logging.getLogger(__name__)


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


def ablation_cli(args) -> int:
    from rgs_edge.config import load_config
    from rgs_edge.eval.bench_tracker import BENCH_SEED
    from rgs_edge.sources.synth import generate

    out = Path(args.out) / "ablation"
    if args.source:
        if not args.source.startswith(("tum:", "bonn:")):
            raise ConfigError(f"bench ablation --source {args.source}: give tum:DIR or bonn:DIR with groundtruth.txt")
        seq = Path(args.source.split(":", 1)[1])
    else:
        frames = args.frames or 300
        seq = generate("people", out / "seq" / f"people-{frames}-{BENCH_SEED}", n_frames=frames, seed=BENCH_SEED)
    cfg = load_config(args.profile, list(args.overrides))
    rows = []
    for label, c in ablation_configs(cfg):
        log.info("ablation: %s", label)
        rows.append((label, run_and_score(c, seq, out / _slug(label), None)))
    if (seq / "masks_gt").is_dir():
        ext = _with(_with(_with(cfg, "perception", detector="external"), "restoration", enabled=False),
                    "mapper", enabled=False)
        rows.append(("removal (ground-truth masks)", run_and_score(ext, seq, out / "gt_masks", seq / "masks_gt")))

    print(f"\nTable VI (ablation) on {seq}")
    print(f"{'configuration':52s} {'ATE RMSE cm':>12s} {RECALL_HEADER:>12s} {'lost':>6s} {'KFs':>5s}")
    for label, r in rows:
        print(f"{label:52s} {r['ate_rmse_cm']:12.3f} {fmt_recall(r):>12s} {r.get('frames_lost', '-')!s:>6s} "
              f"{r.get('keyframes', '-')!s:>5s}")
    (out / "ablation.json").write_text(json.dumps([{"configuration": l, **r} for l, r in rows], indent=2))
    return 0
