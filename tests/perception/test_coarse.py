"""Propagation on a coarse grid: never smaller than the moved mask, within a cell of the
full-resolution warp, each region's own motion as one shift."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgs_edge.core.geometry import invert_T
from rgs_edge.core.types import Mask
from rgs_edge.errors import ShapeError
from rgs_edge.perception.coarse import (RegionFlow, RegionShifts, downscale_gray, downscale_mask,
                                        grid_intrinsics, left_behind, nearest_depth, propagate_coarse,
                                        shift_regions, mask_depth, upscale_mask)
from rgs_edge.perception.masks import dilate, mask_iou
from rgs_edge.perception.propagation import propagate_mask
from tests.perception.scene import K, WALL, Patch, pose, render

BOX = Patch(1.5, -0.3, 0.1, -0.2, 0.3, (255, 0, 0))


def coarse_propagate(m, depth, T_prev_cur, s, **kw):
    h, w = m.shape
    return propagate_coarse(downscale_mask(m, s), mask_depth(depth, m, s), T_prev_cur,
                            grid_intrinsics(K, s), (h, w), s, 1, **kw).dynamic


@pytest.mark.parametrize("shape", [(120, 160), (121, 158)])
@pytest.mark.parametrize("s", [2, 4])
def test_down_and_up_never_lose_a_pixel_and_add_less_than_a_cell(shape, s):
    rng = np.random.default_rng(3)
    m = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 4) > 0.52
    back = upscale_mask(downscale_mask(m, s), s, *shape)
    assert back.shape == shape and not (m & ~back).any()
    assert not (back & ~dilate(m, 2 * s)).any()  # nothing farther than a cell's diagonal


def test_identity_motion_keeps_the_whole_mask():
    _, depth, ids = render(pose(), [WALL, BOX])
    m = ids == 1
    out = coarse_propagate(m, depth, np.eye(4), 4)
    assert not (m & ~out).any()
    assert out.sum() < 1.6 * m.sum()


@pytest.mark.parametrize("T_wc_cur", [pose(tx=0.15), pose(tz=0.3), pose(tz=-0.3), pose(rot=(0, 0.08, 0))])
@pytest.mark.parametrize("s", [2, 4])
def test_camera_motion_covers_what_the_full_resolution_warp_covers(T_wc_cur, s):
    """Edge cells move with the mask, not with the background their other pixels show, and a
    cell magnified by the motion (tz > 0: closer) still covers its footprint."""
    _, depth_prev, id_prev = render(pose(), [WALL, BOX])
    _, _, id_cur = render(T_wc_cur, [WALL, BOX])
    T_prev_cur = invert_T(pose()) @ T_wc_cur
    m = id_prev == 1
    full = propagate_mask(Mask(0, m), depth_prev, T_prev_cur, K, 1, stride=1).dynamic
    coarse = coarse_propagate(m, depth_prev, T_prev_cur, s)
    truth = id_cur == 1
    recall = lambda a: (a & truth).sum() / truth.sum()
    assert recall(coarse) >= recall(full) - 0.01
    assert not (coarse & ~dilate(full, 2 * s)).any()  # within a cell's diagonal of the full warp
    if s == 2:
        assert mask_iou(coarse, full) > 0.85


def _box_moved_by_itself(s: int = 2):
    """The box slides right, the camera stands still -> (depth0, box before, box after, its flow
    shifts measured on the grid of s)."""
    box2 = Patch(1.5, -0.15, 0.25, -0.2, 0.3, (255, 0, 0))
    rgb0, depth0, ids0 = render(pose(), [WALL, BOX])
    rgb1, _, ids1 = render(pose(), [WALL, box2])
    g0, g1 = (downscale_gray(cv2.cvtColor(x, cv2.COLOR_RGB2GRAY), s) for x in (rgb0, rgb1))
    # The default preset suits the 160x120 grid of a 640x480 frame; this one is 80x60.
    shifts = RegionFlow(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).shifts(g0, g1, downscale_mask(ids0 == 1, s))
    return depth0, ids0 == 1, ids1 == 1, shifts


def test_region_flow_follows_an_object_that_moves_itself():
    depth0, before, truth, shifts = _box_moved_by_itself()
    assert shifts.shift_cells.shape == (2, 2) and shifts.shift_cells[1, 0] > 2  # moved right
    geo = coarse_propagate(before, depth0, np.eye(4), 2)
    moved = coarse_propagate(before, depth0, np.eye(4), 2, shifts=shifts)
    recall = lambda a: (a & truth).sum() / truth.sum()
    # (a 160x120 image: the box is 20x25 cells and its texture near the grid's resolution)
    assert recall(moved) > recall(geo) + 0.05 and recall(moved) > 0.8


def test_shift_mode_moves_a_walking_region_by_its_flow_alone():
    # The object moved itself, the camera stood still: the union also keeps its old place (the
    # ground it left), the shift mode only where it went; a region the flow could not measure
    # still follows the camera's motion.
    depth0, before, truth, shifts = _box_moved_by_itself()
    s = 2
    union = coarse_propagate(before, depth0, np.eye(4), s, shifts=shifts)
    moved = coarse_propagate(before, depth0, np.eye(4), s, shifts=shifts, flow_mode="shift")
    left = before & ~truth
    recall = lambda a: (a & truth).sum() / truth.sum()
    assert recall(moved) > 0.8 and recall(union) >= recall(moved)
    assert (moved & left).sum() < 0.3 * (union & left).sum()
    unmeasured = RegionShifts(shifts.labels, shifts.shift_cells, np.zeros(len(shifts.shift_cells), bool))
    T = pose(tx=0.1)
    np.testing.assert_array_equal(coarse_propagate(before, depth0, T, s, shifts=unmeasured, flow_mode="shift"),
                                  coarse_propagate(before, depth0, T, s))


def test_each_region_moves_by_its_own_shift():
    lab = np.zeros((20, 30), np.int32)
    lab[2:5, 2:5] = 1
    lab[10:14, 20:24] = 2
    out = shift_regions(RegionShifts(lab, np.array([[0, 0], [3.2, 1.0], [-2.0, -9.0]])))
    exp = np.zeros((20, 30), bool)
    exp[3:6, 5:8] = True
    exp[1:5, 18:22] = True
    np.testing.assert_array_equal(out, exp)


def test_region_cut_by_the_image_edge_continues_beyond_it_on_the_grid():
    long_box = Patch(1.5, -5.0, -0.2, -0.2, 0.3, (255, 0, 0))
    _, depth_prev, id_prev = render(pose(), [WALL, long_box])
    _, _, id_cur = render(pose(tx=-0.15), [WALL, long_box])
    truth = id_cur == 1
    plain = coarse_propagate(id_prev == 1, depth_prev, pose(tx=-0.15), 2)
    cont = coarse_propagate(id_prev == 1, depth_prev, pose(tx=-0.15), 2, border_cells=12)
    recall = lambda a: (a & truth).sum() / truth.sum()
    assert recall(plain) < 0.9 < recall(cont)


def test_a_mask_not_on_the_grid_of_the_image_is_refused():
    with pytest.raises(ShapeError, match="grid"):
        propagate_coarse(np.zeros((30, 40), bool), np.zeros((30, 40), np.float32), np.eye(4),
                         grid_intrinsics(K, 4), (120, 161), 4, 0)


def test_region_flow_measures_a_textured_shift_on_the_grid():
    rng = np.random.default_rng(5)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (140, 190)).astype(np.uint8), (0, 0), 2.0)
    g0, g1 = tex[10:130, 10:170], tex[7:127, 4:164]  # content moves +6 cells right, +3 down
    m = np.zeros((120, 160), bool)
    m[30:90, 40:110] = True
    rs = RegionFlow().shifts(np.ascontiguousarray(g0), np.ascontiguousarray(g1), m)
    sh = rs.shift_cells[1]
    assert abs(sh[0] - 6) < 1.0 and abs(sh[1] - 3) < 1.0
    assert rs.measured_regions().tolist() == [False, True]


def test_region_flow_on_a_grid_too_small_for_dis_gives_no_shift():
    # An image a few cells across (a small camera or a tiny test stream): OpenCV's DIS refuses
    # inputs under 12 px, so the region keeps its place rather than failing the stage.
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (14, 20), dtype=np.uint8)
    mask = np.zeros((14, 20), bool)
    mask[4:9, 6:12] = True
    rs = RegionFlow(margin_cells=2).shifts(a, np.roll(a, 1, axis=1), mask)
    assert np.all(rs.shift_cells == 0) and not rs.measured_regions().any()  # left to the depth warp


def test_nearest_depth_is_the_nearest_valid_sample_of_each_cell():
    d = np.full((8, 12), 3.0, np.float32)
    d[1, 1] = 1.0  # a sample of cell (0, 0) (every 2nd pixel, from 1)
    d[0, 0] = 0.5  # not a sample
    d[4:8, 4:8] = 0  # cell (1, 1): no depth
    got = nearest_depth(d, 4)
    assert got.shape == (2, 3)
    np.testing.assert_array_equal(got, [[1.0, 3.0, 3.0], [3.0, 0.0, 3.0]])
    odd = nearest_depth(np.ones((7, 10), np.float32), 3)  # padded cells see their own pixels only
    assert odd.shape == (3, 4) and (odd == 1).all()


def test_a_sample_is_left_behind_only_where_everything_seen_is_farther():
    seen = np.array([[2.0, 1.0, 0.0]], np.float32)
    u, v = np.array([0.0, 1.0, 2.0, 0.2, 5.0]), np.zeros(5)
    z = np.array([1.0, 1.0, 1.0, 1.9, 1.0])
    # cell 0 shows 2 m behind a 1 m object (gone); cell 1 the object itself; cell 2 no depth;
    # 1.9 m vs 2 m is within 0.3 m; off the grid is undecidable
    np.testing.assert_array_equal(left_behind(u, v, z, seen, 0.3), [True, False, False, False, False])


def test_a_region_carried_by_the_camera_leaves_the_background_its_object_uncovered():
    """A box that moved on since the check's frame: carried by the camera alone its region lies
    where the box was; the cells that now see the wall 1.5 m behind go, the box's own stay."""
    box_then = Patch(1.5, -0.3, 0.1, -0.2, 0.3, (255, 0, 0))
    box_now = Patch(1.5, -0.1, 0.3, -0.2, 0.3, (255, 0, 0))
    _, depth_prev, id_prev = render(pose(), [WALL, box_then])
    T_wc_cur = pose(tx=0.02)
    _, depth_cur, id_cur = render(T_wc_cur, [WALL, box_now])
    T_prev_cur = invert_T(pose()) @ T_wc_cur
    m, now = id_prev == 1, id_cur == 1
    plain = coarse_propagate(m, depth_prev, T_prev_cur, 4)
    kept = coarse_propagate(m, depth_prev, T_prev_cur, 4, seen_s=nearest_depth(depth_cur, 4), behind_m=0.3)
    assert not (kept & ~plain).any()
    wall = lambda a: np.count_nonzero(a & ~now)
    assert wall(kept) < 0.25 * wall(plain), (wall(kept), wall(plain))
    assert np.count_nonzero(kept & now) >= 0.97 * np.count_nonzero(plain & now)  # the box's overlap stays

