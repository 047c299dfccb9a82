from __future__ import annotations

import numpy as np
import pytest

from rgs_edge.core.geometry import invert_T
from rgs_edge.perception.config import PerceptionConfig
from rgs_edge.perception.masks import mask_iou
from rgs_edge.perception.motion import combine_masks, depth_residual, motion_mask, regions
from tests.perception.scene import K, WALL, Patch, pose, render

PERSON = Patch(1.5, -0.5, -0.1, -0.3, 0.4, (255, 0, 0))
BOX_A = Patch(2.0, 0.2, 0.6, -0.1, 0.3, (0, 255, 0))
BOX_B = Patch(2.0, 0.45, 0.85, -0.1, 0.3, (0, 255, 0))  # the box pushed 25 cm to the right


def _pair(T_ref, T_cur, ref_patches, cur_patches):
    _, d_ref, _ = render(T_ref, ref_patches)
    _, d_cur, id_cur = render(T_cur, cur_patches)
    return d_ref, d_cur, id_cur, invert_T(T_ref) @ T_cur


@pytest.mark.parametrize("downscale", [1, 2])
def test_pushed_box_found_static_person_spared(downscale):
    T_ref, T_cur = pose(), pose(tx=0.08, rot=(0, 0.03, 0))
    d_ref, d_cur, id_cur, T_ref_cur = _pair(T_ref, T_cur, [WALL, PERSON, BOX_A], [WALL, PERSON, BOX_B])
    mov = motion_mask(d_cur, d_ref, T_ref_cur, K, thr_m=0.06, min_region_px=40, downscale=downscale)
    box_cur = id_cur == 2
    # The part of the box that moved onto wall pixels is flagged; overlap with its old place is not.
    newly = box_cur & ~(render(T_cur, [WALL, PERSON, BOX_A])[2] == 2)
    assert (mov & newly).sum() > 0.8 * newly.sum()
    assert not (mov & (id_cur == 1)).any()  # the person stood still: no motion there
    assert (mov & (id_cur == 0)).sum() < 0.01 * (id_cur == 0).sum()  # wall: static


def test_surface_growth_marks_whole_face_of_slow_box():
    # A wide box pushed 10 cm: the depth test sees a thin leading strip; its face carries the rest.
    T_ref, T_cur = pose(), pose(tx=0.03)
    wide = Patch(2.0, 0.05, 0.85, -0.3, 0.4, (0, 255, 0))
    slow = Patch(2.0, 0.15, 0.95, -0.3, 0.4, (0, 255, 0))
    d_ref, d_cur, id_cur, T = _pair(T_ref, T_cur, [WALL, PERSON, wide], [WALL, PERSON, slow])
    strip = motion_mask(d_cur, d_ref, T, K, 0.06, 20)
    grown = motion_mask(d_cur, d_ref, T, K, 0.06, 20, surface_fraction=PerceptionConfig().motion.surface_fraction)
    box = id_cur == 2
    assert 0 < (strip & box).sum() < 0.3 * box.sum()
    assert (grown & box).sum() > 0.7 * box.sum()  # ~2 px edge bands are lost on this 160x120 image
    assert not (grown & (id_cur != 2)).sum() > 0.05 * box.sum()  # wall and person stay static


def test_static_scene_with_camera_motion_has_no_motion():
    T_ref, T_cur = pose(), pose(tx=-0.1, ty=0.04, tz=0.1, rot=(0.02, -0.04, 0.01))
    d_ref, d_cur, _, T_ref_cur = _pair(T_ref, T_cur, [WALL, PERSON, BOX_A], [WALL, PERSON, BOX_A])
    assert not motion_mask(d_cur, d_ref, T_ref_cur, K, 0.06, 40).any()


def test_residual_sign_and_undecidable():
    d_ref, d_cur, id_cur, T = _pair(pose(), pose(), [WALL], [WALL, PERSON])
    r = depth_residual(d_cur, d_ref, T, K)
    assert np.nanmin(r[id_cur == 1]) > 1.4  # person appeared 1.5 m in front of the wall
    assert np.allclose(r[id_cur == 0], 0, atol=1e-4)
    # Disocclusion (person left): the wall behind is farther than what ref saw: not positive.
    r2 = depth_residual(d_ref, d_cur, T, K)
    assert np.nanmax(r2) < 1e-3
    d_cur2 = d_cur.copy()
    d_cur2[:10] = 0
    assert np.isnan(depth_residual(d_cur2, d_ref, T, K)[:10]).all()


def test_regions_drop_small():
    m = np.zeros((50, 50), bool)
    m[5:25, 5:25] = True  # 400 px
    m[40:43, 40:43] = True  # 9 px
    lab, n = regions(m, 50)
    assert n == 1 and lab[10, 10] == 1 and lab[41, 41] == 0


def test_combine_modes():
    cls = np.zeros((40, 40), bool)
    cls[2:12, 2:12] = True  # person A, moving
    cls[20:30, 2:12] = True  # person B, standing still
    mov = np.zeros_like(cls)
    mov[4:10, 4:10] = True  # A's motion
    mov[25:35, 25:35] = True  # a pushed box: no class
    a = np.zeros_like(cls)
    a[2:12, 2:12] = True
    np.testing.assert_array_equal(combine_masks(cls, mov, "class"), cls)
    np.testing.assert_array_equal(combine_masks(cls, mov, "motion"), mov)
    np.testing.assert_array_equal(combine_masks(cls, mov, "class_or_motion"), cls | mov)
    np.testing.assert_array_equal(combine_masks(cls, mov, "class_and_motion", 0.15), a)  # B spared
    assert not combine_masks(cls, mov, "class_and_motion", 0.5).any()  # 36 % moving < 50 %
    # Unknown motion never erases a detection; no detector yields the motion regions alone.
    np.testing.assert_array_equal(combine_masks(cls, None, "class_and_motion"), cls)
    np.testing.assert_array_equal(combine_masks(None, mov, "class_or_motion"), mov)
    with pytest.raises(ValueError):
        combine_masks(cls, mov, "nonsense")


def test_motion_iou_on_appearing_person():
    d_ref, d_cur, id_cur, T = _pair(pose(), pose(tx=0.05), [WALL], [WALL, PERSON])
    mov = motion_mask(d_cur, d_ref, T, K, 0.06, 40)
    assert mask_iou(mov, id_cur == 1) > 0.9

