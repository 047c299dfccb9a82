"""A second look at the side edges for the selfie segmenter (pure functions).

The segmenter's 256 px input holds a 640 px frame at 0.4x, and the model, trained on people
who fill the view, scores a person cut by the side edge exactly 0 until ~60 frame px of the
body are in view; magnified, it finds them. The frame's two side bands, cut into square tiles,
go through the model once more as one mosaic input: the left tiles top to bottom in its left
column, the right ones in its right column, the columns apart (side by side, a person filling
a right tile ran on into the left tile beside it in the model's output). Of each tile only the
blobs over the threshold that touch the frame's side edge, and that the full view's blobs do
not already cover, join the frame's person probability: inside the frame the full view
decides, the tiles alone also fire on textured furniture, and over a person the full view
found a tile's blob runs on into what stands beside them. Everything the frame's probability
goes through afterwards (flush check, surface snap, small-blob filter, dilation) applies to
the tiles' blobs alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.errors import ShapeError
from rgs_edge.perception.masks import components


@dataclass(frozen=True, slots=True)
class Tile:
    """A square crop of the frame (x0, y0, size px) and its slot in the model input (mx, my,
    mw, mh px); side: the frame edge it touches."""

    x0: int
    y0: int
    size: int
    mx: int
    my: int
    mw: int
    mh: int
    side: Literal["left", "right"]


def side_tiles(frame_w: int, frame_h: int, tile_px: int, in_w: int, in_h: int, gap_px: int = 0) -> tuple[Tile, ...]:
    """The tiles of both side bands: per side ceil(frame_h / tile_px) squares of tile_px
    (at most the frame's height and half its width), spread evenly from the top to the bottom
    edge; in the model input the left ones fill the left column top to bottom, the right ones
    the right column, gap_px model px apart (square slots, as large as fit)."""
    if tile_px < 16:
        raise ShapeError(f"border tiles: tile_px must be >= 16 frame px, got {tile_px}")
    size = min(tile_px, frame_h, frame_w // 2)
    if size < 16:
        raise ShapeError(f"border tiles: a {frame_w}x{frame_h} frame is too small for side tiles "
                         f"(perception.detect.selfie.border_tile_px 0 turns them off)")
    n = -(-frame_h // size)
    ys = np.linspace(0, frame_h - size, n).round().astype(int) if n > 1 else np.zeros(1, int)
    slot = min((in_w - gap_px) // 2, in_h // n)
    if slot < 8:
        raise ShapeError(f"border tiles: a {in_w}x{in_h} model input holds no {n}x2 tiles {gap_px} px apart")
    tiles = []
    for side, x0, mx in (("left", 0, 0), ("right", frame_w - size, in_w - slot)):
        for row, y0 in enumerate(ys):
            tiles.append(Tile(int(x0), int(y0), size, mx, row * slot, slot, slot, side))
    return tuple(tiles)


def mosaic_input(rgb: np.ndarray, tiles: tuple[Tile, ...], in_w: int, in_h: int) -> np.ndarray:
    """rgb (H,W,3) uint8 -> (1,in_h,in_w,3) float32 in 0..1: each tile's crop resized into its
    slot (bilinear: a cheap filter for a 2x reduction), the rest 0 (the letterbox's padding value)."""
    check_array("border tiles rgb", rgb, (None, None, 3), np.uint8)
    img = np.zeros((in_h, in_w, 3), np.uint8)
    for t in tiles:
        crop = rgb[t.y0:t.y0 + t.size, t.x0:t.x0 + t.size]
        img[t.my:t.my + t.mh, t.mx:t.mx + t.mw] = cv2.resize(crop, (t.mw, t.mh), interpolation=cv2.INTER_LINEAR)
    return (img.astype(np.float32) * (1.0 / 255.0))[None]


def edge_probability(prob_in: np.ndarray, tiles: tuple[Tile, ...], found: np.ndarray, step: int,
                     threshold: float, max_overlap: float) -> np.ndarray:
    """The mosaic's person probability prob_in (in_h,in_w) -> (grid_h, grid_w) float32 on the
    grid of every step-th frame pixel (the shape of `found`): each tile's probability where its
    blob over `threshold` (8-connected) touches the frame's side edge and lies in `found`
    (grid_h, grid_w) bool, the full view's blobs, for at most max_overlap of its area; 0
    elsewhere (overlapping tiles: the maximum). A person the full view found is its to outline:
    a tile's blob over it runs on into the furniture beside it."""
    check_array("border tiles prob", prob_in, (None, None))
    check_array("border tiles found", found, (None, None), np.bool_)
    grid_h, grid_w = found.shape
    out = np.zeros((grid_h, grid_w), np.float32)
    for t in tiles:
        gx0, gy0 = t.x0 // step, t.y0 // step
        gx1, gy1 = min(grid_w, -(-(t.x0 + t.size) // step)), min(grid_h, -(-(t.y0 + t.size) // step))
        if gx1 <= gx0 or gy1 <= gy0:
            continue
        p = cv2.resize(np.ascontiguousarray(prob_in[t.my:t.my + t.mh, t.mx:t.mx + t.mw], np.float32),
                       (gx1 - gx0, gy1 - gy0), interpolation=cv2.INTER_LINEAR)
        above = p > threshold
        col = 0 if t.side == "left" else p.shape[1] - 1
        if not above[:, col].any():
            continue
        n, lab, stats = components(above)
        keep = np.zeros(n, bool)
        keep[lab[:, col]] = True
        keep[0] = False
        covered = np.bincount(lab.ravel(), weights=found[gy0:gy1, gx0:gx1].ravel(), minlength=n)
        keep &= covered <= max_overlap * stats[:, cv2.CC_STAT_AREA]
        if not keep.any():
            continue
        kept = np.where(keep[lab], p, np.float32(0))
        np.maximum(out[gy0:gy1, gx0:gx1], kept, out=out[gy0:gy1, gx0:gx1])
    return out
