"""A pipeline run on a sequence with ground truth, scored: the rows of the accuracy benchmarks."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from rgs_edge.eval.masks import MaskScore, score_mask_dir


@dataclass(frozen=True, slots=True)
class RunScore:
    ate_rmse_cm: float
    n_matched: int  # estimated poses associated with the ground truth
    frames_tracked: int | None
    frames_lost: int | None
    keyframes: int | None
    tracker_p50_ms: float | None  # a timing: printed, never compared
    masks: MaskScore | None  # the masks the tracker used against masks_gt/ (None without it)
    summary: str
    ate_max_cm: float = float("nan")  # the worst single frame after the same alignment
    pose_guard_rejections: int | None = None  # run.json tracker_counts
    perception_cpu_ms: float | None = None  # perception thread CPU per frame, mean (a timing)

    def to_dict(self) -> dict:
        return asdict(self)


def run_and_score(cfg, seq: Path, out: Path, masks: Path | None) -> RunScore:
    """Run `cfg` on TUM-layout `seq` into `out` (masks: external masks dir or None) -> ATE RMSE,
    counts, tracker p50 and the recall/IoU of the masks the tracker used against seq/masks_gt."""
    from rgs_edge.runtime.supervisor import run_pipeline

    seq, out = Path(seq), Path(out)
    summary = run_pipeline(cfg, f"tum:{seq}", out, masks_dir=masks, progress=False, save_masks=True,
                           overwrite=True)  # a benchmark's own scratch
    return score_run(seq, out, summary.describe())


def score_run(seq: Path, out: Path, summary: str) -> RunScore:
    """A finished run in `out` on TUM-layout `seq`: its trajectory.txt against the ground truth,
    its counts (run.json) and timings (report.json) where present, and its saved masks (out/masks)
    against seq/masks_gt."""
    from rgs_edge.eval.trajectory_metrics import evaluate_trajectory

    seq, out = Path(seq), Path(out)
    r = evaluate_trajectory(seq / "groundtruth.txt", out / "trajectory.txt")
    counts: dict = {}
    guard = None
    if (out / "run.json").is_file():
        run = json.loads((out / "run.json").read_text())
        counts = run.get("counts", {})
        guard = (counts.get("tracker_counts") or run.get("tracker_counts") or {}).get("pose_guard_rejections")
    p50 = perc_cpu = None
    if (out / "report.json").is_file():
        stages = json.loads((out / "report.json").read_text()).get("latency_ms", {}).get("stages", {})
        p50 = stages.get("tracker", {}).get("run", {}).get("p50")
        perc_cpu = (stages.get("perception", {}).get("cpu") or {}).get("mean")
    return RunScore(ate_rmse_cm=r.rmse_cm, n_matched=r.n_matched, frames_tracked=counts.get("frames_tracked"),
                    frames_lost=counts.get("frames_lost"), keyframes=counts.get("keyframes"), tracker_p50_ms=p50,
                    masks=score_mask_dir(out / "masks", seq / "masks_gt"), summary=summary,
                    ate_max_cm=float(r.max_cm), pose_guard_rejections=guard, perception_cpu_ms=perc_cpu)


def dash(v, fmt: str = "") -> str:
    """A table cell: '-' for None, else v formatted."""
    return "-" if v is None else format(v, fmt)
