from __future__ import annotations

import json

import numpy as np
import pytest

from rgs_edge.core.types import Mask
from rgs_edge.eval.bench.perception import _score, bench_models, bench_tum_person, format_table, perception_figures
from rgs_edge.perception.config import PerceptionConfig


def test_score_iou_recall_split_by_source():
    g = np.zeros((10, 10), bool)
    g[:5] = True
    a = Mask(0, g.copy(), (), "detector")
    half = g.copy()
    half[:, 5:] = False
    b = Mask(1, half, (), "propagated")
    r = _score([a, b, Mask(2, g)], [g, g, None])
    assert r["frames_scored"] == 2
    assert r["iou"] == pytest.approx(0.75) and r["recall"] == pytest.approx(0.75)
    assert r["iou_propagated"] == pytest.approx(0.5) and r["recall_propagated"] == pytest.approx(0.5)


def test_bench_models_lists_committed_and_missing():
    r = bench_models(PerceptionConfig(), runs=2)
    assert r["selfie_segmentation_landscape"]["n"] == 2 and r["selfie_segmentation_landscape"]["mean"] > 0
    assert "skipped" in r["yolov8s-seg"] and "skipped" in r["big-lama"]


def test_tum_person_and_table(shared_dir):
    r = bench_tum_person(shared_dir, PerceptionConfig(detector="selfie"))
    assert r["selfie_segmentation_landscape"]["iou"] > 0.55
    text = format_table({"models": {}, "tum_person": r})
    assert "IoU" in text


@pytest.mark.slow
def test_bench_on_generated_sequence(tmp_path):
    synth = pytest.importorskip("rgs_edge.sources.synth")
    seq = synth.generate("people", tmp_path / "seq", n_frames=8, seed=1, width=320, height=240)
    res = perception_figures(seq, PerceptionConfig(detector="selfie"), cadences=(1, 4), max_frames=8)
    json.dumps(res)  # JSON-ready
    assert res["sequence"]["frames"] == 8 and res["sequence"]["frames_with_gt_mask"] == 8
    c1, c4 = res["cadence"]["every_1"], res["cadence"]["every_4"]
    assert c1["detect_ms"]["n"] == 8 and c4["detect_ms"]["n"] == 2 and c4["propagate_ms"]["n"] == 6
    assert c1["recall"] > 0.5  # the people are real TUM/astronaut cutouts: the selfie model finds them
    assert res["restoration"]["keyframes"] >= 1
    assert "every_4" in format_table(res)


def test_mask_overlay_colours_hits_misses_and_extras():
    import numpy as np

    from rgs_edge.eval.bench.perception import mask_overlay

    rgb = np.full((2, 3, 3), 100, np.uint8)
    ours = np.array([[1, 0, 1], [0, 0, 0]], bool)
    ref = np.array([[1, 1, 0], [0, 0, 0]], bool)
    pic = mask_overlay(rgb, ours, ref)
    assert pic[0, 0, 1] > pic[0, 0, 0]  # both: green
    assert pic[0, 1, 0] > pic[0, 1, 1]  # missed: red
    assert pic[0, 2, 2] > pic[0, 2, 0]  # extra: blue
    assert (pic[1] < 100).all()  # neither: the frame, dimmed


NAN = float("nan")  # no propagated frame at every_1
# perception.bench.bench_perception on the generated people sequence of conftest.GEN, the cpu
# profile, its restoration enabled (timings left out, "n" = how many calls were timed): recorded
# at 09bf4ba (see tests/eval/bench/conftest.py), the IoUs re-recorded at af25a8d (main just
# before the move, the cpu profile of 45a46e8 frozen in golden_cpu.yaml: perception changed in
# between; recall, counts and restoration are the same), and again at de7a6dd (the mask regions'
# flow on the whole grid box; every_1 has no propagated frame and is the same).
GOLDEN_CADENCE = {
    "every_1": dict(frames_scored=30, iou=0.5395835735375092, recall=1.0, iou_propagated=NAN,
                    recall_propagated=NAN, detect_n=30, propagate_n=0, motion_n=30),
    "every_2": dict(frames_scored=30, iou=0.5070109666961704, recall=1.0, iou_propagated=0.4893706937045389,
                    recall_propagated=1.0, detect_n=15, propagate_n=15, motion_n=30),
    "every_5": dict(frames_scored=30, iou=0.4611279842249827, recall=1.0, iou_propagated=0.4509227768678364,
                    recall_propagated=1.0, detect_n=6, propagate_n=24, motion_n=30),
    "every_10": dict(frames_scored=30, iou=0.4285050126920367, recall=1.0, iou_propagated=0.42213372451072384,
                     recall_propagated=1.0, detect_n=3, propagate_n=27, motion_n=30),
}
GOLDEN_RESTORATION = dict(keyframes=3, method="temporal_telea", temporal_fraction=0.03755795981452859, timed=3)
GOLDEN_TUM_PERSON = {  # IoU, recall on the real TUM frame (needs ../shared)
    "selfie_segmentation": (0.5085383858267717, 0.9999758074271199),
    "selfie_segmentation_landscape": (0.5894765024304945, 0.8522559574210717),
    "selfie_segmentation_landscape_fp16": (0.5903988356141466, 0.8537679932260795),
}
# bench/perception_integration.py `sweep` (the profile's own cadence, every 2nd frame): the figures
# its scorer added, now in every cadence row of bench perception (its IoU was every_2's at 09bf4ba
# and 45a46e8; its pooled precision, 0.529 and 0.502 there, is not compared: not recorded at af25a8d).
GOLDEN_SWEEP = dict(recall_pooled=1.0, recall_min=1.0, iou=0.5070109666961704)
# perception.bench.bench_motion at 09bf4ba on the generated box sequence of conftest.GEN.
GOLDEN_MOTION_BOX = dict(frames=30, frames_scored=30, recall=0.0, iou=0.0, false_positive_fraction=0.0,
                         false_positive_fraction_p95=0.0, flow_px=0.0, motion_n=30)


def test_bench_perception_matches_golden(golden_root, cpu_cfg, tmp_path):
    from rgs_edge.eval.bench.perception import bench_perception, format_perception
    from tests.eval.bench.conftest import GEN

    res = bench_perception(cpu_cfg, tmp_path, gen=GEN, seq_root=golden_root, shared_dir=tmp_path / "no_shared")
    f = res.figures
    assert (f["detector"], f["every_n"], f["combine"]) == ("selfie", 2, "class_or_motion")
    assert f["sequence"]["frames"] == 30 and f["sequence"]["frames_with_gt_mask"] == 30
    assert list(f["cadence"]) == list(GOLDEN_CADENCE)
    for k, g in GOLDEN_CADENCE.items():
        c = f["cadence"][k]
        got = dict(frames_scored=c["frames_scored"], iou=c["iou"], recall=c["recall"],
                   iou_propagated=c["iou_propagated"], recall_propagated=c["recall_propagated"], detect_n=c["detect_ms"]["n"],
                   propagate_n=c["propagate_ms"]["n"], motion_n=c["motion_ms"]["n"])
        assert got == pytest.approx(g, rel=1e-9, nan_ok=True), k
    sweep = f["cadence"]["every_2"]
    assert {k: sweep[k] for k in GOLDEN_SWEEP} == pytest.approx(GOLDEN_SWEEP, rel=1e-9)
    r = f["restoration"]
    assert (r["keyframes"], r["method"], r["per_keyframe_ms"]["n"]) == (3, "temporal_telea", 3)
    assert r["temporal_fraction"] == pytest.approx(GOLDEN_RESTORATION["temporal_fraction"], rel=1e-9)
    assert "tum_person" not in f and res.picture is None
    assert (tmp_path / "perception.json").is_file() and (tmp_path / "perception.md").is_file()
    assert "every_2*" in format_perception(res)


def test_tum_person_matches_golden(shared_dir, cpu_cfg, tmp_path):
    r = bench_tum_person(shared_dir, cpu_cfg.perception, out_png=tmp_path / "p.png")
    for model, (iou, rec) in GOLDEN_TUM_PERSON.items():
        assert (r[model]["iou"], r[model]["recall"]) == pytest.approx((iou, rec), rel=1e-9), model
    assert (tmp_path / "p.png").is_file()


def test_bench_motion_matches_golden(golden_root, cpu_cfg):
    from rgs_edge.eval.bench.perception import bench_motion
    from tests.eval.bench.conftest import GEN

    m = bench_motion(golden_root / GEN.with_variant("box").slug, cpu_cfg.perception, max_frames=30)
    got = {k: m[k] for k in GOLDEN_MOTION_BOX if k != "motion_n"}
    assert got == pytest.approx({k: v for k, v in GOLDEN_MOTION_BOX.items() if k != "motion_n"})
    assert m["motion_ms"]["n"] == GOLDEN_MOTION_BOX["motion_n"]
