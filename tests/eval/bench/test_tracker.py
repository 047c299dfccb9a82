"""`rgs-edge bench tracker` against golden figures recorded at commit 09bf4ba (see conftest.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgs_edge.eval.bench.tracker import FAR_CM, bench_tracker, format_tracker
from rgs_edge.eval.bench.tracker_alone import bench_tracker_alone
from rgs_edge.tracking.config import TrackerConfig
from tests.eval.bench.conftest import GEN, check_run, thin_groundtruth

# eval.runs.run_and_score's figures per row at 09bf4ba on the static and people sequences of
# conftest.GEN, cpu profile (the rows of `rgs-edge bench tracker`); the own-perception row
# re-recorded at af25a8d (main just before the move, with the cpu profile of 45a46e8 frozen in
# golden_cpu.yaml: perception changed in between; the other rows are the same), and its ATE and
# IoU again at de7a6dd (the mask regions' flow on the whole grid box: masks a little different).
ROWS = {
    ("static", "no masks"): dict(ate_rmse_cm=0.3678177990285278, n_matched=30, frames_tracked=30, frames_lost=0,
                                 keyframes=2),
    ("people", "ground-truth masks"): dict(ate_rmse_cm=0.5139445057744527, n_matched=30, frames_tracked=30,
                                           frames_lost=0, keyframes=2, recall_pooled=1.0, recall_per_frame=1.0,
                                           iou_pooled=1.0, frames_with_dynamic=30),
    ("people", "no masks"): dict(ate_rmse_cm=0.4468714601689672, n_matched=30, frames_tracked=30, frames_lost=0,
                                 keyframes=2, recall_pooled=0.0, recall_per_frame=0.0, iou_pooled=0.0,
                                 frames_with_dynamic=30),
    ("people", "own perception (selfie)"): dict(ate_rmse_cm=1.3447381659960753, n_matched=30, frames_tracked=30,
                                                frames_lost=0, keyframes=3, recall_pooled=1.0, recall_per_frame=1.0,
                                                iou_pooled=0.4975973147369859, frames_with_dynamic=30),
}
# bench/perception_integration.py `runs` printed the precision of the masks the tracker used (its
# "selfie" row is the own-perception row's run); with every dynamic pixel masked (recall 1) it
# equals the pooled IoU: 0.529 at 09bf4ba, 0.496 at 45a46e8 (both times equal to the IoU), and so
# the de7a6dd IoU here.
OWN_PRECISION_POOLED = 0.4975973147369859

# tracking.bench.bench_tracker at 09bf4ba (ATE with its own 0.01 s association window) with the
# local BA inline (the default BA thread makes "ours" differ from run to run): (ATE cm, tracked).
ALONE_AT_09BF4BA = {
    "static": {"ours": (0.3678177967701896, 30), "opencv": (1.350921178168119, 30)},
    "people": {"ours": (0.5139445054117401, 30), "opencv": (1.7528767620749366, 30)},
    "people_thin": {"ours": (0.45316543733121084, 30), "opencv": (1.7637530930745275, 30)},
}
# The one deliberate change: the tracker bench now scores with eval.trajectory_metrics, i.e. the
# 0.02 s window of `rgs-edge eval`, so both print the same ATE for the same trajectory. On
# static/people the ground truth (100 Hz) is within 5 ms of every frame and both windows pair
# the same poses: the figures are those of 09bf4ba. On people_thin (every 2nd frame's nearest
# ground truth 11-16 ms away) 0.01 s paired 15 of 30 frames; 0.02 s pairs all 30, which gives
# these figures (recorded from this commit's bench_tracker_alone).
ALONE_THIN_NOW = {"ours": (0.5477803513579318, 30), "opencv": (1.719599781467357, 30)}

# every LM step, as the BA of 09bf4ba ran (local_ba.converged_rel 0: no early stop)
INLINE_BA = TrackerConfig(local_ba=dataclasses.replace(TrackerConfig().local_ba, mode="inline", converged_rel=0.0))


@pytest.mark.slow
def test_bench_tracker_rows_match_golden(golden_root, cpu_cfg, tmp_path):
    res = bench_tracker(cpu_cfg, tmp_path, gen=GEN, seq_root=golden_root, alone=False)
    got = {(r.sequence, r.masks): r.score for r in res.rows}
    # The own perception on the static sequence came later (no golden figures): what the masks
    # take from a scene where nothing moves, and whether the pose guard fires there.
    static_own = ("static", "own perception (selfie)")
    assert [k for k in got if k != static_own] == list(ROWS) and static_own in got
    assert got[static_own].pose_guard_rejections == 0
    for key, golden in ROWS.items():
        check_run(got[key], golden, key)
    for r in res.rows:  # the worst frame is the maximum of the per-frame errors listed above FAR_CM
        assert r.score.ate_max_cm >= r.score.ate_rmse_cm
        assert all(f.error_cm > FAR_CM for f in r.far)
        assert (r.score.ate_max_cm > FAR_CM) == bool(r.far), (r.sequence, r.masks)
    assert got[("people", "own perception (selfie)")].masks.precision_pooled == pytest.approx(OWN_PRECISION_POOLED)
    # `rgs-edge eval` on the files of a row prints the row's ATE (one implementation, one window).
    from rgs_edge.eval.trajectory_metrics import evaluate_trajectory

    ev = evaluate_trajectory(golden_root / GEN.with_variant("static").slug / "groundtruth.txt",
                             tmp_path / "static" / "trajectory.txt")
    assert ev.rmse_cm == got[("static", "no masks")].ate_rmse_cm
    text = format_tracker(res)
    assert "1.345" in text and "1.000/1.000" in text and (tmp_path / "accuracy.json").is_file()
    import json

    saved = json.loads((tmp_path / "accuracy.json").read_text())["rows"]
    assert [(r["sequence"], r["masks"]) for r in saved] == list(got)  # the label, not the mask score
    assert saved[-1]["mask_score"]["recall_pooled"] == got[("people", "own perception (selfie)")].masks.recall_pooled


def test_tracker_alone_matches_golden_and_scores_with_the_eval_window(golden_root, tmp_path):
    from rgs_edge.eval.sequences import load_sequence
    from rgs_edge.eval.trajectory_metrics import evaluate_poses

    people = golden_root / GEN.slug
    thin = thin_groundtruth(people, tmp_path / "people_thin")
    seqs = {"static": (golden_root / GEN.with_variant("static").slug, False), "people": (people, True),
            "people_thin": (thin, True)}
    for name, (d, masks) in seqs.items():
        res = bench_tracker_alone([d], masks=masks, cfg=INLINE_BA)[d.name]
        got = {m: (r["ate_cm"], r["tracked"]) for m, r in res.items()}
        want = ALONE_THIN_NOW if name == "people_thin" else ALONE_AT_09BF4BA[name]
        for m in ("ours", "opencv"):
            assert got[m] == pytest.approx(want[m], rel=1e-9), (name, m)
        assert res["ours"]["ba_mode"] == "inline" and res["opencv"]["failed_steps"] == 0
    # What the 0.01 s window did on people_thin: half the frames unpaired.
    s = load_sequence(thin, masks=False)
    t = np.array([f.t_sensor_s for f in s.frames])
    T = np.stack([s.gt_poses[int(np.argmin(np.abs(s.gt_t_s - x)))].T_wc for x in t])
    assert evaluate_poses(s.gt_t_s, s.gt_T_wc, t, T, t_max_diff_s=0.01).n_matched == 15
    assert evaluate_poses(s.gt_t_s, s.gt_T_wc, t, T).n_matched == 30
