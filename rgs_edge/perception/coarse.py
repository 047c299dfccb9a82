"""Mask propagation on a coarse grid: the propagation of perception/propagation.py at 1/s
resolution, with the mask's own motion as one image shift per connected region.

Why: the mask is dilated and grown anyway, so its edges need no full-resolution precision, while
every full-resolution step (back-projecting each mask pixel, dense optical flow of the mask's
box, splatting, morphology) costs in proportion to the pixel count. On a grid of s x s cells the
same work costs ~1/s^2.

Grid: cell (i, j) covers full-resolution pixels rows i*s..i*s+s-1, columns j*s..j*s+s-1. A mask
goes down by "any" (a cell is set when any of its pixels is), so coming back up (each cell to
its s x s pixels) never loses a pixel of a mask that did not move; depth goes down as the mean
depth of the mask's own pixels in each cell (never the background's: a cell on the mask's edge
must move with the mask). Pure functions;
the stateful shell is perception/cadence.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair
from rgs_edge.core.types import Mask
from rgs_edge.errors import ShapeError
from rgs_edge.perception.dis_flow import MIN_SIDE_PX, dis_calc
from rgs_edge.perception.masks import dilate
from rgs_edge.perception.propagation import extend_beyond_border, fill_mask_depth, touches_border
from rgs_edge.perception.warp import splat_occupancy, transform_project
from rgs_edge.core.geometry import invert_T

# Where in its cell each of a cell's four warped samples sits (cell units): a cell magnified by
# the motion (the camera closer) still covers its whole footprint, not only its centre.
_SUBCELL = ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25))


def grid_shape(h: int, w: int, s: int) -> tuple[int, int]:
    return -(-h // s), -(-w // s)


def downscale_mask(dynamic: np.ndarray, s: int) -> np.ndarray:
    """(H,W) bool -> (ceil(H/s), ceil(W/s)) bool, a cell set when any of its pixels is."""
    check_array("downscale_mask dynamic", dynamic, (None, None), np.bool_)
    if s == 1:
        return dynamic.copy()
    h, w = dynamic.shape
    hs, ws = grid_shape(h, w, s)
    m = dynamic.view(np.uint8) * np.uint8(255)  # one pixel of 255 in 16x16 still averages to 1
    if (hs * s, ws * s) != (h, w):
        m = cv2.copyMakeBorder(m, 0, hs * s - h, 0, ws * s - w, cv2.BORDER_CONSTANT, value=0)
    # INTER_AREA at an integer factor averages each cell exactly: > 0 is "any".
    return cv2.resize(m, (ws, hs), interpolation=cv2.INTER_AREA) > 0


def upscale_mask(coarse: np.ndarray, s: int, h: int, w: int) -> np.ndarray:
    """(Hs,Ws) bool -> (H,W) bool, every cell to its s x s pixels."""
    if s == 1:
        return coarse.copy()
    hs, ws = coarse.shape
    up = cv2.resize(coarse.view(np.uint8), (ws * s, hs * s), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(up[:h, :w]).view(bool)


def _cell_samples(s: int) -> tuple[int, int]:
    """(step, c): a cell's depth is read on every step-th pixel (every 2nd for even s: four
    samples per 4x4 cell), c x c samples per cell."""
    step = 2 if s % 2 == 0 else 1
    return step, s // step


def _pad_to_cells(a: np.ndarray, hs: int, ws: int, c: int, value: float) -> np.ndarray:
    """Samples (h,w) padded with `value` at the bottom and right to whole cells (hs*c, ws*c)."""
    if a.shape == (hs * c, ws * c):
        return a
    return cv2.copyMakeBorder(a, 0, hs * c - a.shape[0], 0, ws * c - a.shape[1], cv2.BORDER_CONSTANT, value=value)


def mask_depth(depth_m: np.ndarray, dynamic: np.ndarray, s: int) -> np.ndarray:
    """(H,W) float32 depth and (H,W) bool mask -> (ceil(H/s), ceil(W/s)) float32: the mean valid
    depth of the mask's own pixels in each cell (for even s, of every 2nd pixel both ways: four
    samples per 4x4 cell), 0 where the cell has none. A cell on the mask's edge also holds
    background pixels; their depth would move it with the background."""
    check_array("mask_depth depth_m", depth_m, (None, None), np.float32)
    check_image_pair("mask_depth depth/mask", depth_m, dynamic)
    if s == 1:
        return np.where(dynamic, depth_m, 0).astype(np.float32)
    h, w = depth_m.shape
    hs, ws = grid_shape(h, w, s)
    step, c = _cell_samples(s)
    d, m = depth_m[step // 2::step, step // 2::step], dynamic[step // 2::step, step // 2::step]
    wgt = (m & (d > 0)).astype(np.float32)
    num = np.where(wgt > 0, d, 0).astype(np.float32)
    wgt, num = _pad_to_cells(wgt, hs, ws, c, 0.0), _pad_to_cells(num, hs, ws, c, 0.0)
    num = cv2.resize(num, (ws, hs), interpolation=cv2.INTER_AREA)
    den = cv2.resize(wgt, (ws, hs), interpolation=cv2.INTER_AREA)
    out = np.zeros((hs, ws), np.float32)
    np.divide(num, den, out=out, where=den > 1e-6)
    return out


def nearest_depth(depth_m: np.ndarray, s: int) -> np.ndarray:
    """(H,W) float32 depth -> (ceil(H/s), ceil(W/s)) float32: the nearest valid depth in each
    cell (on mask_depth's samples), 0 where the cell has none."""
    check_array("nearest_depth depth_m", depth_m, (None, None), np.float32)
    if s == 1:
        return np.array(depth_m, np.float32, copy=True)
    h, w = depth_m.shape
    hs, ws = grid_shape(h, w, s)
    step, c = _cell_samples(s)
    d = depth_m[step // 2::step, step // 2::step]
    far = _pad_to_cells(np.where(d > 0, d, np.float32(np.inf)).astype(np.float32, copy=False), hs, ws, c,
                        float(np.inf))
    # min over each cell's c x c samples: a min filter anchored at the cell's first sample, read
    # at every c-th (10x cheaper than a min over a reshaped view)
    near = np.ascontiguousarray(cv2.erode(far, np.ones((c, c), np.uint8), anchor=(0, 0))[::c, ::c])
    near[np.isinf(near)] = 0
    return near


def left_behind(u: np.ndarray, v: np.ndarray, z: np.ndarray, seen_s: np.ndarray, behind_m: float) -> np.ndarray:
    """(N,) bool: the carried samples (u, v (N,) grid cells, z (N,) m, their depth where they
    were carried) whose cell shows nothing nearer than z + behind_m * max(1, z / 1 m) in the
    frame they were carried to (seen_s (Hs,Ws): its nearest_depth, 0 = no depth): the object
    moved on and the background it hid is in view. Samples outside the grid, or on a cell
    without depth, are never left behind (undecidable)."""
    h, w = seen_s.shape
    ui, vi = np.rint(u), np.rint(v)
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(ui) & np.isfinite(vi) & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    seen = np.zeros(u.shape, np.float64)
    seen[inside] = seen_s[vi[inside].astype(np.int64), ui[inside].astype(np.int64)]
    return inside & (seen > 0) & (seen > z + behind_m * np.maximum(1.0, z))


def grid_intrinsics(K: np.ndarray, s: int) -> np.ndarray:
    """K (3,3) of the full image -> K of the grid (cell j's centre is full pixel j*s + (s-1)/2)."""
    check_array("K", K, (3, 3))
    Ks = np.array(K, np.float64, copy=True)
    Ks[0, 0] /= s
    Ks[1, 1] /= s
    Ks[0, 2] = (K[0, 2] - (s - 1) / 2) / s
    Ks[1, 2] = (K[1, 2] - (s - 1) / 2) / s
    return Ks


def downscale_gray(gray: np.ndarray, s: int) -> np.ndarray:
    """(H,W) uint8 -> the grid's grey image, area-averaged (flow wants smooth images)."""
    check_array("downscale_gray gray", gray, (None, None), np.uint8)
    if s == 1:
        return np.ascontiguousarray(gray)
    h, w = gray.shape
    hs, ws = grid_shape(h, w, s)
    return cv2.resize(gray, (ws, hs), interpolation=cv2.INTER_AREA)


@dataclass(frozen=True, slots=True)
class RegionShifts:
    """The image motion of each connected region of a coarse mask, prev -> cur.

    labels (Hs,Ws) int32 (0 = outside the mask, 1..n regions); shift_cells (n+1, 2) float64
    (dx, dy) in grid cells, row 0 unused; measured (n+1,) bool: the flow gave the region's shift
    (False: the box was too small for the flow, the shift is 0). None = every region measured."""

    labels: np.ndarray
    shift_cells: np.ndarray
    measured: np.ndarray | None = None

    def measured_regions(self) -> np.ndarray:
        """(n+1,) bool, row 0 False."""
        m = np.ones(self.shift_cells.shape[0], bool) if self.measured is None else self.measured.copy()
        m[0] = False
        return m


class RegionFlow:
    """Median optical flow of each mask region, on the grid, inside the mask's box + margin.

    DIS flow (OpenCV) of the box only; the median over each region is robust to the textureless
    interior where per-pixel flow is unreliable. Each call creates its own DIS object (~0.06 ms):
    one reused across calls carries state from the previous box into the next (its flow then
    depends on the calls before) and took longer on boxes whose size changes from call to call.
    The flow runs on the grid box itself, not a half-size copy: DIS's fast preset takes longer on
    the smaller image (80x60: ~1.5 ms, 160x120: ~0.4 ms), and a median shift gains nothing."""

    def __init__(self, preset: int = cv2.DISOPTICAL_FLOW_PRESET_FAST, margin_cells: int = 8):
        self.preset = preset
        self.margin_cells = int(margin_cells)

    def shifts(self, gray_prev: np.ndarray, gray_cur: np.ndarray, coarse_prev: np.ndarray) -> RegionShifts:
        """gray_prev, gray_cur (Hs,Ws) uint8 grid images, coarse_prev (Hs,Ws) bool -> RegionShifts."""
        check_image_pair("region flow gray", gray_prev, gray_cur)
        check_image_pair("region flow gray/mask", gray_prev, coarse_prev)
        n, lab = cv2.connectedComponents(coarse_prev.view(np.uint8), connectivity=8)
        shifts = np.zeros((n, 2), np.float64)
        if n <= 1:
            return RegionShifts(lab, shifts)
        ys, xs = np.nonzero(coarse_prev)
        h, w = coarse_prev.shape
        m = self.margin_cells
        y0, y1 = max(0, ys.min() - m), min(h, ys.max() + m + 1)
        x0, x1 = max(0, xs.min() - m), min(w, xs.max() + m + 1)
        # DIS needs a few patches to say anything, and OpenCV refuses inputs under 12 px
        if min(y1 - y0, x1 - x0) < MIN_SIDE_PX:
            return RegionShifts(lab, shifts, np.zeros(n, bool))
        flow = dis_calc(cv2.DISOpticalFlow_create(self.preset), gray_prev[y0:y1, x0:x1], gray_cur[y0:y1, x0:x1])
        sub = lab[y0:y1, x0:x1]
        for i in range(1, n):
            sel = sub == i
            if sel.any():
                shifts[i] = np.median(flow[sel], axis=0)
        return RegionShifts(lab, shifts)


def shift_regions(rs: RegionShifts) -> np.ndarray:
    """Each region moved by its own shift (rounded to whole cells) -> (Hs,Ws) bool."""
    lab = rs.labels
    h, w = lab.shape
    out = np.zeros((h, w), bool)
    for i in range(1, rs.shift_cells.shape[0]):
        dx, dy = (int(round(v)) for v in rs.shift_cells[i])
        src = lab == i
        ys0, ys1 = max(0, -dy), min(h, h - dy)
        xs0, xs1 = max(0, -dx), min(w, w - dx)
        if ys1 > ys0 and xs1 > xs0:
            out[ys0 + dy:ys1 + dy, xs0 + dx:xs1 + dx] |= src[ys0:ys1, xs0:xs1]
    return out


def warp_cells(coarse_prev: np.ndarray, depth_prev_s: np.ndarray, T_prev_cur: np.ndarray,
               K_s: np.ndarray, seen_s: np.ndarray | None = None, behind_m: float = 0.0) -> np.ndarray:
    """Warp a coarse mask (Hs,Ws) bool with its depth (Hs,Ws) float32 by T_prev_cur on the grid
    of intrinsics K_s, splatted to the cells the samples land in, cracks closed. Cells on the
    mask's edge are warped as four samples each (a cell the motion magnifies still covers its
    footprint there), interior cells as their centre (the closing fills between them).
    seen_s (Hs,Ws) float32 with behind_m > 0: the nearest_depth of the frame the mask is
    carried to; samples left_behind there are dropped. A mask with no valid depth stays where it is."""
    if not coarse_prev.any():
        return coarse_prev.copy()
    d = fill_mask_depth(depth_prev_s, coarse_prev)
    valid = coarse_prev & (d > 0)
    if not valid.any():
        return coarse_prev.copy()
    inner = cv2.erode(coarse_prev.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool) & valid
    ys_i, xs_i = np.nonzero(inner)
    ys_e, xs_e = np.nonzero(valid & ~inner)
    off = np.array(_SUBCELL)
    xs = np.concatenate([xs_i.astype(np.float64), (xs_e[:, None] + off[None, :, 0]).ravel()])
    ys = np.concatenate([ys_i.astype(np.float64), (ys_e[:, None] + off[None, :, 1]).ravel()])
    z = np.concatenate([d[ys_i, xs_i], np.repeat(d[ys_e, xs_e], len(_SUBCELL))]).astype(np.float64)
    P = np.stack([(xs - K_s[0, 2]) / K_s[0, 0] * z, (ys - K_s[1, 2]) / K_s[1, 1] * z, z], 1)
    u, v, zc = transform_project(P, invert_T(T_prev_cur), K_s)
    front = zc > 1e-6
    if seen_s is not None and behind_m > 0:
        check_image_pair("warp_cells mask/seen depth", coarse_prev, seen_s)
        front &= ~left_behind(u, v, zc, seen_s, behind_m)
    h, w = coarse_prev.shape
    out = splat_occupancy(u[front], v[front], h, w)
    return cv2.morphologyEx(out.view(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)


def propagate_coarse(coarse_prev: np.ndarray, depth_prev_s: np.ndarray, T_prev_cur: np.ndarray,
                     K_s: np.ndarray, shape: tuple[int, int], s: int, frame_id: int,
                     detections=(), shifts: RegionShifts | None = None, grow_px: int = 0,
                     border_cells: int = 0, flow_mode: str = "union", seen_s: np.ndarray | None = None,
                     behind_m: float = 0.0) -> Mask:
    """Carry a coarse mask to a later frame, back to full resolution.

    coarse_prev (Hs,Ws) bool and depth_prev_s (Hs,Ws) float32 on the grid of the mask's frame
    (downscale_mask, mask_depth); T_prev_cur (4,4) current camera -> mask's camera; K_s the
    grid's intrinsics (grid_intrinsics); shape (H,W) of the full image; shifts: the regions' own
    motion (RegionFlow): flow_mode "union" adds the shifted regions to the geometric warp,
    "shift" moves each measured region by its shift alone (the warp carries the others);
    border_cells > 0: regions cut by the image edge continue that many cells beyond it
    (propagation.extend_beyond_border); seen_s, behind_m: the geometric warp drops what it
    carries onto background now in view (warp_cells, left_behind).
    Returns a full-resolution Mask, source "propagated", grown by grow_px.
    """
    check_image_pair("propagate_coarse mask/depth", coarse_prev, depth_prev_s)
    h, w = shape
    if grid_shape(h, w, s) != coarse_prev.shape:
        raise ShapeError(f"propagate_coarse: coarse mask {coarse_prev.shape[1]}x{coarse_prev.shape[0]} "
                         f"is not the 1/{s} grid of a {w}x{h} image")
    dyn, depth, K_w, b = coarse_prev, depth_prev_s, K_s, 0
    if border_cells > 0 and touches_border(dyn):
        b = int(border_cells)
        dyn, depth, K_w, _ = extend_beyond_border(dyn, depth_prev_s, K_s, b)
        if shifts is not None:  # the regions continue beyond the edge with their own motion too
            pad = cv2.copyMakeBorder(shifts.labels.astype(np.int32), b, b, b, b, cv2.BORDER_REPLICATE)
            shifts = RegionShifts(pad, shifts.shift_cells, shifts.measured)
        if seen_s is not None:  # nothing is seen beyond the edge: undecidable there
            seen_s = cv2.copyMakeBorder(seen_s, b, b, b, b, cv2.BORDER_CONSTANT, value=0)
    if shifts is not None and flow_mode == "shift":
        measured = shifts.measured_regions()
        lab = shifts.labels
        out = shift_regions(RegionShifts(np.where(measured[lab], lab, 0), shifts.shift_cells))
        rest = dyn & ~measured[lab]
        if rest.any():
            out |= warp_cells(rest, depth, T_prev_cur, K_w, seen_s, behind_m)
    else:
        out = warp_cells(dyn, depth, T_prev_cur, K_w, seen_s, behind_m)
        if shifts is not None:
            out |= shift_regions(shifts)
    if b:
        out = np.ascontiguousarray(out[b:-b, b:-b])
    return Mask(frame_id, dilate(upscale_mask(out, s, h, w), grow_px), tuple(detections), "propagated")
