"""Regions from the tracker's reprojection outliers: clusters moving alike, not scattered mismatches."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from rgs_edge.core.types import Pose
from rgs_edge.errors import ShapeError
from rgs_edge.perception.cadence import MaskScheduler
from rgs_edge.perception.config import PerceptionConfig, ResidualConfig
from rgs_edge.perception.residual_regions import clustered, residual_region
from tests.perception.test_cadence import _sequence


def _cluster(u0: float, v0: float, du: float, dv: float, n: int = 8, rng=None) -> np.ndarray:
    rng = rng or np.random.default_rng(0)
    uv = np.array([u0, v0]) + rng.uniform(-8, 8, (n, 2))
    res = np.array([du, dv]) + rng.uniform(-0.5, 0.5, (n, 2))
    return np.hstack([uv, res])


def test_a_cluster_moving_alike_is_kept_scattered_or_unlike_outliers_are_not():
    rng = np.random.default_rng(1)
    moving = _cluster(60, 50, 6.0, -2.0, rng=rng)
    scattered = np.hstack([rng.uniform(0, 160, (8, 2)), rng.uniform(-8, 8, (8, 2))])
    unlike = _cluster(120, 80, 0, 0, rng=rng)
    unlike[:, 2:] = rng.uniform(-10, 10, (8, 2))  # close together, residuals unrelated
    keep = clustered(np.vstack([moving, scattered, unlike]), 24, 4, 3.0)
    assert keep[:8].all()
    assert keep[8:].sum() <= 2
    with pytest.raises(ShapeError):
        clustered(np.zeros((5, 2)), 24, 4, 3.0)


def test_region_covers_the_cluster_only():
    out = np.vstack([_cluster(60, 50, 6.0, -2.0), np.array([[140.0, 100.0, 5.0, 5.0]])])
    reg = residual_region(out, 120, 160, 10, 4, 3.0)
    assert reg[50, 60] and reg[out[0, 1].astype(int), out[0, 0].astype(int)]
    assert not reg[100, 140]  # a lone outlier is a mismatch
    assert reg.sum() < 0.2 * reg.size
    assert not residual_region(np.zeros((0, 4)), 120, 160, 10, 4, 3.0).any()


def test_scheduler_masks_the_outlier_region_reported_by_the_tracker():
    frames, truth, poses = _sequence(6)
    cfg = PerceptionConfig(detector="none", combine="class",
                           residual=ResidualConfig(enabled=True, radius_px=8, min_points=4, frames=2))
    cfg = dataclasses.replace(cfg, schedule=dataclasses.replace(cfg.schedule, pose_lag_frames=0))
    on, off = MaskScheduler(cfg, None), MaskScheduler(dataclasses.replace(
        cfg, residual=ResidualConfig(enabled=False)), None)
    cluster = _cluster(50, 60, 5.0, 0.0, n=10)
    got_on, got_off = [], []
    for f in frames:
        got_on.append(on.mask_for(f))
        got_off.append(off.mask_for(f))
        for s in (on, off):
            s.feedback.note_tracked(f.frame_id, Pose(poses[f.frame_id]), False,
                                    cluster if f.frame_id == 2 else np.zeros((0, 4)))
    assert not got_on[2].dynamic.any()  # frame 2's outliers are known after it was masked
    for i in (3, 4):  # carried for `frames` tracked frames
        assert got_on[i].dynamic[55:65, 45:55].mean() > 0.8, i
    assert not got_on[5].dynamic.any()  # frames 3 and 4 reported no cluster
    assert not any(m.dynamic.any() for m in got_off)
    assert on.counts["residual_regions"] == 2


def test_region_is_the_full_frame_closing_of_the_discs_near_the_image_edges_too():
    rng = np.random.default_rng(3)
    for centre in ([5.0, 240.0], [630.0, 470.0], [320.0, 2.0], [700.0, 240.0]):
        pts = np.asarray(centre) + rng.normal(0, 15, (12, 2))
        out = np.concatenate([pts, np.tile([4.0, 0.0], (12, 1))], 1)
        got = residual_region(out, 480, 640, 24, 4, 3.0)
        keep = clustered(out, 24, 4, 3.0)
        ref = np.zeros((480, 640), np.uint8)
        for u, v in np.rint(out[keep, :2]).astype(int):
            cv2.circle(ref, (int(u), int(v)), 24, 1, -1)
        ref = cv2.morphologyEx(ref, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (49, 49)))
        assert np.array_equal(got, ref.astype(bool)), centre
