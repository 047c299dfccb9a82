"""The frames of a run far off the ground truth: which mask missed what, and the picture."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgs_edge.errors import ShapeError
from rgs_edge.eval.bench.tracker_frames import (EDGE_BAND_PX, MaskMiss, edge_band, explain, far_frames,
                                                mask_miss, picture)


def _box(h, w, y0, y1, x0, x1):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_mask_miss_counts_missed_pixels_and_their_share_at_the_edge():
    gt = _box(60, 80, 10, 50, 60, 80)  # a person cut by the right edge
    pred = _box(60, 80, 10, 50, 40, 70)  # masked the inner half only
    rec, n, edge, left = mask_miss(pred, gt)
    assert n == 40 * 10 and rec == pytest.approx(0.5)
    assert edge == pytest.approx(1.0)  # every missed column is within the band of the edge
    assert left == pytest.approx(400 / (60 * 80 - 40 * 30))  # of what the mask leaves unmasked
    assert mask_miss(None, gt)[:2] == (0.0, 800)
    assert np.isnan(mask_miss(pred, np.zeros_like(gt))[0])
    with pytest.raises(ShapeError):
        mask_miss(pred[:, :40], gt)


def test_edge_band_is_the_border_strip():
    b = edge_band(100, 120)
    assert b[0, 60] and b[50, EDGE_BAND_PX - 1] and not b[50, EDGE_BAND_PX] and not b[50, 60]


def test_explain_names_the_miss_the_starved_tracker_or_tracking():
    at_edge = explain(MaskMiss(0.5, 400, 1.0, 0.05), 0.01, "a", "a")
    assert "missed 50 %" in at_edge and "image edge" in at_edge
    before = explain(MaskMiss(0.5, 400, 0.1, 0.05), 0.01, "a", "b")
    assert "before it" in before and "inside" in before
    assert "starved" in explain(MaskMiss(0.99, 10, 0.0, 0.001), 0.4, "a", "a")
    assert "tracking error" in explain(MaskMiss(0.99, 10, 0.0, 0.001), 0.02, "a", "a")
    assert "drift" in explain(MaskMiss(float("nan"), 0, 0.0, 0.0), 0.0, "a", "a")
    # people filling the view: 5 % of them missed is a fifth of what the tracker sees
    crowded = explain(MaskMiss(0.95, 15000, 0.8, 0.2), 0.05, "a", "a")
    assert "missed 5 %" in crowded and "20 % of what it left the tracker" in crowded


def test_picture_shows_frame_the_run_mask_with_misses_red_and_ground_truth():
    rgb = np.full((20, 30, 3), 200, np.uint8)
    gt = _box(20, 30, 5, 15, 5, 25)
    pred = _box(20, 30, 5, 15, 5, 15)
    img = picture(rgb, pred, gt)
    assert img.shape == (20, 90, 3) and img.dtype == np.uint8
    assert (img[:, :30] == rgb).all()
    assert tuple(img[10, 30 + 20]) == (255, 0, 0)  # missed dynamic pixel
    assert img[10, 30 + 10, 2] > img[10, 30 + 10, 0]  # masked: blue
    assert img[10, 60 + 20, 1] > img[10, 60 + 20, 0]  # ground truth: green
    assert tuple(img[1, 31]) == (100, 100, 100)  # static, unmasked: dimmed


def test_far_frames_explain_each_frame_above_the_threshold_from_the_window(tmp_path):
    seq, run, pics = tmp_path / "seq", tmp_path / "run_own", tmp_path / "pics"
    for d in (seq / "rgb", seq / "masks_gt", run / "masks"):
        d.mkdir(parents=True)
    names = [f"{100 + i / 30:.6f}" for i in range(8)]
    (seq / "rgb.txt").write_text("# color images\n" + "".join(f"{n} rgb/{n}.png\n" for n in names))
    gt = _box(40, 60, 10, 30, 40, 60)
    for i, n in enumerate(names):
        cv2.imwrite(str(seq / "rgb" / f"{n}.png"), np.full((40, 60, 3), 90, np.uint8))
        cv2.imwrite(str(seq / "masks_gt" / f"{n}.png"), gt.astype(np.uint8) * 255)
        own = np.zeros_like(gt) if i == 4 else gt  # frame 4 misses the person
        cv2.imwrite(str(run / "masks" / f"{n}.png"), own.astype(np.uint8) * 255)
    t_s = np.array([float(n) for n in names])
    err = np.array([0.3, 0.4, 0.5, 0.4, 0.8, 2.5, 0.6, 3.0])
    got = far_frames(seq, run, t_s, err, 2.0, pics, window=2)
    assert [f.index for f in got] == [5, 7]
    assert got[0].worst == names[4] and got[0].recall == 0.0 and got[0].missed_px == 400
    assert got[0].missed_left_fraction == pytest.approx(400 / (40 * 60))
    assert "missed 100 %" in got[0].why and "before it" in got[0].why
    assert got[1].recall == 1.0 and "tracking error" in got[1].why  # frame 4 is out of its window
    for f in got:
        img = cv2.imread(f.picture)
        assert img is not None and img.shape == (40, 180, 3)
    assert sorted(p.name for p in pics.iterdir()) == [f"run_own_{names[5]}.png", f"run_own_{names[7]}.png"]
    assert far_frames(tmp_path / "run_own", run, t_s, err, 2.0, None) == []  # no masks_gt/: nothing to say
