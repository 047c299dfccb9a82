import numpy as np
import pytest

from rgs_edge.errors import ShapeError
from rgs_edge.perception.kept_regions import standing_out


def _scene():
    """A wall at 3 m with a box at 1.5 m in rows 40-80, columns 60-100 (160x120)."""
    depth = np.full((120, 160), 3.0, np.float32)
    depth[40:80, 60:100] = 1.5
    return depth


def test_a_region_on_an_object_in_front_stands_out_one_on_the_wall_does_not():
    depth = _scene()
    on_box = np.zeros((120, 160), bool)
    on_box[36:84, 56:104] = True  # the box and a margin, as a dilated mask
    on_wall = np.zeros_like(on_box)
    on_wall[5:30, 5:40] = True
    both = on_box | on_wall
    out = standing_out(both, depth, 0.1, 0.5)
    assert np.array_equal(out, on_box)  # kept whole, the wall part dropped whole
    assert not standing_out(on_wall, depth, 0.1, 0.5).any()


def test_a_region_cut_by_the_image_edge_stands_out_on_its_inner_side():
    depth = np.full((120, 160), 3.0, np.float32)
    depth[30:120, 120:] = 0.8  # a close torso at the right edge
    region = np.zeros((120, 160), bool)
    region[26:120, 114:] = True
    assert np.array_equal(standing_out(region, depth, 0.1, 0.5), region)


def test_no_depth_no_region_and_a_background_gap_behind_it_decide():
    depth = _scene()
    on_box = np.zeros((120, 160), bool)
    on_box[36:84, 56:104] = True
    assert not standing_out(on_box, np.zeros_like(depth), 0.1, 0.5).any()  # no depth at all
    holes = depth.copy()
    holes[:, :] = 0.0
    holes[40:80, 60:100] = 1.5  # the box has depth, its surroundings none: nothing to compare
    assert not standing_out(on_box, holes, 0.1, 0.5).any()
    # A person against the wall: less than jump_m * depth behind -> level, not standing out.
    close_wall = np.full((120, 160), 1.58, np.float32)
    close_wall[40:80, 60:100] = 1.5
    assert not standing_out(on_box, close_wall, 0.1, 0.5).any()
    assert not standing_out(np.zeros_like(on_box), depth, 0.1, 0.5).any()


def test_checks_shapes():
    with pytest.raises(ShapeError, match="standing_out"):
        standing_out(np.zeros((10, 10), bool), np.zeros((10, 11), np.float32), 0.1, 0.5)


def test_confident_parts_keeps_the_parts_holding_a_sure_detection():
    from rgs_edge.core.types import Detection
    from rgs_edge.perception.kept_regions import confident_parts

    mask = np.zeros((120, 160), bool)
    mask[10:50, 10:40] = True  # a person
    mask[70:100, 100:150] = True  # a table top
    dets = (Detection(0, "person", 0.9, (10.0, 10.0, 39.0, 49.0)), Detection(0, "person", 0.4, (100.0, 70.0, 149.0, 99.0)))
    sure = confident_parts(mask, dets, 0.7)
    assert sure[10:50, 10:40].all() and not sure[70:100, 100:150].any()
    assert not confident_parts(mask, dets, 0.95).any() and not confident_parts(mask, (), 0.0).any()
    # a dilated mask that joined both blobs: kept whole (the sure one is in it)
    joined = mask.copy()
    joined[40:80, 30:110] = True
    assert np.array_equal(confident_parts(joined, dets, 0.7), joined)
