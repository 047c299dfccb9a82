"""`rgs-edge bench tracker`: accuracy and latency of the tracker on sequences it has never seen.

Without --source: generated `static` and dynamic (`people` by default) sequences with a seed no
test uses (1000). The full pipeline runs on each (static; dynamic with ground-truth masks as
external masks, without masks, and with the profile's own perception when it has a detector),
every trajectory scored by eval.trajectory_metrics; then the tracker alone is timed against
OpenCV's RGB-D odometry on one thread (tracker_alone). With --source, the same rows on that one
sequence (the ground-truth-mask row only where it has masks_gt/).

Per row: ATE RMSE and the worst single frame (both after the SE(3) alignment, of the final
trajectory.txt), dynamic-pixel recall pooled / per frame / worst frame, static pixels masked (%
of the image), pose-guard rejections and the perception thread's CPU per frame; then every frame
above FAR_CM with why (eval/bench/tracker_frames.py), a picture of each (frame | the run's mask |
ground-truth mask) in OUT/tracker/frames_above_<FAR_CM>cm/.

--against REV adds, on every sequence, a row of revision REV's own perception and tracker (its
code and its CPU profile, mapping off; eval/bench/revision.py), scored by the same functions:
the "no worse than before" comparison of a change, side by side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rgs_edge.config.loader import apply_overrides
from rgs_edge.eval.bench.common import RunScore, dash, run_and_score
from rgs_edge.eval.bench.tracker_frames import FarFrame, far_frames
from rgs_edge.eval.masks import RECALL_HEADER, STATIC_BANDS_PX, fmt_recall
from rgs_edge.eval.sequences import Generated, bench_sequence
from rgs_edge.io.atomic import atomic_write_json

BENCH_SEED = 1000
DEFAULT = Generated("people", frames=600, seed=BENCH_SEED)
# Tracking alone: no mapper, no restoration (applied before the user's --set, which may turn them on).
DEFAULT_SETS = ["mapper.enabled=false", "restoration.enabled=false"]
# Frames whose pose error exceeds this (cm) are listed with why, and pictured.
FAR_CM = 2.0


@dataclass(frozen=True, slots=True)
class TrackerRow:
    sequence: str
    masks: str
    score: RunScore
    far: tuple[FarFrame, ...] = ()  # frames above FAR_CM, explained


@dataclass
class TrackerBench:
    title: str
    rows: list[TrackerRow]
    alone: dict = field(default_factory=dict)  # tracker_alone.bench_tracker_alone's figures

    def to_dict(self) -> dict:
        return {"title": self.title, "far_cm": FAR_CM,
                "rows": [{**{k: v for k, v in r.score.to_dict().items() if k != "masks"},
                          "sequence": r.sequence, "masks": r.masks, "mask_score": r.score.to_dict()["masks"],
                          "far_frames": [f.to_dict() for f in r.far]} for r in self.rows],
                "alone": self.alone}


def bench_tracker(cfg, out: Path, source: str | None = None, gen: Generated = DEFAULT,
                  seq_root: Path | None = None, alone: bool = True, against: str | None = None) -> TrackerBench:
    """cfg: the RunConfig of the profile; out: benchmark folder (runs, sequences, accuracy.json);
    source: a sequence spec instead of the generated ones; gen: the generated dynamic sequence
    (the static one has the same frames, seed and size); alone: also time the tracker alone;
    against: a git revision whose own perception runs beside this one's on every sequence."""
    from rgs_edge.eval.bench.tracker_alone import bench_tracker_alone

    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    seqs: dict[str, Path] = {}
    if source is None:
        seqs["static"] = bench_sequence(None, gen.with_variant("static"), seq_root)
    dyn = bench_sequence(source, gen, seq_root)
    dyn_name = dyn.name if source is not None else gen.variant
    seqs[dyn_name] = dyn
    base = apply_overrides(cfg, ["perception.detector=none"])
    ext = apply_overrides(cfg, ["perception.detector=external"])
    own = cfg.perception.detector not in ("none", "external")
    own_name = f"own perception ({cfg.perception.detector})"
    pictures = out / f"frames_above_{FAR_CM:g}cm"

    def row(seq_name: str, masks: str, c, seq: Path, run: Path, ext_masks: Path | None) -> TrackerRow:
        from rgs_edge.eval.trajectory_metrics import frame_errors_cm

        score = run_and_score(c, seq, run, ext_masks)
        t_s, err_cm = frame_errors_cm(seq / "groundtruth.txt", run / "trajectory.txt")
        return TrackerRow(seq_name, masks, score, tuple(far_frames(seq, run, t_s, err_cm, FAR_CM, pictures)))

    rows = []
    if "static" in seqs:
        rows.append(row("static", "no masks", base, seqs["static"], out / "static", None))
        if own:  # what the own masks take from a scene without anything moving, and the guard
            rows.append(row("static", own_name, cfg, seqs["static"], out / "static_own", None))
    if (dyn / "masks_gt").is_dir():
        rows.append(row(dyn_name, "ground-truth masks", ext, dyn, out / f"{dyn_name}_gt", dyn / "masks_gt"))
    rows.append(row(dyn_name, "no masks", base, dyn, out / f"{dyn_name}_none", None))
    if own:
        rows.append(row(dyn_name, own_name, cfg, dyn, out / f"{dyn_name}_own", None))
    if against is not None:
        from rgs_edge.eval.bench.revision import check_imports_from, export_revision, run_at_revision

        sha, src = export_revision(against, out / "revisions")
        check_imports_from(src)
        for name, seq in seqs.items():
            score = run_at_revision(src, seq, out / f"{name}_at_{sha[:8]}")
            rows.append(TrackerRow(name, f"own perception @{sha[:8]}", score))
    what = f"{source}" if source is not None else \
        f"unseen generated sequences ({gen.frames} frames, {gen.width}x{gen.height}, 30 Hz, seed {gen.seed})"
    res = TrackerBench(f"Tracker accuracy on {what}", rows)
    if alone:
        res.alone = {**(bench_tracker_alone([seqs["static"]], masks=False) if "static" in seqs else {}),
                     **bench_tracker_alone([dyn], masks=(dyn / "masks_gt").is_dir())}
    atomic_write_json(out / "accuracy.json", res.to_dict(), indent=2)
    return res


def format_tracker(res: TrackerBench) -> str:
    from rgs_edge.eval.bench.tracker_alone import format_alone

    lines = ["", res.title,
             f"{'sequence':10s} {'masks':28s} {'ATE RMSE cm':>11s} {'max cm':>7s} {RECALL_HEADER + '/min':>18s} "
             f"{'static %':>8s} {'guard':>5s} {'perc CPU ms':>11s} {'matched':>7s} {'lost':>5s} {'KFs':>4s} "
             f"{'trk p50 ms':>10s}"]
    for r in res.rows:
        s = r.score
        m = s.masks
        rec = fmt_recall(m) + (f"/{m.recall_min:.3f}" if m is not None and m.frames_scored else "")
        static = f"{100 * m.static_masked_fraction:.1f}" if m is not None and m.static_masked_fraction == \
            m.static_masked_fraction else "-"
        lines.append(f"{r.sequence:10s} {r.masks:28s} {s.ate_rmse_cm:11.3f} {s.ate_max_cm:7.2f} {rec:>18s} "
                     f"{static:>8s} {dash(s.pose_guard_rejections):>5s} {dash(s.perception_cpu_ms, '.1f'):>11s} "
                     f"{s.n_matched:7d} {dash(s.frames_lost):>5s} {dash(s.keyframes):>4s} "
                     f"{dash(s.tracker_p50_ms, '.1f'):>10s}")
    banded = [r for r in res.rows if r.score.masks is not None and r.masks != "no masks"
              and r.score.masks.static_masked_bands[0] == r.score.masks.static_masked_bands[0]]
    if banded:
        near, mid = STATIC_BANDS_PX
        lines += ["", f"Static pixels masked, by distance to the nearest truly dynamic pixel (% of the image): "
                      f"<= {near:g} px (a mask's dilation) / {near:g}-{mid:g} px (lagging or grown) / "
                      f"> {mid:g} px or nothing dynamic (false detections, motion regions)"]
        for r in banded:
            a, b, c = (100 * v for v in r.score.masks.static_masked_bands)
            lines.append(f"  {r.sequence:10s} {r.masks:28s} {a:5.2f} / {b:5.2f} / {c:5.2f}")
    far = [(r, f) for r in res.rows for f in r.far if r.masks != "no masks"]
    lines += ["", f"Frames above {FAR_CM:g} cm with masks (why; frame | mask | ground-truth mask): {len(far) or 'none'}"]
    for r, f in far:
        lines.append(f"  {r.sequence} / {r.masks}: frame {f.index} ({f.name}) {f.error_cm:.2f} cm: {f.why}"
                     + (f"; {f.picture}" if f.picture else ""))
    if res.alone:
        lines += ["", "Tracker alone (one core, cv2.setNumThreads(1)) against OpenCV's RGB-D odometry, same run:",
                  format_alone(res.alone)]
    return "\n".join(lines)
