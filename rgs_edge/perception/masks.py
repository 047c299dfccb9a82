"""Pure mask and image helpers shared by the detectors: letterbox, dilation, small-blob removal."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair
from rgs_edge.core.types import Detection


@dataclass(frozen=True, slots=True)
class Letterbox:
    """Where a frame landed inside a model input: scale, then offset (px of the model input)."""

    scale: float
    pad_x: int
    pad_y: int
    width: int  # the scaled frame's size inside the model input
    height: int


def letterbox(rgb: np.ndarray, out_w: int, out_h: int, pad_value: int = 114) -> tuple[np.ndarray, Letterbox]:
    """rgb (H,W,3) uint8 -> (out_h,out_w,3) uint8, aspect kept, centred on a grey border."""
    check_array("letterbox rgb", rgb, (None, None, 3), np.uint8)
    h, w = rgb.shape[:2]
    s = min(out_w / w, out_h / h)
    nw, nh = max(1, round(w * s)), max(1, round(h * s))
    px, py = (out_w - nw) // 2, (out_h - nh) // 2
    out = np.full((out_h, out_w, 3), pad_value, np.uint8)
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    out[py:py + nh, px:px + nw] = cv2.resize(rgb, (nw, nh), interpolation=interp)
    return out, Letterbox(s, px, py, nw, nh)


def unletterbox(prob: np.ndarray, lb: Letterbox, model_w: int, model_h: int,
                frame_w: int, frame_h: int) -> np.ndarray:
    """A (h,w) map over the model input (any resolution proportional to it) -> (frame_h, frame_w)."""
    check_array("unletterbox prob", prob, (None, None))
    fy, fx = prob.shape[0] / model_h, prob.shape[1] / model_w
    x0, y0 = lb.pad_x * fx, lb.pad_y * fy
    x1, y1 = (lb.pad_x + lb.width) * fx, (lb.pad_y + lb.height) * fy
    # Affine map frame px -> prob px (pixel centres), so sub-pixel padding is exact.
    sx, sy = (x1 - x0) / frame_w, (y1 - y0) / frame_h
    M = np.array([[sx, 0, x0 + 0.5 * sx - 0.5], [0, sy, y0 + 0.5 * sy - 0.5]], np.float64)
    return cv2.warpAffine(prob.astype(np.float32), M, (frame_w, frame_h),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)


def components(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """8-connected components of a (H,W) bool mask -> (n, including the background label 0;
    labels (H,W) int32; stats (n,5) int32, columns as cv2.CC_STAT_*).

    Grana's block-based labelling: OpenCV's default for statistics (Spaghetti) gathers them in
    a second pass that costs more than the labelling; labels and statistics are the same."""
    return cv2.connectedComponentsWithStatsWithAlgorithm(mask.view(np.uint8), 8, cv2.CV_32S, cv2.CCL_GRANA)[:3]


def dilate(mask: np.ndarray, px: int) -> np.ndarray:
    """mask (H,W) bool grown by `px` pixels with a disc (0 = unchanged copy)."""
    check_array("dilate mask", mask, (None, None), np.bool_)
    if px <= 0 or not mask.any():
        return mask.copy()
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1, 2 * px + 1))
    return cv2.dilate(mask.view(np.uint8), k).astype(bool)


def trim_behind(mask: np.ndarray, depth_m: np.ndarray, band_px: int, inner_px: int, behind_m: float,
                step: int = 2) -> np.ndarray:
    """mask (H,W) bool without the pixels of its outer band (within band_px of its outline) that
    lie farther than behind_m * max(1, z / 1 m) behind the nearest masked depth within band_px,
    except those within inner_px of what stays: the background seen past a person's outline,
    which the segmenter's soft edge and the dilation took along (static, and the tracker's).
    depth_m (H,W) float32, 0 = no depth (never behind). Pixels at the image edge have no outline
    there (a person cut by the edge keeps their cut side); a body part behind a nearer one (a
    torso behind an arm) is inside the mask, not in its band, and stays. Works on every
    `step`-th pixel (the band and the depths need no finer grid); what it drops is never more
    than the mask. behind_m <= 0: the mask unchanged."""
    check_array("trim mask", mask, (None, None), np.bool_)
    check_array("trim depth_m", depth_m, mask.shape, np.float32)
    if behind_m <= 0 or band_px <= 0 or not mask.any():
        return mask.copy()
    s = max(1, int(step))
    h, w = mask.shape
    r = max(1, round(band_px / s))
    # Inside the mask's bounding box on the grid (what it drops lies in it): a person's box is
    # a fraction of the frame, a motion region's far less.
    grid = np.ascontiguousarray(mask[::s, ::s])
    x0, y0, bw, bh = cv2.boundingRect(grid.view(np.uint8))
    if bw == 0:
        return mask.copy()
    y1, x1 = y0 + bh, x0 + bw
    m = grid[y0:y1, x0:x1]
    d = np.ascontiguousarray(depth_m[y0 * s:y1 * s:s, x0 * s:x1 * s:s])
    k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)  # square: separable, a few times cheaper than a disc
    valid = d > 0
    near = cv2.erode(np.where(m & valid, d, np.float32(np.inf)).astype(np.float32), k)
    with np.errstate(invalid="ignore"):
        behind = valid & (d - near > behind_m * np.maximum(1.0, near))
    # erode's border counts as mask: right at the image edge there is no outline; at the box's
    # other sides the outline is the mask's own (it ends there)
    band = m & ~_erode_in_frame(m, k, (y0, x0), (-(-h // s), -(-w // s)))
    core = m & ~(band & behind)
    # at least one sample with any inner ring: a sample stands for the s x s pixels after it,
    # and the one just before a body's first sample may hold the body's first pixels
    ri = -(-max(0, int(inner_px)) // s)
    keep = core | (dilate(core, ri) & m) if ri > 0 else core
    drop = m & ~keep
    out = mask.copy()
    if not drop.any():
        return out
    up = cv2.resize(drop.view(np.uint8), (drop.shape[1] * s, drop.shape[0] * s),
                    interpolation=cv2.INTER_NEAREST).view(bool) if s > 1 else drop
    box = out[y0 * s:y1 * s, x0 * s:x1 * s]
    box &= ~up[:box.shape[0], :box.shape[1]]
    return out


def _erode_in_frame(m: np.ndarray, k: np.ndarray, origin: tuple[int, int], grid_hw: tuple[int, int]) -> np.ndarray:
    """cv2.erode of the crop `m` (bool) of a mask whose grid is grid_hw, `m` starting at origin:
    beyond the grid's edge everything counts as mask (no outline at the image edge), beyond the
    crop's other sides nothing does (the mask has no pixel there)."""
    y0, x0 = origin
    gh, gw = grid_hw
    ch, cw = m.shape
    r = k.shape[0] // 2
    # pad by r: with 1 (mask) where the pad lies beyond the image, 0 where inside it
    p = np.zeros((ch + 2 * r, cw + 2 * r), np.uint8)
    p[r:r + ch, r:r + cw] = m
    p[:r] |= y0 == 0
    p[r + ch:] |= y0 + ch >= gh
    p[:, :r] |= x0 == 0
    p[:, r + cw:] |= x0 + cw >= gw
    return cv2.erode(p, k)[r:r + ch, r:r + cw].view(bool)


def remove_small(mask: np.ndarray, min_area_px: int) -> np.ndarray:
    """Drop 8-connected components smaller than `min_area_px`."""
    check_array("remove_small mask", mask, (None, None), np.bool_)
    if min_area_px <= 0 or not mask.any():
        return mask.copy()
    n, labels, stats = components(mask)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area_px
    return keep.take(labels)


def blobs_kept(mask: np.ndarray, prob: np.ndarray | None, min_area_px: int, dilate_px: int,
               class_name: str, class_id: int = 0) -> tuple[np.ndarray, tuple[Detection, ...]]:
    """remove_small, dilate and one Detection per kept blob from a single labelling:
    -> (mask (H,W) bool without blobs under min_area_px, dilated by dilate_px; one Detection per
    kept 8-connected blob, its box grown by dilate_px and clipped to the image, score = mean prob
    over the blob). Blobs that only the dilation joins stay separate detections."""
    check_array("blobs_kept mask", mask, (None, None), np.bool_)
    if not mask.any():
        return mask.copy(), ()
    h, w = mask.shape
    n, labels, stats = components(mask)
    if prob is not None:
        check_image_pair("blobs_kept mask/prob", mask, prob)
    kept = mask.copy()
    d = max(0, int(dilate_px))
    dets = []
    # Each blob is handled inside its own box: whole-image passes per blob (or a weighted
    # bincount over the image) cost more than the labelling itself.
    for i in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        inside = labels[y:y + bh, x:x + bw] == i
        if area < min_area_px:
            kept[y:y + bh, x:x + bw][inside] = False
            continue
        score = float(prob[y:y + bh, x:x + bw][inside].mean()) if prob is not None else 1.0
        box = (float(max(0, x - d)), float(max(0, y - d)), float(min(w, x + bw + d)), float(min(h, y + bh + d)))
        dets.append(Detection(class_id, class_name, score, box))
    return dilate(kept, d), tuple(dets)


def depth_parts(mask: np.ndarray, depth_m: np.ndarray, rel_jump: float = 0.05) -> tuple[np.ndarray, int]:
    """mask (h,w) bool split where the depth jumps by more than rel_jump * z between neighbours
    -> (labels (h,w) int32, 0 = outside or on a jump; count). A segmenter blob that runs from a
    person over a poster behind them comes apart at the person's outline."""
    lab, n, _ = _labelled_parts(mask, depth_m, rel_jump)
    return lab, n


def _labelled_parts(mask: np.ndarray, depth_m: np.ndarray, rel_jump: float = 0.05
                    ) -> tuple[np.ndarray, int, np.ndarray]:
    """depth_parts with each part's statistics (count+1, 5) int32, columns as cv2.CC_STAT_*."""
    d = depth_m
    edge = ~mask | (d <= 0)
    zr = np.maximum(d, 0.1)
    ok = d > 0  # a hole in the depth is no surface jump
    jx = (np.abs(d[:, 1:] - d[:, :-1]) > rel_jump * zr[:, 1:]) & ok[:, 1:] & ok[:, :-1]
    jy = (np.abs(d[1:] - d[:-1]) > rel_jump * zr[1:]) & ok[1:] & ok[:-1]
    edge[:, 1:] |= jx
    edge[1:] |= jy
    return _labelled(~edge)


def _labelled(mask: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """4-connected parts of a (h,w) bool mask -> (labels int32, count, stats (count+1, 5) int32,
    columns as cv2.CC_STAT_*)."""
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return lab, n - 1, stats


def outline_step_fraction(mask: np.ndarray, depth_m: np.ndarray, jump_m: float,
                          ring_px: int = 10, min_part_px: int = 4
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """How much of each part's outline shows the depth step of a body in front of its background.

    mask (h,w) bool, depth_m (h,w) float32 (0 = no depth) -> (labels (h,w) int32 of the parts
    (depth_parts: the mask's blobs split at depth jumps), ring px (n+1,), stepped px (n+1,),
    level px (n+1,), index 0 unused). The ring is the band of ring_px outside a part (valid depth, away from the
    image edge, where a part cut by the edge has no outline; the mask's other parts count as
    surroundings); a ring pixel is stepped when it lies farther than jump_m * max(1, z / 1 m)
    behind the nearest depth of the part within ring_px. A person in a room steps on most of
    the ring; a picture on a wall (a poster the segmenter takes for a person) on almost none.
    A ring pixel is level when its depth is within that step of the part's: a picture's
    ring is level nearly all round, a part of a body behind a nearer part (a torso behind an
    arm) is not."""
    check_array("outline mask", mask, (None, None), np.bool_)
    check_array("outline depth_m", depth_m, mask.shape, np.float32)
    lab, n, stats = _labelled_parts(mask, depth_m)
    n_ring, n_step, n_level = (np.zeros(n + 1, np.int64) for _ in range(3))
    if n == 0:
        return lab, n_ring, n_step, n_level
    h, w = mask.shape
    r = max(1, int(ring_px))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    inside = np.zeros((h, w), bool)
    inside[r:h - r, r:w - r] = True
    valid = (depth_m > 0) & inside
    for i in range(1, n + 1):
        bx, by, bw, bh, area = (int(v) for v in stats[i])
        # Parts of fewer than min_part_px samples (splinters between depth jumps, often half
        # of the parts of a person's mask) get no ring: they say nothing about a surface, and
        # a ring each costs more than the rest of the check.
        if area < min_part_px:
            continue
        y0, y1, x0, x1 = max(0, by - r), min(h, by + bh + r), max(0, bx - r), min(w, bx + bw + r)
        part = lab[y0:y1, x0:x1] == i
        d = depth_m[y0:y1, x0:x1]
        near_in = cv2.erode(np.where(part & (d > 0), d, np.float32(np.inf)).astype(np.float32), k)
        ring = cv2.dilate(part.view(np.uint8), k).view(bool) & ~part & valid[y0:y1, x0:x1]
        tol = jump_m * np.maximum(1.0, d)
        with np.errstate(invalid="ignore"):
            stepped = ring & (d - near_in > tol)
            level = ring & (np.abs(d - near_in) <= tol)
        n_ring[i], n_step[i], n_level[i] = (np.count_nonzero(a) for a in (ring, stepped, level))
    return lab, n_ring, n_step, n_level


def drop_flush_blobs(mask: np.ndarray, depth_m: np.ndarray, jump_m: float, min_fraction: float,
                     min_ring_px: int = 8, step: int = 4, ring_px: float = 10.0,
                     keep_border: bool = False) -> tuple[np.ndarray, int]:
    """mask (H,W) bool without the parts whose outline (outline_step_fraction, on the grid of
    every `step`-th pixel: an outline needs no finer sampling; its ring ring_px pixels of the
    mask wide) steps on less than min_fraction
    of its ring while at least half of the ring is level with it: flush with what surrounds
    them, so a picture, not a body. Parts with fewer
    than min_ring_px ring samples (outline almost all at the image edge or without depth) are
    kept: nothing says they are flat. keep_border: parts that touch the image edge are kept too
    (a person cut by the edge is seen as a limb or a shoulder that the segmenter often covers
    only in part, so the ring lies on the person's own body, level with it). -> (mask, parts
    dropped)."""
    if min_fraction <= 0 or not mask.any():
        return mask.copy(), 0
    check_array("flush mask", mask, (None, None), np.bool_)
    check_array("flush depth_m", depth_m, mask.shape, np.float32)
    s = max(1, int(step))
    m_s, d_s = np.ascontiguousarray(mask[::s, ::s]), np.ascontiguousarray(depth_m[::s, ::s])
    lab, n_ring, n_step, n_level = outline_step_fraction(m_s, d_s, jump_m, ring_px=max(1, round(ring_px / s)))
    drop = (n_ring >= min_ring_px) & (n_step < min_fraction * n_ring) & (2 * n_level >= n_ring)
    drop[0] = False
    if keep_border:
        drop[np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])] = False
    if not drop.any():
        return mask.copy(), 0
    gone = drop[lab]
    # The jump lines between parts belong to no part: those beside a dropped part and no kept
    # one go with it.
    kept = (lab > 0) & ~gone
    ring1 = np.ones((3, 3), np.uint8)
    gone |= m_s & (lab == 0) & cv2.dilate(gone.view(np.uint8), ring1).view(bool) & \
        ~cv2.dilate(kept.view(np.uint8), ring1).view(bool)
    h, w = mask.shape

    def up(a: np.ndarray) -> np.ndarray:
        return cv2.resize(a.view(np.uint8), (a.shape[1] * s, a.shape[0] * s),
                          interpolation=cv2.INTER_NEAREST)[:h, :w]

    # A grid sample stands for the s x s pixels after it, and the jump line beside a part is one
    # sample wide: within 2 samples of a kept part the pixels stay (a body's outline is never
    # cut by the coarse grid).
    near_kept = cv2.dilate(up(kept), np.ones((4 * s + 1, 4 * s + 1), np.uint8)).view(bool)
    # and a dropped sample takes the pixels between it and its neighbours on every side
    gone_px = cv2.dilate(up(gone), np.ones((2 * s - 1, 2 * s - 1), np.uint8)).view(bool)
    return mask & ~(gone_px & ~near_kept), int(np.count_nonzero(drop))


def regions_not_covered(carried: np.ndarray, fresh: np.ndarray, max_overlap: float,
                        apart_px: int = 0) -> np.ndarray:
    """The 8-connected regions of `carried` of which at most `max_overlap` (fraction of the
    region's area) lies in `fresh` (both (H,W) bool): what a newer mask missed entirely, not an
    older, shifted copy of what it found again.

    apart_px > 0: of a region `fresh` covers for more, the connected parts farther than
    apart_px (chessboard distance, on every 2nd pixel) from `fresh` join too when one holds at
    least max_overlap of the region's area: two people whose carried masks touch are one
    region, and the newer mask finding one of them must not drop the other. A shifted copy of
    a person found again leaves only a band beside them (as wide as the shift less apart_px)."""
    check_array("carried mask", carried, (None, None), np.bool_)
    check_array("fresh mask", fresh, carried.shape, np.bool_)
    if max_overlap >= 1.0 or not carried.any():
        return carried.copy()
    # Inside the carried mask's bounding box only: its regions lie in it whole.
    rows, cols = np.flatnonzero(carried.any(axis=1)), np.flatnonzero(carried.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    c = np.ascontiguousarray(carried[box])
    n, labels, stats = components(c)
    area = stats[:, cv2.CC_STAT_AREA]
    inside = np.bincount(labels[fresh[box]], minlength=n)  # only the fresh pixels: a weighted count
    keep = inside <= max_overlap * np.maximum(area, 1)  # over the whole image costs more
    keep[0] = False
    out = np.zeros_like(carried)
    out[box] = keep.take(labels)  # take: a 1-D lookup without fancy indexing's general machinery
    if apart_px > 0 and not keep[1:].all():
        out[box] |= _apart_parts(c, labels, area, ~keep, fresh, box, apart_px, max_overlap)
    return out


def _apart_parts(c: np.ndarray, labels: np.ndarray, area: np.ndarray, covered: np.ndarray,
                 fresh: np.ndarray, box: tuple[slice, slice], apart_px: int, max_overlap: float) -> np.ndarray:
    """regions_not_covered's apart_px rule inside the carried mask's box: c (h,w) bool the
    carried mask there, labels (h,w) its regions (area (n,)), covered (n,) bool the regions
    the fresh mask covers for more than max_overlap, fresh (H,W) bool the whole fresh mask.
    -> (h,w) bool the parts of covered regions farther than apart_px (chessboard) from fresh
    that hold at least max_overlap of their region. On every 2nd pixel (the masks it joins are
    made on grids of 2-4 px), upsampled."""
    covered[0] = False  # the background (a fresh array of the caller's)
    H, W = fresh.shape
    h, w = c.shape
    # the box padded by apart_px: fresh beyond the box counts up to apart_px away
    y0, x0 = max(0, box[0].start - apart_px), max(0, box[1].start - apart_px)
    y1, x1 = min(H, box[0].stop + apart_px), min(W, box[1].stop + apart_px)
    by, bx = box[0].start - y0, box[1].start - x0  # the box inside the padded one
    lab_p = np.zeros((y1 - y0, x1 - x0), labels.dtype)
    lab_p[by:by + h, bx:bx + w] = labels
    lab_s = lab_p[::2, ::2]
    r = max(1, apart_px // 2)
    near = cv2.dilate(np.ascontiguousarray(fresh[y0:y1:2, x0:x1:2]).view(np.uint8),
                      np.ones((2 * r + 1, 2 * r + 1), np.uint8)).view(bool)
    apart = covered.take(lab_s) & ~near
    m, plab, pstats = components(np.ascontiguousarray(apart))
    if m <= 1:
        return np.zeros((h, w), bool)
    n_part = pstats[:, cv2.CC_STAT_AREA]
    # every part lies inside one region: its mean label is that region's
    src = np.rint(np.bincount(plab.ravel(), weights=lab_s.ravel(), minlength=m) / np.maximum(n_part, 1))
    big = 4 * n_part >= max_overlap * area[src.astype(np.int64)]
    big[0] = False
    if not big.any():
        return np.zeros((h, w), bool)
    grid = big.take(plab)
    up = np.repeat(np.repeat(grid, 2, axis=0), 2, axis=1)[by:by + h, bx:bx + w]
    return up & c


def blobs_as_detections(mask: np.ndarray, prob: np.ndarray | None, class_name: str,
                        class_id: int = 0) -> tuple[Detection, ...]:
    """One Detection per connected blob of `mask` (box xyxy px, score = mean prob inside)."""
    n, labels, stats = components(mask)
    out = []
    for i in range(1, n):
        x, y, w, h = (int(v) for v in stats[i, :4])
        score = float(prob[labels == i].mean()) if prob is not None else 1.0
        out.append(Detection(class_id, class_name, score, (float(x), float(y), float(x + w), float(y + h))))
    return tuple(out)


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two bool masks (1.0 when both are empty)."""
    u = np.count_nonzero(a | b)
    return 1.0 if u == 0 else np.count_nonzero(a & b) / u
