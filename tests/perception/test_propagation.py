from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgs_edge.core.geometry import invert_T
from rgs_edge.core.types import Mask
from rgs_edge.errors import ShapeError
from rgs_edge.perception.masks import mask_iou
from rgs_edge.perception.propagation import flow_warp_mask, mask_flow, propagate_mask, warp_mask
from tests.perception.scene import K, WALL, Patch, pose, render

BOX = Patch(1.5, -0.3, 0.1, -0.2, 0.3, (255, 0, 0))


@pytest.mark.parametrize("T_wc_cur", [pose(tx=0.15), pose(tz=0.3), pose(rot=(0, 0.08, 0)),
                                      pose(tx=-0.1, ty=0.05, rot=(0.03, -0.05, 0.02))])
def test_static_object_follows_camera_motion(T_wc_cur):
    T_wc_prev = pose()
    _, depth_prev, id_prev = render(T_wc_prev, [WALL, BOX])
    _, _, id_cur = render(T_wc_cur, [WALL, BOX])
    m = Mask(4, id_prev == 1)
    T_prev_cur = invert_T(T_wc_prev) @ T_wc_cur
    out = propagate_mask(m, depth_prev, T_prev_cur, K, frame_id=5, stride=1)
    assert out.frame_id == 5 and out.source == "propagated"
    assert mask_iou(out.dynamic, id_cur == 1) > 0.9
    # The fast path (every 2nd pixel) stays within a pixel of it, even on this small image.
    fast = propagate_mask(m, depth_prev, T_prev_cur, K, frame_id=5, stride=2)
    assert mask_iou(fast.dynamic, out.dynamic) > 0.88
    # Without propagation the stale mask would be clearly worse for real motion.
    assert mask_iou(out.dynamic, id_cur == 1) > mask_iou(m.dynamic, id_cur == 1)


def test_missing_depth_in_mask_uses_median_and_grow():
    _, depth, ids = render(pose(), [WALL, BOX])
    depth = depth.copy()
    depth[ids == 1] = np.where(np.arange((ids == 1).sum()) % 2 == 0, 0.0, 1.5)  # half the depth invalid
    _, _, id_cur = render(pose(tx=0.15), [WALL, BOX])
    out = warp_mask(ids == 1, depth, pose(tx=0.15), K, stride=1)
    assert mask_iou(out, id_cur == 1) > 0.9
    grown = propagate_mask(Mask(0, ids == 1), depth, pose(tx=0.15), K, 1, grow_px=3, stride=1).dynamic
    assert grown.sum() > out.sum() and (grown | out).sum() == grown.sum()


def test_no_depth_keeps_mask_and_empty_stays_empty():
    m = np.zeros((120, 160), bool)
    m[10:20, 10:30] = True
    np.testing.assert_array_equal(warp_mask(m, np.zeros((120, 160), np.float32), pose(tx=1.0), K), m)
    assert not warp_mask(np.zeros_like(m), np.ones((120, 160), np.float32), pose(tx=1.0), K).any()
    with pytest.raises(ShapeError):
        warp_mask(m, np.ones((60, 80), np.float32), pose(), K)


def test_flow_moves_object_that_moves_itself():
    # The box moves right in the world while the camera stays: geometry alone cannot follow it.
    box2 = Patch(1.5, -0.15, 0.25, -0.2, 0.3, (255, 0, 0))
    rgb0, depth0, ids0 = render(pose(), [WALL, BOX])
    rgb1, _, ids1 = render(pose(), [WALL, box2])
    import cv2
    g0, g1 = (cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in (rgb0, rgb1))
    flow = mask_flow(g0, g1, ids0 == 1)
    geo_only = propagate_mask(Mask(0, ids0 == 1), depth0, np.eye(4), K, 1).dynamic
    with_flow = propagate_mask(Mask(0, ids0 == 1), depth0, np.eye(4), K, 1, flow=flow).dynamic
    recall = lambda m: (m & (ids1 == 1)).sum() / (ids1 == 1).sum()
    assert recall(with_flow) > recall(geo_only) + 0.05
    assert recall(with_flow) > 0.85


def test_flow_warp_constant_shift():
    m = np.zeros((50, 60), bool)
    m[10:20, 10:20] = True
    flow = np.zeros((50, 60, 2), np.float32)
    flow[..., 0] = 7
    flow[..., 1] = -3
    exp = np.zeros_like(m)
    exp[7:17, 17:27] = True
    np.testing.assert_array_equal(flow_warp_mask(m, flow), exp)


def test_splat_zbuffer_nearest_wins_and_bounds():
    from rgs_edge.perception.warp import splat_zbuffer
    u = np.array([1.2, 0.8, 1.0, 5.0, -3.0, 2.0])
    v = np.array([1.0, 1.1, 0.9, 0.0, 0.0, np.nan])
    z = np.array([3.0, 1.0, 2.0, 1.0, 1.0, 1.0])
    zb, win = splat_zbuffer(u, v, z, 4, 4)
    assert zb[1, 1] == 1.0 and win[1, 1] == 1  # three points on (1,1): the nearest
    assert (zb > 0).sum() == 1  # (5,0) and (-3,0) are outside, NaN dropped


def test_region_cut_by_the_image_edge_continues_beyond_it():
    """A box reaching past the left image edge, camera moving left (more of it comes into view):
    only with border continuation does the propagated mask cover the part that came into view."""
    long_box = Patch(1.5, -5.0, -0.2, -0.2, 0.3, (255, 0, 0))
    _, depth_prev, id_prev = render(pose(), [WALL, long_box])
    _, _, id_cur = render(pose(tx=-0.15), [WALL, long_box])
    assert id_prev[:, 0].any()  # cut by the left edge
    truth = id_cur == 1
    m = Mask(0, id_prev == 1)
    plain = propagate_mask(m, depth_prev, pose(tx=-0.15), K, 1, stride=1).dynamic
    cont = propagate_mask(m, depth_prev, pose(tx=-0.15), K, 1, stride=1, border_px=24).dynamic
    recall = lambda a: (a & truth).sum() / truth.sum()
    assert recall(plain) < 0.9 < recall(cont)
    assert mask_iou(cont, truth) > 0.9 and cont.shape == truth.shape
    # A region away from the edges is untouched by the option.
    _, depth_box, id_box = render(pose(), [WALL, BOX])
    inner = Mask(0, id_box == 1)
    a = propagate_mask(inner, depth_box, pose(tx=0.1), K, 1, stride=1).dynamic
    b = propagate_mask(inner, depth_box, pose(tx=0.1), K, 1, stride=1, border_px=24).dynamic
    assert a.any()
    np.testing.assert_array_equal(a, b)


def test_dense_projection_is_the_pointwise_one_with_nan_where_no_depth():
    from rgs_edge.perception.warp import backproject, project_depth_dense, transform_project

    rng = np.random.default_rng(11)
    depth = rng.uniform(0.5, 4.0, (48, 64)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.05, -0.1, 0.02]))[0]
    T[:3, 3] = [0.1, -0.05, 0.2]
    u, v, z = project_depth_dense(depth, T, K)
    ys, xs = np.nonzero(depth > 0)
    u0, v0, z0 = transform_project(backproject(depth, K, ys, xs), T, K)
    for got, want in ((u, u0), (v, v0), (z, z0)):
        assert got.shape == depth.shape
        np.testing.assert_allclose(got[ys, xs], want, rtol=1e-12, atol=1e-9)
        assert np.isnan(got[depth <= 0]).all()
