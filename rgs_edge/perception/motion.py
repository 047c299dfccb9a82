"""Motion check: moving regions from depth reprojection residuals against the tracked pose.

A pixel of the current frame moves when the reference frame, at the place the pixel projects to,
saw only surfaces farther away than the point: the point was not there before (one-sided test,
so disocclusions behind a moving object are not flagged). Moving pixels are grouped into
connected regions; small regions are noise. `combine_masks` joins class masks (detector) and
motion regions as configured: class only (the paper), motion only, class and motion (a class
region is dynamic only if it moves: a person standing still is spared), class or motion (also a
pushed box, a door).
"""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair
from rgs_edge.perception.masks import components
from rgs_edge.perception.motion_flow import DisSettings, flow_moving, flow_residual_px
from rgs_edge.perception.motion_kernels import depth_lookup_residual
from rgs_edge.perception.surfaces import grow_to_surfaces, surface_segments
from rgs_edge.perception.warp import project_depth_dense


def depth_residual(depth_cur_m: np.ndarray, depth_ref_m: np.ndarray, T_ref_cur: np.ndarray,
                   K: np.ndarray, proj=None) -> np.ndarray:
    """(H,W) float32 residual z_ref_near - z_pred (m): positive = the current point is in front
    of everything the reference saw there (it moved in). NaN where undecidable (no depth, out of
    view). z_ref_near = nearest valid reference depth in the 3x3 neighbourhood (edge tolerant).
    proj: warp.project_depth_dense(depth_cur_m, T_ref_cur, K) when the caller has it already."""
    check_array("depth_cur_m", depth_cur_m, (None, None), np.float32)
    check_image_pair("motion depth cur/ref", depth_cur_m, depth_ref_m)
    u, v, z = proj if proj is not None else project_depth_dense(depth_cur_m, T_ref_cur, K)
    # Nearest valid reference surface around each pixel: invalid (0) never wins the min.
    ref = np.where(depth_ref_m > 0, depth_ref_m, np.float32(np.inf)).astype(np.float32, copy=False)
    ref_near = cv2.erode(ref, np.ones((3, 3), np.uint8))
    # ref_near at the rounded projection minus z (motion_kernels.depth_lookup_residual)
    return depth_lookup_residual(u, v, z, ref_near)


def moving_pixels(residual_m: np.ndarray, depth_cur_m: np.ndarray, thr_m: float) -> np.ndarray:
    """Residual above thr_m * max(1, z/1m) (depth noise grows with range) -> (H,W) bool."""
    thr = thr_m * np.maximum(1.0, depth_cur_m)
    with np.errstate(invalid="ignore"):  # NaN (undecidable) compares False: not moving
        return residual_m > thr


def regions(mask: np.ndarray, min_region_px: int) -> tuple[np.ndarray, int]:
    """Open (3x3) then label 8-connected regions >= min_region_px -> (labels (H,W) int32, n)."""
    check_array("regions mask", mask, (None, None), np.bool_)
    m = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab, stats = components(m.view(bool))
    big = stats[:, cv2.CC_STAT_AREA] >= min_region_px
    big[0] = False
    keep = np.zeros(n, np.int32)  # the kept regions renumbered 1..k in label order
    k = int(np.count_nonzero(big))
    keep[big] = np.arange(1, k + 1, dtype=np.int32)
    return keep.take(lab), k


def motion_mask(depth_cur_m: np.ndarray, depth_ref_m: np.ndarray, T_ref_cur: np.ndarray,
                K: np.ndarray, thr_m: float, min_region_px: int, downscale: int = 1,
                surface_fraction: float = 0.0, *, gray_cur: np.ndarray | None = None,
                gray_ref: np.ndarray | None = None, flow_px: float = 0.0,
                flow_min_eig: float = 1e-3, flow_surface_fraction: float = 0.1,
                flow_fb_px: float = 0.0, flow_dis: DisSettings = DisSettings(),
                flow_from_prediction: bool = True, flow_fb_rel: float = 0.0) -> np.ndarray:
    """Moving regions of the current frame (H,W) bool. `downscale` > 1 works on a subsampled grid
    (nearest, so depths are never blended across edges) and upsamples the result.
    surface_fraction > 0 grows the regions to the smooth surfaces they mark (grow_to_surfaces):
    the depth test alone only sees the part of a slow object that moved onto new ground.
    With grey images (H,W) uint8 of both frames and flow_px > 0, pixels whose optical flow
    departs from the camera-predicted flow by more than flow_px (full-resolution px) also move
    (motion_flow.flow_residual_px, voted by flow_moving): this catches an object sliding sideways
    at constant depth; their regions grow to surfaces at flow_surface_fraction. flow_fb_px > 0
    (full-resolution px) leaves pixels whose flow fails the forward-backward check undecided,
    its tolerance grown by flow_fb_rel x the pixel's own motion. flow_dis: the DIS preset and
    settings. flow_from_prediction: the flow starts from the camera-predicted flow
    (motion_flow.flow_residual_px)."""
    h, w = depth_cur_m.shape
    s = max(1, int(downscale))
    if s > 1:
        dc, dr = depth_cur_m[::s, ::s], depth_ref_m[::s, ::s]
        Ks = np.array(K, np.float64, copy=True)
        Ks[:2] /= s  # pixel i of the subsampled grid is pixel i*s: fx, fy, cx, cy all scale by 1/s
    else:
        dc, dr, Ks = depth_cur_m, depth_ref_m, K
    dc = np.ascontiguousarray(dc)
    proj = project_depth_dense(dc, T_ref_cur, Ks)  # shared by the depth and the flow test
    mov = moving_pixels(depth_residual(dc, np.ascontiguousarray(dr), T_ref_cur, Ks, proj), dc, thr_m)
    if flow_px > 0 and gray_cur is not None and gray_ref is not None:
        check_image_pair("motion gray/depth", gray_cur, depth_cur_m)
        gc, gr = _downsample_gray(gray_cur, s), _downsample_gray(gray_ref, s)
        res = flow_residual_px(gc, gr, dc, T_ref_cur, Ks, flow_min_eig, fb_max_px=flow_fb_px / s, proj=proj,
                               dis=flow_dis, from_prediction=flow_from_prediction, fb_rel=flow_fb_rel)
        # Residual and vote window are in subsampled px.
        fmov = flow_moving(res, flow_px / s, max(3, (17 // s) | 1)) & (dc > 0)
    else:
        fmov = np.zeros_like(mov)
    lab, _ = regions(mov | fmov, max(1, min_region_px // (s * s)))
    out = lab > 0
    if surface_fraction > 0 and out.any():
        seg, _ = surface_segments(dc, Ks)
        # Depth seeds are thin leading strips (low fraction suffices); flow seeds cover a moving
        # face broadly, and their stray pixels beside it must not take the floor along.
        grown = grow_to_surfaces(out & mov, seg, surface_fraction)
        if fmov.any():
            grown |= grow_to_surfaces(out & fmov, seg, flow_surface_fraction)
        out = out | grown
    if s > 1:
        out = cv2.resize(out.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return out


def _downsample_gray(gray: np.ndarray, s: int) -> np.ndarray:
    """Grey image on the subsampled grid of depth[::s, ::s] (flow wants smooth images, unlike
    depth). Where s divides the frame: INTER_AREA's s x s cell means (its fast integer path).
    Elsewhere (640 / 3) INTER_AREA takes its general path, at 4-5 times the cost, and its cells
    drift off the depth samples: there each sample is the mean of the s x s pixels around its
    pixel (a box filter, then every s-th pixel)."""
    if s == 1:
        return np.ascontiguousarray(gray)
    h, w = gray.shape
    if h % s == 0 and w % s == 0:
        return cv2.resize(gray, (w // s, h // s), interpolation=cv2.INTER_AREA)
    box = cv2.boxFilter(gray, -1, (s, s), normalize=True, borderType=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(box[::s, ::s])


def combine_masks(class_mask: np.ndarray | None, motion: np.ndarray | None, mode: str,
                  region_fraction: float = 0.15) -> np.ndarray:
    """Join the detector's class mask and motion regions (both (H,W) bool; None = not available).

    "class": class mask; "motion": motion regions; "class_or_motion": union;
    "class_and_motion": connected class regions in which >= region_fraction of pixels move.
    A missing input counts as empty, except that "class_and_motion" without motion information
    keeps the class mask (unknown motion must not erase a detected person).
    """
    ref = class_mask if class_mask is not None else motion
    if ref is None:
        raise ValueError("combine_masks: give at least one of class_mask, motion")
    empty = np.zeros(ref.shape, bool)
    c = class_mask if class_mask is not None else empty
    m = motion if motion is not None else empty
    check_image_pair("combine class/motion", c, m)
    if mode == "class":
        return c.copy()
    if mode == "motion":
        return m.copy()
    if mode == "class_or_motion":
        return c | m
    if mode == "class_and_motion":
        if motion is None:
            return c.copy()
        n, lab = cv2.connectedComponents(c.view(np.uint8), connectivity=8)
        if n <= 1:
            return empty
        total = np.bincount(lab.ravel(), minlength=n)
        moving = np.bincount(lab.ravel(), weights=m.ravel().astype(np.float64), minlength=n)
        keep = np.zeros(n, bool)
        keep[1:] = moving[1:] >= region_fraction * np.maximum(total[1:], 1)
        return keep[lab]
    raise ValueError(f"combine_masks: unknown mode {mode!r}")
