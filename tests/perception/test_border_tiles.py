from __future__ import annotations

import cv2
import numpy as np
import pytest

from rgs_edge.core.types import Frame, Intrinsics
from rgs_edge.errors import ShapeError
from rgs_edge.perception.border_tiles import edge_probability, mosaic_input, side_tiles
from rgs_edge.perception.config import DetectConfig, PerceptionConfig, SelfieConfig
from rgs_edge.perception.selfie import SelfieSegmenter


def test_side_tiles_cover_both_side_bands_top_to_bottom_in_two_columns_apart():
    tiles = side_tiles(640, 480, 240, 256, 256, gap_px=32)
    assert [(t.side, t.x0, t.y0, t.size) for t in tiles] == [
        ("left", 0, 0, 240), ("left", 0, 240, 240), ("right", 400, 0, 240), ("right", 400, 240, 240)]
    slot = (256 - 32) // 2
    assert all(t.mw == t.mh == slot for t in tiles)
    assert [(t.mx, t.my) for t in tiles] == [(0, 0), (0, slot), (256 - slot, 0), (256 - slot, slot)]
    # A height that is no multiple of the tile: three tiles per side, the last flush with the bottom.
    tiles = side_tiles(640, 500, 240, 256, 256)
    ys = [t.y0 for t in tiles if t.side == "left"]
    assert ys[0] == 0 and ys[-1] + 240 == 500 and len(ys) == 3
    with pytest.raises(ShapeError, match="tile_px"):
        side_tiles(640, 480, 8, 256, 256)
    with pytest.raises(ShapeError, match="too small"):
        side_tiles(20, 480, 240, 256, 256)


def test_mosaic_input_puts_each_crop_in_its_slot_and_leaves_the_rest_black():
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[:240, :240] = (255, 0, 0)  # left top
    rgb[240:, 400:] = (0, 0, 255)  # right bottom
    rgb[:, 240:400] = 255  # the middle, in no tile
    tiles = side_tiles(640, 480, 240, 256, 256, gap_px=32)
    x = mosaic_input(rgb, tiles, 256, 256)
    assert x.shape == (1, 256, 256, 3) and x.dtype == np.float32
    img = x[0]
    lt, rb = tiles[0], tiles[3]
    assert np.allclose(img[lt.my + 5:lt.my + lt.mh - 5, lt.mx + 5:lt.mx + lt.mw - 5], (1, 0, 0))
    assert np.allclose(img[rb.my + 5:rb.my + rb.mh - 5, rb.mx + 5:rb.mx + rb.mw - 5], (0, 0, 1))
    assert not img[:, lt.mw:rb.mx].any()  # the gap between the columns
    assert not img[2 * lt.mh:].any()  # below the tiles


def _grid(tiles, prob_tile_by_index, step=2):
    """A mosaic output whose slots hold the given tile probabilities (tile px arrays)."""
    out = np.zeros((256, 256), np.float32)
    for i, p in prob_tile_by_index.items():
        t = tiles[i]
        out[t.my:t.my + t.mh, t.mx:t.mx + t.mw] = cv2.resize(p, (t.mw, t.mh), interpolation=cv2.INTER_NEAREST)
    return out


def test_edge_probability_keeps_blobs_touching_the_side_edge_that_the_full_view_missed():
    tiles = side_tiles(640, 480, 240, 256, 256, gap_px=32)
    left_top = np.zeros((240, 240), np.float32)
    left_top[40:200, 0:60] = 0.9  # a person cut by the left edge
    left_top[40:120, 120:200] = 0.95  # a blob inside the frame: the full view's to judge
    right_bottom = np.zeros((240, 240), np.float32)
    right_bottom[20:220, 150:240] = 0.8  # cut by the right edge ...
    prob = _grid(tiles, {0: left_top, 3: right_bottom})
    found = np.zeros((240, 320), bool)  # the full view's blobs on the post grid (step 2)
    out = edge_probability(prob, tiles, found, 2, 0.2, 0.3)
    assert out.shape == (240, 320) and out.dtype == np.float32
    assert out[22:98, 0:28].min() > 0.8  # the left person, at its probability
    assert not out[20:60, 60:100].any()  # the inner blob is not the tiles' to add
    assert out[132:228, 277:320].min() > 0.7  # the right person
    assert not out[:, 40:270].any()
    # ... not when the full view found the right person already (it outlines it, the tile's
    # blob over it would run on into the furniture beside)
    found[120:240, 280:320] = True
    out2 = edge_probability(prob, tiles, found, 2, 0.2, 0.3)
    assert not out2[120:, 200:].any() and out2[22:98, 0:28].min() > 0.8


def _fake_segmenter(cfg: PerceptionConfig, respond):
    """The CPU segmenter (its committed model's 256x256 input) with the model's answer replaced
    by `respond(x (1,256,256,3)) -> (256,256)` (NHWC in 0..1 in, person probability out)."""
    seg = SelfieSegmenter(cfg)
    assert (seg.in_w, seg.in_h) == (256, 256)
    seg._infer = lambda x: respond(x).astype(np.float32)
    return seg


def test_segmenter_adds_the_person_cut_by_the_edge_that_only_the_tiles_score():
    # The "model" scores red as a person only where it spans 22 input px or more: at the full
    # view's 0.4x a 50 px sliver at the edge is 20 input px wide and scores 0; in a tile (0.47x
    # in the mosaic's slot) 23 px, and it passes.
    def respond(x):
        red = (x[0, :, :, 0] > 0.9) & (x[0, :, :, 1] < 0.1)
        n, lab, st, _ = cv2.connectedComponentsWithStats(red.view(np.uint8), connectivity=8)
        big = np.zeros(n, bool)
        big[1:] = st[1:, cv2.CC_STAT_WIDTH] >= 22
        return big[lab].astype(np.float32)

    rgb = np.full((480, 640, 3), 128, np.uint8)
    rgb[100:400, 0:50] = (255, 0, 0)  # a sliver of a person at the left edge
    frame = Frame(0, 0.0, 0, rgb, np.full((480, 640), 2.0, np.float32), Intrinsics(525, 525, 320, 240, 640, 480))
    base = DetectConfig(dilate_px=0, selfie=SelfieConfig(min_area_px=0))
    plain = _fake_segmenter(PerceptionConfig(detector="selfie", detect=base), respond).detect(frame)
    assert not plain.dynamic.any()
    tiled_cfg = DetectConfig(dilate_px=0, selfie=SelfieConfig(min_area_px=0, border_tile_px=240))
    seg = _fake_segmenter(PerceptionConfig(detector="selfie", detect=tiled_cfg), respond)
    m = seg.detect(frame)
    sliver = np.zeros((480, 640), bool)
    sliver[100:400, 0:50] = True
    assert (m.dynamic & sliver).sum() > 0.9 * sliver.sum() and not m.dynamic[:, 60:].any()
    assert len(m.detections) == 1 and m.detections[0].box_xyxy[0] == 0
    assert "border" in seg.last_ms
    # border_every 2: the tiles look on every second detection only
    every2 = DetectConfig(dilate_px=0, selfie=SelfieConfig(min_area_px=0, border_tile_px=240, border_every=2))
    seg2 = _fake_segmenter(PerceptionConfig(detector="selfie", detect=every2), respond)
    assert [seg2.detect(frame).dynamic.any() for _ in range(4)] == [True, False, True, False]


def test_border_tile_config_is_checked():
    from rgs_edge.errors import ConfigError

    with pytest.raises(ConfigError, match="border_tile_px"):
        SelfieConfig(border_tile_px=8).validate()
    SelfieConfig(border_tile_px=0).validate()
    SelfieConfig(border_tile_px=240).validate()
