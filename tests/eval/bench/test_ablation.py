import pytest

from rgs_edge.config import load_config
from rgs_edge.errors import ConfigError
from rgs_edge.eval.bench.ablation import ablation_configs


def test_rows_switch_exactly_what_table_vi_varies():
    rows = dict(ablation_configs(load_config("cpu", ["perception.detector=selfie"])))
    assert rows["no removal"].perception.detector == "none"
    masked = rows["removal (selfie), no restoration"]
    assert masked.perception.detector == "selfie" and not masked.restoration.enabled
    full_m = rows["full: removal + restoration, tracker on masked"]
    full_r = rows["full: removal + restoration, tracker on restored"]
    assert full_m.restoration.enabled and full_m.mapper.enabled
    assert full_m.restoration.tracker_input == "masked"
    assert full_r.restoration.tracker_input == "restored"


def test_needs_a_model_detector():
    with pytest.raises(ConfigError, match="perception.detector"):
        ablation_configs(load_config("cpu", ["perception.detector=none"]))


def test_rows_write_to_distinct_folders_and_off_rows_track_masked():
    from rgs_edge.eval.bench.ablation import _slug

    cfg = load_config("cpu", ["perception.detector=selfie", "restoration.enabled=true",
                              "restoration.tracker_input=restored"])
    rows = ablation_configs(cfg)
    assert len({_slug(label) for label, _ in rows}) == len(rows)
    for label, c in rows:
        if not c.restoration.enabled:
            assert c.restoration.tracker_input == "masked", label


# run_and_score's figures per row at 09bf4ba (see conftest.py) on the generated people sequence
# of conftest.GEN, the cpu profile with conftest.MAPPER_SETS; the selfie rows re-recorded at
# af25a8d (main just before the move, the cpu profile of 45a46e8 frozen in golden_cpu.yaml:
# perception changed in between), their ATE and IoU again at de7a6dd (the mask regions' flow on
# the whole grid box).
GOLDEN = {
    "no removal": dict(ate_rmse_cm=0.4468714601689672, n_matched=30, frames_tracked=30, frames_lost=0, keyframes=2,
                       recall_pooled=0.0, recall_per_frame=0.0, iou_pooled=0.0, frames_with_dynamic=30),
    "removal (selfie), no restoration": dict(ate_rmse_cm=1.3447381659960753, n_matched=30, frames_tracked=30,
                                             frames_lost=0, keyframes=3, recall_pooled=1.0, recall_per_frame=1.0,
                                             iou_pooled=0.4975973147369859, frames_with_dynamic=30),
    "full: removal + restoration, tracker on masked": dict(
        ate_rmse_cm=1.3447381659960753, n_matched=30, frames_tracked=30, frames_lost=0, keyframes=3,
        recall_pooled=1.0, recall_per_frame=1.0, iou_pooled=0.4975973147369859, frames_with_dynamic=30),
    # Not reproducible before the move either (2.449 cm, then 3.277 cm on the same inputs): what the
    # tracker gets depends on which restored keyframes the restoration thread has finished.
    "full: removal + restoration, tracker on restored": None,
    "removal (ground-truth masks)": dict(ate_rmse_cm=0.5139445057744527, n_matched=30, frames_tracked=30,
                                         frames_lost=0, keyframes=2, recall_pooled=1.0, recall_per_frame=1.0,
                                         iou_pooled=1.0, frames_with_dynamic=30),
}


@pytest.mark.slow
def test_bench_ablation_matches_golden(golden_root, tmp_path):
    from rgs_edge.eval.bench.ablation import bench_ablation, format_ablation
    from tests.eval.bench.conftest import GEN, GOLDEN_PROFILE, MAPPER_SETS, check_run

    res = bench_ablation(load_config(GOLDEN_PROFILE, MAPPER_SETS), tmp_path, gen=GEN, seq_root=golden_root)
    assert [label for label, _ in res.rows] == list(GOLDEN)
    for label, score in res.rows:
        if GOLDEN[label] is None:
            # Only what does not depend on the threads' timing: the masks (whole people in view,
            # recall 1.0 over 12 runs on a loaded host while the ATE ranged 5-60 cm and 0-2 frames
            # were lost), and every frame accounted for, each tracked pose matched to the ground truth.
            assert (score.masks.recall_pooled, score.masks.frames_scored) == (1.0, 30), label
            assert score.frames_tracked + score.frames_lost == 30, label
            assert score.n_matched == score.frames_tracked, label
        else:
            check_run(score, GOLDEN[label], label)
    assert "1.345" in format_ablation(res) and (tmp_path / "ablation.json").is_file()


def test_bench_ablation_refuses_a_live_source(tmp_path):
    from rgs_edge.eval.bench.ablation import bench_ablation

    with pytest.raises(ConfigError, match="tum:DIR or bonn:DIR"):
        bench_ablation(load_config("cpu"), tmp_path, source="oakd")
