"""eval.masks: the one mask scorer."""

import math

import numpy as np
import pytest

from rgs_edge.errors import ShapeError
from rgs_edge.eval.masks import fmt_recall, score_mask_dir, score_masks


def test_score_mask_dir_recall_and_iou(tmp_path):
    from rgs_edge.io.masks import write_mask

    gt, used = tmp_path / "gt", tmp_path / "used"
    gt.mkdir()
    used.mkdir()
    g = np.zeros((10, 10), bool)
    g[:, :4] = True  # 40 px dynamic
    u = np.zeros((10, 10), bool)
    u[:, 2:6] = True  # covers 20 of them, 20 extra
    write_mask(gt / "1.0.png", g)
    write_mask(used / "1.0.png", u)
    write_mask(gt / "2.0.png", g)  # no saved mask for this frame: counts as empty
    write_mask(gt / "3.0.png", np.zeros((10, 10), bool))  # no dynamic pixels: not scored
    s = score_mask_dir(used, gt)
    assert s.frames_scored == 2
    assert abs(s.recall - 0.25) < 1e-9  # (0.5 + 0) / 2
    assert abs(s.recall_pooled - 20 / 80) < 1e-9
    assert abs(s.iou_pooled - 20 / (60 + 40)) < 1e-9
    assert abs(s.static_masked_fraction - (20 / 100 + 0 + 0) / 3) < 1e-9  # frame 1's 20 extra px
    write_mask(used / "3.0.png", np.ones((10, 10), bool))  # a frame with nothing dynamic, all masked
    assert abs(score_mask_dir(used, gt).static_masked_fraction - (0.2 + 0 + 1.0) / 3) < 1e-9
    # only_used: frame 2 (no saved mask, a real-time run's dropped frame) is left out
    su = score_mask_dir(used, gt, only_used=True)
    assert su.frames_scored == 1 and abs(su.recall_pooled - 0.5) < 1e-9
    assert abs(su.static_masked_fraction - (0.2 + 1.0) / 2) < 1e-9
    static_gt = tmp_path / "static_gt"
    static_gt.mkdir()
    write_mask(static_gt / "3.0.png", np.zeros((10, 10), bool))
    st = score_mask_dir(used, static_gt)
    assert st.frames_scored == 0 and st.static_masked_fraction == 1.0 and fmt_recall(st) == "-"
    assert score_mask_dir(used, tmp_path / "absent") is None


def test_score_masks_per_frame_pooled_and_propagated():
    g = np.zeros((10, 10), bool)
    g[:5] = True  # 50 px
    half = g.copy()
    half[:, 5:] = False  # 25 of them
    extra = g.copy()
    extra[5:, :] = True  # everything: 50 extra
    s = score_masks([g, half, extra, None], [g, g, g, None], [False, True, False, True])
    assert s.frames_scored == 3
    assert s.recall == pytest.approx((1 + 0.5 + 1) / 3) and s.recall_min == pytest.approx(0.5)
    assert s.recall_pooled == pytest.approx(125 / 150)
    assert s.iou == pytest.approx((1 + 0.5 + 0.5) / 3) and s.iou_pooled == pytest.approx(125 / 200)
    assert s.precision_pooled == pytest.approx(125 / 175)
    assert s.iou_propagated == pytest.approx(0.5) and s.recall_propagated == pytest.approx(0.5)
    assert fmt_recall(s) == "0.833/0.833" and fmt_recall(None) == "-"


def test_score_masks_missing_prediction_is_empty_and_nothing_scored_is_nan():
    g = np.ones((4, 4), bool)
    s = score_masks([None], [g])
    assert s.frames_scored == 1 and s.recall == 0.0 and s.iou == 0.0 and s.precision_pooled == 0.0
    e = score_masks([g], [np.zeros((4, 4), bool)])
    assert e.frames_scored == 0 and math.isnan(e.recall) and math.isnan(e.iou_propagated)
    assert e.static_masked_fraction == 1.0


def test_score_masks_checks_lengths_and_shapes():
    g = np.ones((4, 4), bool)
    with pytest.raises(ShapeError, match="one of each per frame"):
        score_masks([g], [g, g])
    with pytest.raises(ShapeError, match="frame 0"):
        score_masks([np.ones((4, 5), bool)], [g])


def test_static_masked_pixels_are_split_by_distance_to_the_true_mask():
    g = np.zeros((100, 100), bool)
    g[40:60, 40:60] = True
    p = g.copy()
    p[40:60, 60:65] = True  # 100 px within 5 px of the true mask
    p[40:60, 75:80] = True  # 100 px 16-20 px away
    p[0:5, 0:20] = True  # 100 px far away
    s = score_masks([p, p], [g, np.zeros_like(g)])
    frame1 = (0.01, 0.01, 0.01)
    frame2 = (0.0, 0.0, 0.07)  # nothing dynamic in the frame: all of p is wrong, and "far"
    assert s.static_masked_bands == pytest.approx(tuple((a + b) / 2 for a, b in zip(frame1, frame2)))
    assert sum(s.static_masked_bands) == pytest.approx(s.static_masked_fraction)
