"""Regions the detector lost while what it saw is still there (perception.detect.memory_max_s).

A person cut by the image edge, or bent over a table, drops out of the segmenter's mask for a
few detections while they stand where they stood. The scheduler's detection memory carries the
previous detection one period; a region it carries that the new detection does not find again
is kept on, detection after detection, while it still stands in front of its surroundings in
depth where it is carried to (a person who walked away leaves a region flush with the
background, as a poster is from the start), for memory_max_s at most. Depth alone does not tell
a person from the segmenter's false positives on objects (a box on a table, a shelf: they stand
out as a person does), so only what the detector was sure of is kept: it scores those false
positives far lower than whole people. The pure checks are here; the state (the kept regions,
each recorded at the newest detection frame with the time it was last detected) is in
perception/cadence.py.
"""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair
from rgs_edge.core.types import Detection
from rgs_edge.perception.masks import components


def standing_out(region: np.ndarray, depth_m: np.ndarray, jump_m: float, min_share: float,
                 ring_px: int = 16, step: int = 4, min_ring: int = 8) -> np.ndarray:
    """The 8-connected parts of `region` (H,W) bool that stand in front of what surrounds them in
    depth (H,W) float32: at least min_share of the valid depth on a ring ring_px wide around the
    part lies more than jump_m (scaled up with depth, as the flush check) behind the part's
    median depth. Checked on every step-th pixel both ways (an outline needs no finer sampling).
    A part with fewer than min_ring ring samples or no depth of its own is not kept: nothing
    says an object is there. -> (H,W) bool, the parts kept whole."""
    check_array("standing_out region", region, (None, None), np.bool_)
    check_image_pair("standing_out depth/region", depth_m, region)
    out = np.zeros_like(region)
    if not region.any():
        return out
    s = max(1, int(step))
    m_s = np.ascontiguousarray(region[::s, ::s])
    d_s = np.ascontiguousarray(depth_m[::s, ::s])
    n, lab = cv2.connectedComponents(m_s.view(np.uint8), connectivity=8)
    r = max(1, round(ring_px / s))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    keep = np.zeros(n, bool)
    for i in range(1, n):
        part = lab == i
        z_in = d_s[part]
        z_in = z_in[z_in > 0]
        if z_in.size == 0:
            continue
        z = float(np.median(z_in))
        ring = cv2.dilate(part.view(np.uint8), k).view(bool) & ~m_s & (d_s > 0)
        z_ring = d_s[ring]
        if z_ring.size < min_ring:
            continue
        keep[i] = np.count_nonzero(z_ring - z > jump_m * max(1.0, z)) >= min_share * z_ring.size
    if not keep[1:].any():
        return out
    h, w = region.shape
    kept_s = keep[lab].view(np.uint8)
    up = cv2.resize(kept_s, (m_s.shape[1] * s, m_s.shape[0] * s), interpolation=cv2.INTER_NEAREST)[:h, :w]
    # a grid sample stands for the s x s pixels after it: grow by one sample, then back to the region
    up = cv2.dilate(up, np.ones((2 * s - 1, 2 * s - 1), np.uint8)).view(bool)
    return region & up


def confident_parts(mask: np.ndarray, detections: tuple[Detection, ...], min_score: float) -> np.ndarray:
    """The 8-connected parts of a detection's mask (H,W) bool that hold a detection scored at
    least min_score: for each such detection the part with most pixels inside its box (boxes
    xyxy px; a dilated mask can join two blobs, whose part is then kept if either is sure).
    -> (H,W) bool."""
    check_array("confident_parts mask", mask, (None, None), np.bool_)
    sure = [d for d in detections if d.score >= min_score]
    if not sure or not mask.any():
        return np.zeros_like(mask)
    n, lab, _ = components(mask)
    keep = np.zeros(n, bool)
    h, w = mask.shape
    for d in sure:
        x0, y0, x1, y1 = (int(round(v)) for v in d.box_xyxy)
        sub = lab[max(0, y0):min(h, y1 + 1), max(0, x0):min(w, x1 + 1)]
        counts = np.bincount(sub.ravel(), minlength=n)
        counts[0] = 0
        if counts.any():
            keep[int(counts.argmax())] = True
    return keep[lab]
