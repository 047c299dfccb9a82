"""Pure mask helpers: the flush-blob veto (pictures are not people)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgs_edge.errors import ShapeError
from rgs_edge.perception.masks import (components, dilate, drop_flush_blobs, outline_step_fraction,
                                      trim_behind)


def _room(h=120, w=160):
    """A wall 3 m away with a person-shaped block 1.8 m away and a poster on the wall."""
    depth = np.full((h, w), 3.0, np.float32)
    person = np.zeros((h, w), bool)
    person[30:100, 20:50] = True
    depth[person] = 1.8
    poster = np.zeros((h, w), bool)
    poster[30:70, 90:130] = True  # same depth as the wall: flush
    return depth, person, poster


def test_outline_of_a_body_steps_and_of_a_picture_does_not():
    depth, person, poster = _room()
    lab, n_ring, n_step, n_level = outline_step_fraction(person | poster, depth, 0.1)
    p, q = lab[60, 30], lab[50, 100]
    assert p != q and n_ring[p] > 20 and n_ring[q] > 20
    assert n_step[p] / n_ring[p] > 0.9
    assert n_step[q] == 0 and n_level[q] == n_ring[q] and n_level[p] < 0.1 * n_ring[p]


def test_drop_flush_blobs_keeps_the_person_and_drops_the_poster():
    depth, person, poster = _room()
    # a segmenter mask a few px wider than the body still sees the step within the ring
    wide = np.zeros_like(person)
    wide[27:103, 17:53] = True
    kept, dropped = drop_flush_blobs(wide | poster, depth, 0.1, 0.15)
    assert kept[person].all() and not (kept & poster).any()
    # (the strips of wall the wide mask holds beside the body are flush too: they may go)
    assert np.count_nonzero(kept & ~wide) == 0
    assert drop_flush_blobs(wide | poster, depth, 0.1, 0.0)[1] == 0  # 0 = off
    # a blob whose outline has no depth around it (sensor holes) is kept: nothing says it is flat
    holes = depth.copy()
    holes[15:85, 75:145] = 0
    holes[poster] = 3.0
    kept, dropped = drop_flush_blobs(poster, holes, 0.1, 0.15)
    assert dropped == 0 and (kept == poster).all()


def test_a_poster_behind_a_person_comes_apart_from_them_and_goes():
    depth, person, poster = _room()
    poster2 = np.zeros_like(person)
    poster2[40:80, 45:90] = True  # on the wall behind the person, one blob with them
    depth2 = depth.copy()
    depth2[person] = 1.8
    blob = person | poster2
    kept, dropped = drop_flush_blobs(blob, depth2, 0.1, 0.15, step=2)
    assert dropped == 1 and kept[person].all()
    # all but the band of 2 grid samples kept beside the body
    assert np.count_nonzero(kept & poster2 & ~person) <= 0.15 * np.count_nonzero(poster2 & ~person)


def test_a_body_part_behind_a_nearer_part_is_kept():
    depth = np.full((120, 160), 3.0, np.float32)
    torso = np.zeros((120, 160), bool)
    torso[30:100, 40:100] = True
    depth[torso] = 2.0
    depth[25:105, 30:45] = depth[25:105, 95:110] = 1.6  # arms in front on both sides
    depth[25:35, 30:110] = depth[95:105, 30:110] = 1.6  # and above and below: the torso has no outline to the room
    body = np.zeros_like(torso)
    body[25:105, 30:110] = True
    kept, dropped = drop_flush_blobs(body, depth, 0.1, 0.15, step=2)
    assert dropped == 0 and (kept == body).all()


def test_the_step_scales_with_depth_like_the_motion_check():
    depth, person, _ = _room()
    far = depth * 4.0  # 7.2 m in front of 12 m: 4.8 m step, more than 0.1 * 7.2
    _, n_ring, n_step, _ = outline_step_fraction(person, far, 0.1)
    assert n_step[1] / n_ring[1] > 0.9
    _, n_ring, n_step, _ = outline_step_fraction(person, far, 1.0)  # 1 m * 7.2 > the step on the ring
    assert n_step[1] == 0


def test_outline_checks_shapes():
    depth, person, _ = _room()
    with pytest.raises(ShapeError):
        outline_step_fraction(person, depth[:, :50], 0.1)


def test_regions_not_covered_keeps_only_what_the_fresh_mask_missed():
    from rgs_edge.perception.masks import regions_not_covered

    carried = np.zeros((50, 60), bool)
    carried[5:15, 5:15] = True  # found again: 100 % inside fresh
    carried[20:30, 20:30] = True  # 20 % inside fresh
    carried[35:45, 40:50] = True  # missed entirely
    fresh = np.zeros_like(carried)
    fresh[5:15, 5:15] = True
    fresh[20:22, 20:30] = True
    got = regions_not_covered(carried, fresh, 0.3)
    assert got[25, 25] and got[40, 45] and not got[10, 10]
    assert np.count_nonzero(got) == 200
    assert (regions_not_covered(carried, fresh, 1.0) == carried).all()


def test_a_missed_person_touching_one_found_again_joins_with_apart_px():
    from rgs_edge.perception.masks import regions_not_covered

    # two people whose carried (dilated) masks touch: one region; the fresh mask finds the
    # right one (shifted 4 px) and misses the left one
    carried = np.zeros((120, 200), bool)
    carried[20:110, 20:70] = True   # missed: 4500 px
    carried[20:110, 70:130] = True  # found again: 5400 px
    fresh = np.zeros_like(carried)
    fresh[20:110, 74:134] = True
    assert not regions_not_covered(carried, fresh, 0.3).any()  # 49 % of the region covered
    got = regions_not_covered(carried, fresh, 0.3, apart_px=8)
    assert got[20:110, 20:60].all() and not got[:, 70:].any()  # the part farther than 8 px
    # a copy of one person shifted by less than apart_px leaves nothing beside them; shifted
    # farther, a band too narrow to be a missed person
    one = np.zeros_like(carried)
    one[20:110, 70:130] = True
    assert not regions_not_covered(one, fresh, 0.3, apart_px=8).any()
    far = np.zeros_like(carried)
    far[20:110, 88:148] = True
    assert not regions_not_covered(one, far, 0.3, apart_px=8).any()  # a 10 px band: 17 %


def test_a_person_cut_by_the_image_edge_and_covered_in_part_is_kept_with_keep_border():
    # A body entering through the left edge, 1.8 m in front of the wall; the segmenter covers
    # only its inner part, so the ring around its mask lies on the body itself (level).
    depth = np.full((120, 160), 3.0, np.float32)
    depth[20:120, 0:60] = 1.8
    seen = np.zeros((120, 160), bool)
    seen[40:120, 0:35] = True
    _, dropped = drop_flush_blobs(seen, depth, 0.1, 0.15, step=2)
    assert dropped == 1  # without the rule: flush, taken for a picture
    kept, dropped = drop_flush_blobs(seen, depth, 0.1, 0.15, step=2, keep_border=True)
    assert dropped == 0 and (kept == seen).all()
    # a poster away from the edge still goes with the rule on
    _, _, poster = _room()
    kept, dropped = drop_flush_blobs(seen | poster, depth, 0.1, 0.15, step=2, keep_border=True)
    assert dropped == 1 and kept[seen].all() and not (kept & poster).any()


def test_a_splinter_of_a_few_samples_gets_no_ring_and_is_never_dropped():
    depth, person, poster = _room()
    splinter = np.zeros_like(person)
    splinter[10:12, 140] = True  # 2 px on the wall, flush: a ring would call it a picture
    lab, n_ring, _, _ = outline_step_fraction(person | splinter, depth, 0.1, min_part_px=4)
    assert n_ring[lab[10, 140]] == 0 and n_ring[lab[60, 30]] > 20
    lab, n_ring, _, _ = outline_step_fraction(person | splinter, depth, 0.1, min_part_px=1)
    assert n_ring[lab[10, 140]] > 0  # the cut-off is what spares it
    kept, dropped = drop_flush_blobs(person | splinter, depth, 0.1, 0.15, step=1)
    assert dropped == 0 and kept[10, 140]


def test_components_are_opencvs_default_labelling():
    rng = np.random.default_rng(5)
    m = cv2.dilate((rng.random((120, 160)) > 0.995).astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    n, lab, stats = components(m)
    n0, lab0, stats0, _ = cv2.connectedComponentsWithStats(m.view(np.uint8), connectivity=8)
    assert n == n0 > 5
    np.testing.assert_array_equal(lab, lab0)
    np.testing.assert_array_equal(stats, stats0)



def _person_before_wall(wall_m: float) -> tuple[np.ndarray, np.ndarray]:
    """A 40x30 px body at 1 m in a 120x160 frame, the rest at wall_m; its mask dilated by 10 px."""
    depth = np.full((120, 160), wall_m, np.float32)
    body = np.zeros((120, 160), bool)
    body[40:80, 60:90] = True
    depth[body] = 1.0
    return body, depth


def test_trim_drops_the_background_past_the_outline_and_keeps_an_inner_ring():
    body, depth = _person_before_wall(3.0)
    out = trim_behind(dilate(body, 10), depth, 20, 4, 0.15, step=1)
    assert np.array_equal(out, dilate(body, 4))  # the wall 2 m behind goes, the 4 px ring stays
    # The body's unmasked fringe (level with it) stays to the full 10 px.
    depth[40:80, 90:100] = 1.02
    out = trim_behind(dilate(body, 10), depth, 20, 4, 0.15, step=1)
    assert out[60, 99] and not out[60, 101] and out[60, 56] and not out[60, 55]


def test_trim_keeps_level_surfaces_pixels_without_depth_and_the_cut_side_at_the_image_edge():
    body, depth = _person_before_wall(1.1)  # within 0.15 m: level, not behind
    assert np.array_equal(trim_behind(dilate(body, 10), depth, 20, 4, 0.15, step=1), dilate(body, 10))
    body, depth = _person_before_wall(3.0)
    depth[:, 95:] = 0.0  # no depth right of the body
    out = trim_behind(dilate(body, 10), depth, 20, 4, 0.15, step=1)
    assert out[60, 99] and not out[60, 52]
    # A body cut by the left image edge: the columns at the edge have no outline there.
    body, depth = _person_before_wall(3.0)
    body[0:120, 0:90] = True  # top to bottom: no outline but on the right
    depth[body] = 1.0
    depth[:, 0:10] = 3.0  # far, within 10 px of the left image edge: no outline there
    out = trim_behind(body, depth, 20, 4, 0.15, step=1)
    assert out[:, 0:10].all()


def test_a_farther_body_inside_the_mask_is_not_trimmed():
    body, depth = _person_before_wall(4.0)
    depth[40:80, 60:75] = 0.8  # an arm in front of the torso, inside the mask
    mask = dilate(body, 2)
    out = trim_behind(mask, depth, 6, 1, 0.15, step=1)
    assert out[45:75, 66:84].all()  # the torso beside the arm, away from the outline


def test_trim_on_a_grid_and_off():
    body, depth = _person_before_wall(3.0)
    mask = dilate(body, 10)
    out = trim_behind(mask, depth, 20, 4, 0.15, step=2)
    assert not (out & ~mask).any() and out[body].all() and not out[60, 52]
    assert np.array_equal(trim_behind(mask, depth, 20, 4, 0.0), mask)
    with pytest.raises(ShapeError, match="trim depth_m"):
        trim_behind(mask, depth[:-1], 20, 4, 0.15)
