"""Motion check, image part: dense optical flow against the flow the camera motion predicts.

The depth test of perception/motion.py sees only what moved onto new ground: a box sliding
sideways keeps its face at the same depth, so its residual is ~0 everywhere but the leading
edge. Its texture moves, though. Dense flow from the current to a reference frame is compared
with the flow that the tracked relative pose and the current depth predict for a static world;
the difference (px) is the object's own motion. Flow is only trusted where the image has
texture (structure tensor's smaller eigenvalue): in flat areas any flow fits, and the median of
the residual over the image is removed first (a small rotation error of the tracked pose shifts
every pixel alike and must not mark the whole frame). That median is taken over the pixels whose
residual is already small (DEBIAS_MAX_PX): a person walking close to the camera can fill half
the image, and a plain median then follows the person's motion (34 px on a generated `people`
frame) and marks the whole static background as moving.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair
from rgs_edge.perception.dis_flow import dis_calc
from rgs_edge.perception.motion_kernels import flow_residual
from rgs_edge.perception.warp import project_depth_dense

# Residuals (px at the check's resolution) that a small pose error explains; only these enter
# the debias median. A larger uniform shift is a tracking failure, not something to correct
# (and the scheduler's perception.motion.max_fraction guard drops what it flags).
DEBIAS_MAX_PX = 3.0
# ... and the median is taken only over more of them than this (fewer say nothing of the pose)
DEBIAS_MIN_PIXELS = 100


DIS_PRESETS = {"fast": cv2.DISOPTICAL_FLOW_PRESET_FAST, "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


@dataclass(frozen=True, slots=True)
class DisSettings:
    """The DIS optical flow of the flow test: an OpenCV preset and what is set otherwise."""

    preset: str = "medium"  # a key of DIS_PRESETS
    patch_stride: int = 0  # px between patch centres at each pyramid level; 0 = the preset's
    refine_iterations: int = -1  # variational refinement iterations per level; -1 = the preset's

    def create(self) -> cv2.DISOpticalFlow:
        """A new DIS object (one per flow: a reused one carries state into the next call)."""
        dis = cv2.DISOpticalFlow_create(DIS_PRESETS[self.preset])
        if self.patch_stride > 0:
            dis.setPatchStride(int(self.patch_stride))
        if self.refine_iterations >= 0:
            dis.setVariationalRefinementIterations(int(self.refine_iterations))
        return dis


def dense_flow(gray_cur: np.ndarray, gray_ref: np.ndarray, dis: DisSettings = DisSettings(),
               init: np.ndarray | None = None) -> np.ndarray:
    """(H,W,2) float32 flow (dx, dy) px: gray_cur(y, x) ~ gray_ref(y + dy, x + dx).
    DIS optical flow (medium preset: a few ms at 320x240 on one core; fast a fraction), started
    from init (H,W,2) float32 (None = zero); the images are checked by dis_flow.dis_calc."""
    return dis_calc(dis.create(), gray_cur, gray_ref, init)


def predicted_flow(depth_cur_m: np.ndarray, T_ref_cur: np.ndarray, K: np.ndarray, proj=None) -> np.ndarray:
    """(H,W,2) float32 flow a static world shows from the current to the reference frame (px);
    NaN where the current depth is invalid or the point leaves the reference view.
    proj: warp.project_depth_dense(depth_cur_m, T_ref_cur, K) when the caller has it already."""
    check_array("flow depth_cur_m", depth_cur_m, (None, None), np.float32)
    h, w = depth_cur_m.shape
    u, v, z = proj if proj is not None else project_depth_dense(depth_cur_m, T_ref_cur, K)
    with np.errstate(invalid="ignore"):  # NaN (no depth) compares False: not ok
        ok = (z > 1e-6) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    out = np.empty((h, w, 2), np.float32)
    out[..., 0] = np.where(ok, u - np.arange(w, dtype=np.float64), np.nan)
    out[..., 1] = np.where(ok, v - np.arange(h, dtype=np.float64)[:, None], np.nan)
    return out


def textured(gray: np.ndarray, min_eig: float) -> np.ndarray:
    """(H,W) bool: the structure tensor's smaller eigenvalue (5x5 window, grey levels / 255)
    is >= min_eig, i.e. the flow there is constrained in both directions."""
    check_array("texture gray", gray, (None, None), np.uint8)
    e = cv2.cornerMinEigenVal(gray.astype(np.float32) / 255.0, 5, 3)
    return e >= min_eig


@functools.lru_cache(maxsize=4)
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) pixel coordinates (H,W) float32 each, read-only (shared between calls)."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xx.flags.writeable = yy.flags.writeable = False
    return xx, yy


def forward_backward_error(flow_fwd: np.ndarray, flow_bwd: np.ndarray) -> np.ndarray:
    """(H,W) float32 |f(x) + b(x + f(x))| px for flows f (cur -> ref) and b (ref -> cur), both
    (H,W,2); NaN where x + f(x) leaves the image. A consistent flow comes back to where it
    started; DIS on fine repetitive texture (gravel, a plaid shirt's pattern beside a moving
    edge) locks onto a wrong match in one direction only, and disocclusions have no true
    match at all: both show as a large error."""
    check_array("flow_fwd", flow_fwd, (None, None, 2), np.float32)
    check_array("flow_bwd", flow_bwd, (flow_fwd.shape[0], flow_fwd.shape[1], 2), np.float32)
    h, w = flow_fwd.shape[:2]
    xx, yy = _pixel_grid(h, w)
    back = cv2.remap(flow_bwd, xx + flow_fwd[..., 0], yy + flow_fwd[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=(np.nan, np.nan))
    s = flow_fwd + back
    return _norm(s[..., 0], s[..., 1]).astype(np.float32, copy=False)


def _norm(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """sqrt(x^2 + y^2) elementwise (NaN stays NaN). Not np.hypot: its overflow-safe scaling costs
    several times as much, and flow components are a few hundred px at most."""
    out = np.multiply(x, x)
    out += y * y
    return np.sqrt(out, out=out)


def flow_residual_px(gray_cur: np.ndarray, gray_ref: np.ndarray, depth_cur_m: np.ndarray,
                     T_ref_cur: np.ndarray, K: np.ndarray, min_eig: float,
                     debias: bool = True, fb_max_px: float = 0.0, proj=None,
                     dis: DisSettings = DisSettings(), from_prediction: bool = True,
                     fb_rel: float = 0.0) -> np.ndarray:
    """(H,W) float32 magnitude (px, at this resolution) of observed minus predicted flow from the
    current to the reference frame; NaN where undecidable (no depth, out of view, no texture,
    and with fb_max_px > 0 a forward-backward error above fb_max_px + fb_rel x that magnitude
    before debiasing: forward_backward_error; a patch of a moving object comes back less
    exactly than one of the static scene, a wrong match on fine texture misses by a period).
    debias removes the median residual vector first (tracked-pose error is a near-uniform shift).
    from_prediction: the flow starts from the predicted one (forward; its negative backward),
    not from zero: on a periodic texture (a brick wall) DIS from zero takes the match one
    period off whenever the camera's motion is over half a period, consistently both ways, so
    the forward-backward check passes it and the static wall "moves" by a period."""
    check_image_pair("flow gray/depth", gray_cur, depth_cur_m)
    check_array("flow depth_cur_m", depth_cur_m, (None, None), np.float32)
    if proj is None:
        proj = project_depth_dense(depth_cur_m, T_ref_cur, K)
    init = init_back = pred = None
    if from_prediction or (fb_max_px > 0 and fb_rel > 0):
        pred = predicted_flow(depth_cur_m, T_ref_cur, K, proj)
    if from_prediction:
        init = np.nan_to_num(pred, nan=0.0)
        init_back = -init
    obs = dense_flow(gray_cur, gray_ref, dis, init)
    u, v, z = proj
    ok = textured(gray_cur, min_eig)
    if fb_max_px > 0:
        tol = np.float32(fb_max_px)
        if fb_rel > 0:  # NaN where nothing is predicted (no depth, out of view): undecidable anyway
            own = obs - pred
            tol = tol + np.float32(fb_rel) * _norm(own[..., 0], own[..., 1])
        with np.errstate(invalid="ignore"):  # NaN (left the image) compares False
            ok &= forward_backward_error(obs, dense_flow(gray_ref, gray_cur, dis, init_back)) <= tol
    # Observed minus predicted flow, the decidable pixels (depth, in view) and the debias median
    # in one pass (motion_kernels.flow_residual)
    return flow_residual(obs, u, v, z, ok, DEBIAS_MAX_PX, DEBIAS_MIN_PIXELS, debias)


def flow_moving(residual_px: np.ndarray, thr_px: float, window_px: int = 9,
                min_decided: float = 0.2, min_vote: float = 0.5) -> np.ndarray:
    """(H,W) bool moving pixels from a flow residual (NaN = undecidable) by a local vote: in the
    window around a pixel, at least min_decided of the pixels have a verdict and at least
    min_vote of those exceed thr_px. Texture gating leaves the verdicts sparse on an object's
    face; the vote fills it in, and a lone outlier (an occlusion edge pixel) does not pass."""
    check_array("flow residual_px", residual_px, (None, None), np.float32)
    decided = np.isfinite(residual_px).astype(np.float32)
    with np.errstate(invalid="ignore"):  # NaN (undecided) compares False: no vote above
        above = (residual_px > thr_px).astype(np.float32)
    k = (int(window_px), int(window_px))
    n_dec = cv2.boxFilter(decided, -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
    n_above = cv2.boxFilter(above, -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
    return (n_dec >= min_decided) & (n_above >= min_vote * np.maximum(n_dec, 1e-6))
