"""Local map upkeep rules."""

from __future__ import annotations

import numpy as np

from rgs_edge.tracking.config import LocalMapConfig
from rgs_edge.tracking.local_map import MapPoints, cull_points, depth_edge_ok, select_local_kfs


def _pts(n):
    p = MapPoints(2)  # grows
    p.add(np.zeros((n, 3)), np.zeros((n, 32), np.uint8), 0, np.ones(n), np.zeros(n, int))
    return p


def test_map_points_grow_and_ids():
    p = _pts(5)
    ids = p.add(np.ones((3, 3)), np.zeros((3, 32), np.uint8), 2, np.ones(3), np.zeros(3, int))
    assert ids.tolist() == [5, 6, 7] and p.n == 8 and p.good[:8].all() and p.created_kf[7] == 2


def test_cull_points_found_ratio_and_observations():
    p = _pts(4)
    cfg = LocalMapConfig(cull_found_ratio=0.25, cull_min_visible=6, cull_min_kf_obs=2, cull_after_kfs=3)
    p.n_visible[:4] = [10, 10, 3, 10]
    p.n_found[:4] = [2, 3, 0, 9]
    p.n_kf_obs[:4] = [5, 5, 5, 1]
    assert cull_points(p, current_kf=1, cfg=cfg) == 1  # 0: 2/10 < 0.25
    assert p.good[:4].tolist() == [False, True, True, True]
    assert cull_points(p, current_kf=3, cfg=cfg) == 1  # 3: one kf observation, 3 kfs later
    assert p.good[:4].tolist() == [False, True, True, False]


def test_depth_edge_rejects_discontinuities_and_holes():
    d = np.full((20, 20), 2.0, np.float32)
    d[:, 10:] = 3.0
    d[15:, :5] = 0.0
    uv = np.array([[5.0, 5.0], [10.0, 5.0], [2.0, 16.0]])
    assert depth_edge_ok(d, uv, 0.03).tolist() == [True, False, False]


def test_select_local_kfs():
    cfg = LocalMapConfig(n_recent_kfs=2, max_local_kfs=4, near_kf_dist_m=1.0, near_kf_angle_deg=40)
    centres = np.array([[0, 0, 0], [5, 0, 0], [6, 0, 0], [0.5, 0, 0], [9, 0, 0], [9, 0, 1]], float)
    axes = np.tile([0.0, 0, 1], (6, 1))
    axes[3] = [1.0, 0, 0]  # near but looking elsewhere
    covis = np.array([0, 0, 7, 0, 0, 0])
    sel = select_local_kfs(centres, axes, covis, np.array([0.1, 0, 0]), np.array([0, 0, 1.0]), cfg)
    assert sel.tolist() == [0, 2, 4, 5]  # recent 4,5; covisible 2; near 0 (3 looks away)


def test_compact_points_drops_bad_rows_and_renumbers_observations():
    from rgs_edge.tracking.features import Features
    from rgs_edge.tracking.local_map import KeyframeData, compact_points

    pts = MapPoints(4)
    pts.add(np.arange(15.0).reshape(5, 3), np.arange(5)[:, None].repeat(32, 1).astype(np.uint8), 0, np.ones(5),
            np.zeros(5, int))
    pts.good[[1, 3]] = False
    f = Features(np.zeros((4, 2)), np.zeros(4, int), np.zeros(4, np.float32), np.zeros((4, 32), np.uint8), np.ones(4))
    kf = KeyframeData(0, 0, 0.0, np.eye(4), f, np.array([0, 1, -1, 4]), np.array([1, 2, 4]))
    gone = KeyframeData(1, 5, 0.1, np.eye(4), f, np.zeros(0, np.int64), np.zeros(0, np.int64), culled=True)
    remap = compact_points(pts, [kf, gone])
    assert remap.tolist() == [0, -1, 1, -1, 2]
    assert pts.n == 3 and pts.good[:3].all()
    assert np.array_equal(pts.p_w[:3], [[0, 1, 2], [6, 7, 8], [12, 13, 14]])
    assert pts.desc[:3, 0].tolist() == [0, 2, 4]
    assert kf.point_ids.tolist() == [0, -1, -1, 2] and kf.tracked_ids.tolist() == [1, 2]
    new = pts.add(np.zeros((1, 3)), np.zeros((1, 32), np.uint8), 0, np.ones(1), np.zeros(1, int))
    assert new.tolist() == [3]
