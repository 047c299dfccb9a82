"""Mask propagation: carry the last detected mask to a later frame without running the detector.

The mask's pixels are back-projected with the depth of the frame they were detected in, moved by
the tracked camera motion `T_prev_cur`, and splatted into the current frame; optionally the mask's
own image motion (dense optical flow) is added, and the result grows by `grow_px` to cover what
neither model explains (a walking person's limbs). Pure functions; the stateful shell is
perception/cadence.py.
"""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair
from rgs_edge.core.geometry import invert_T
from rgs_edge.core.types import Mask
from rgs_edge.perception.dis_flow import dis_calc
from rgs_edge.perception.masks import dilate
from rgs_edge.perception.warp import backproject, splat_occupancy, transform_project


def fill_mask_depth(depth_m: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Depth of the mask's pixels, holes (0) filled with the median valid depth inside the mask
    (a person's depth is often partly invalid; without it those pixels would not move)."""
    d = depth_m.astype(np.float32, copy=True)
    inside = d[mask]
    valid = inside[inside > 0]
    if valid.size:
        d[mask & (d <= 0)] = float(np.median(valid))
    return d


def warp_mask(dynamic_prev: np.ndarray, depth_prev_m: np.ndarray, T_prev_cur: np.ndarray,
              K: np.ndarray, stride: int = 2, close_px: int = 5) -> np.ndarray:
    """dynamic_prev (H,W) bool, depth_prev_m (H,W) float32, T_prev_cur (4,4) -> (H,W) bool in cur.

    A mask with no valid depth at all stays where it is (no basis to move it). `stride` s > 1
    warps every s-th pixel into a 1/s grid and upsamples it (s*s fewer points; the result is
    within s-1 px of the full warp, well inside the mask dilation). close_px: the closing that
    fills the splat's cracks (an ellipse of that diameter, px).
    """
    check_array("dynamic_prev", dynamic_prev, (None, None), np.bool_)
    check_array("depth_prev_m", depth_prev_m, (None, None), np.float32)
    check_image_pair("propagate mask/depth", dynamic_prev, depth_prev_m)
    h, w = dynamic_prev.shape
    if not dynamic_prev.any():
        return dynamic_prev.copy()
    d = fill_mask_depth(depth_prev_m, dynamic_prev)
    s = max(1, int(stride))
    sel = dynamic_prev & (d > 0)
    if s > 1:
        grid = np.zeros_like(sel)
        grid[s // 2::s, s // 2::s] = True
        sel &= grid
    ys, xs = np.nonzero(sel)
    if ys.size == 0:
        return dynamic_prev.copy()
    u, v, z = transform_project(backproject(d, K, ys, xs), invert_T(T_prev_cur), K)
    front = z > 1e-6
    hs, ws = -(-h // s), -(-w // s)
    # Pixel centre of cell j of the 1/s grid is full-res pixel j*s + s//2.
    small = splat_occupancy((u[front] - s // 2) / s, (v[front] - s // 2) / s, hs, ws)
    out = small.repeat(s, 0).repeat(s, 1)[:h, :w] if s > 1 else small
    # Forward splatting leaves cracks where the mask gets closer (magnified): close them.
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (close_px, close_px))
    return cv2.morphologyEx(out.view(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)


def flow_warp_mask(dynamic_prev: np.ndarray, flow_prev_cur: np.ndarray) -> np.ndarray:
    """Move mask pixels by a dense flow (H,W,2) px (prev -> cur), splat, close cracks."""
    check_array("flow_prev_cur", flow_prev_cur, (None, None, 2))
    h, w = dynamic_prev.shape
    ys, xs = np.nonzero(dynamic_prev)
    if ys.size == 0:
        return dynamic_prev.copy()
    u = xs + flow_prev_cur[ys, xs, 0]
    v = ys + flow_prev_cur[ys, xs, 1]
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    return cv2.morphologyEx(splat_occupancy(u, v, h, w).view(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)


def mask_flow(gray_prev: np.ndarray, gray_cur: np.ndarray, dynamic_prev: np.ndarray,
              margin_px: int = 24) -> np.ndarray:
    """Image motion (H,W,2) px prev->cur of each connected mask region: DIS optical flow inside
    the mask's box (+margin), then the region's median flow (robust to the textureless interior
    where per-pixel flow is unreliable), zero outside the mask."""
    check_image_pair("mask_flow gray", gray_prev, gray_cur)
    check_image_pair("mask_flow gray/mask", gray_prev, dynamic_prev)
    h, w = dynamic_prev.shape
    flow = np.zeros((h, w, 2), np.float32)
    ys, xs = np.nonzero(dynamic_prev)
    if ys.size == 0:
        return flow
    y0, y1 = max(0, ys.min() - margin_px), min(h, ys.max() + margin_px + 1)
    x0, x1 = max(0, xs.min() - margin_px), min(w, xs.max() + margin_px + 1)
    box = dis_calc(cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM), gray_prev[y0:y1, x0:x1],
                   gray_cur[y0:y1, x0:x1])
    n, lab = cv2.connectedComponents(dynamic_prev[y0:y1, x0:x1].view(np.uint8), connectivity=8)
    sub = flow[y0:y1, x0:x1]
    for i in range(1, n):
        sel = lab == i
        sub[sel] = np.median(box[sel], axis=0)
    return flow


def extend_beyond_border(dynamic: np.ndarray, depth_m: np.ndarray, K: np.ndarray, border_px: int,
                         flow: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """A canvas `border_px` wider on every side on which regions that touch the image border
    continue beyond it (edge rows/columns replicated: a person cut by the image edge goes on
    outside the view), with depth and flow replicated the same way and K's principal point moved.

    dynamic (H,W) bool, depth_m (H,W) float32, K (3,3), flow (H,W,2) or None ->
    ((H+2b,W+2b) bool, (H+2b,W+2b) float32, (3,3), (H+2b,W+2b,2) or None)."""
    b = int(border_px)
    pad = lambda a: cv2.copyMakeBorder(a, b, b, b, b, cv2.BORDER_REPLICATE)
    K_pad = K.astype(np.float64, copy=True)
    K_pad[0, 2] += b
    K_pad[1, 2] += b
    flow_pad = pad(np.ascontiguousarray(flow, np.float32)) if flow is not None else None
    return pad(dynamic.view(np.uint8)).astype(bool), pad(depth_m), K_pad, flow_pad


def touches_border(dynamic: np.ndarray) -> bool:
    return bool(dynamic[0].any() or dynamic[-1].any() or dynamic[:, 0].any() or dynamic[:, -1].any())


def propagate_mask(mask: Mask, depth_m: np.ndarray, T_prev_cur: np.ndarray, K: np.ndarray,
                   frame_id: int, flow: np.ndarray | None = None, grow_px: int = 0,
                   stride: int = 2, border_px: int = 0) -> Mask:
    """Carry `mask` (detected on the frame whose depth is `depth_m` (H,W) float32) to frame
    `frame_id`. T_prev_cur (4,4): current camera points -> mask's camera (T_wc_prev^-1 T_wc_cur).
    flow (H,W,2) float32 px prev->cur, optional: its warp is added (union) to the geometric one.
    stride: see warp_mask. border_px > 0: regions cut by the image edge are assumed to continue
    that far beyond it (extend_beyond_border), so the part of a person that camera or person
    motion brings into view is masked too, not only the part the detector saw.
    Returns a Mask with source "propagated" and the original detections."""
    check_array("K", K, (3, 3))
    dyn, depth, K_w, flow_w, b = mask.dynamic, depth_m, K, flow, 0
    if border_px > 0 and touches_border(dyn):
        check_image_pair("propagate mask/depth", dyn, depth_m)
        b = int(border_px)
        dyn, depth, K_w, flow_w = extend_beyond_border(dyn, depth_m, K, b, flow)
    out = warp_mask(dyn, depth, T_prev_cur, K_w, stride)
    if flow_w is not None:
        out |= flow_warp_mask(dyn, flow_w)
    if b:
        out = np.ascontiguousarray(out[b:-b, b:-b])
    return Mask(frame_id, dilate(out, grow_px), mask.detections, "propagated")
