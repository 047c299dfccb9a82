"""Camera pose from 3D map points and their keypoints: PnP-RANSAC, then a robust refinement.

The refinement is Gauss-Newton on SE(3) (left perturbation of T_cw) with a Huber kernel on the
whitened residual of each observation: reprojection (u, v) and, where the keypoint has depth,
a virtual-stereo disparity residual bf/z (ORB-SLAM's RGB-D trick: depth noise grows with z^2,
disparity noise does not, so far points weigh less without a per-point model). Observations
are re-classified as in/outliers by chi-square after every round, as ORB-SLAM does.

An optional motion prior (MotionPrior) adds the deviation from the motion model's prediction as
one more whitened residual. Where the matches pin the pose (points spread over the view) it
weighs nothing next to them; where they leave a direction loose (the static scene reduced to a
narrow strip between people) it holds that direction at the prediction instead of letting a few
matches on an unmasked moving object, or noise, slide the pose centimetres along it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.geometry import invert_T, make_T, se3_exp, se3_log
from rgs_edge.tracking.config import PoseConfig


@dataclass(frozen=True, slots=True)
class Observations:
    """N observations of map points in one frame.

    p_w (N,3) world points; uv (N,2) keypoint px; depth_m (N,) keypoint depth, 0 = none;
    inv_sigma (N,) 1 / (scale_factor ** octave), the whitening of a level-o keypoint.
    """

    p_w: np.ndarray
    uv: np.ndarray
    depth_m: np.ndarray
    inv_sigma: np.ndarray


@dataclass(frozen=True, slots=True)
class MotionPrior:
    """The motion model's pose, as its inverse T_wc_pred (4,4), and the information (6,) of the
    deviation twist (rho m, phi rad) log(T_cw T_wc_pred) of a pose T_cw against it: 1 / sigma^2
    in chi-square units of the whitened residuals."""

    T_wc_pred: np.ndarray
    info: np.ndarray

    @staticmethod
    def of(T_cw_pred: np.ndarray, sigma_m: float, sigma_deg: float) -> "MotionPrior":
        s = np.array([sigma_m] * 3 + [np.radians(sigma_deg)] * 3, np.float64)
        return MotionPrior(invert_T(T_cw_pred), 1.0 / (s * s))


def pnp_ransac(p_w: np.ndarray, uv: np.ndarray, K: np.ndarray, cfg: PoseConfig,
               T_cw_guess: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray]:
    """PnP-RANSAC. p_w (N,3), uv (N,2), K (3,3) -> (T_cw (4,4) or None, inliers (N,) bool)."""
    n = p_w.shape[0]
    inl = np.zeros(n, bool)
    if n < 6 or not (np.isfinite(p_w).all() and np.isfinite(uv).all()):
        return None, inl  # non-finite input never reaches OpenCV (the map guards keep it out)
    ok, rvec, tvec, idx = cv2.solvePnPRansac(
        p_w.astype(np.float64), uv.astype(np.float64), K, None,
        iterationsCount=cfg.ransac_iterations, reprojectionError=cfg.ransac_reproj_px,
        confidence=cfg.ransac_confidence, flags=cv2.SOLVEPNP_EPNP)
    if not ok or idx is None or len(idx) < 6:
        return None, inl
    if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
        return None, inl
    inl[idx.ravel()] = True
    R, _ = cv2.Rodrigues(rvec)
    return make_T(R, tvec.ravel()), inl


def _sq_norm3(r: np.ndarray) -> np.ndarray:
    """(N,3) -> (N,) squared norms (explicit adds: numpy's sum over a length-3 axis is slower)."""
    return r[:, 0] * r[:, 0] + r[:, 1] * r[:, 1] + r[:, 2] * r[:, 2]


def _residuals(T_cw: np.ndarray, obs: Observations, K: np.ndarray, bf: float):
    """-> (p_c (N,3), whitened residuals (N,3), has_depth (N,) bool, in_front (N,) bool)."""
    p_c = obs.p_w @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = p_c[:, 2]
    front = z > 1e-3
    zs = np.where(front, z, 1.0)
    has_d = obs.depth_m > 0
    r = np.empty((z.size, 3))
    r[:, 0] = K[0, 0] * p_c[:, 0] / zs + K[0, 2] - obs.uv[:, 0]
    r[:, 1] = K[1, 1] * p_c[:, 1] / zs + K[1, 2] - obs.uv[:, 1]
    r[:, 2] = np.where(has_d, bf / zs - bf / np.where(has_d, obs.depth_m, 1.0), 0.0)
    return p_c, r * obs.inv_sigma[:, None], has_d, front


def _jacobian(p_c: np.ndarray, K: np.ndarray, bf: float, has_d: np.ndarray, inv_sigma: np.ndarray):
    """Whitened d residual / d twist (N,3,6) for T_cw <- exp(twist) T_cw, twist = (rho, phi).

    Closed form of d r / d p_c (rows: u, v, disparity) times d p_c / d twist = [I, -hat(p_c)],
    written out per entry: the batched (N,3,3) products it replaces cost ~5x more in numpy
    (it runs ~10 times per frame in refine_pose and per iteration of local BA).
    """
    px, py, pz = p_c[:, 0], p_c[:, 1], p_c[:, 2]
    iz = 1.0 / np.where(pz > 1e-3, pz, 1.0)
    a = K[0, 0] * iz  # du/dx
    c = -a * px * iz  # du/dz
    b = K[1, 1] * iz  # dv/dy
    e = -b * py * iz  # dv/dz
    g = np.where(has_d, -bf * iz * iz, 0.0)  # d disparity / dz
    J = np.zeros((p_c.shape[0], 3, 6))
    J[:, 0, 0], J[:, 0, 2] = a, c
    J[:, 0, 3], J[:, 0, 4], J[:, 0, 5] = c * py, a * pz - c * px, -a * py
    J[:, 1, 1], J[:, 1, 2] = b, e
    J[:, 1, 3], J[:, 1, 4], J[:, 1, 5] = e * py - b * pz, -e * px, b * px
    J[:, 2, 2] = g
    J[:, 2, 3], J[:, 2, 4] = g * py, -g * px
    J *= inv_sigma[:, None, None]
    return J


def chi2_of(T_cw: np.ndarray, obs: Observations, K: np.ndarray, bf: float):
    """Whitened squared error (N,) and has_depth (N,); points behind the camera get inf."""
    _, r, has_d, front = _residuals(T_cw, obs, K, bf)
    return np.where(front, _sq_norm3(r), np.inf), has_d


def refine_pose(T_cw: np.ndarray, obs: Observations, K: np.ndarray, cfg: PoseConfig,
                inliers: np.ndarray | None = None, prior: MotionPrior | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Robust Gauss-Newton refinement of T_cw (4,4), with the motion prior's residual when
    given. Returns (T_cw, inliers (N,) bool)."""
    n = obs.p_w.shape[0]
    inl = np.ones(n, bool) if inliers is None else inliers.copy()
    bf = K[0, 0] * cfg.virtual_baseline_m
    thr = np.where(obs.depth_m > 0, cfg.chi2_rgbd, cfg.chi2_mono)
    delta = np.sqrt(thr)
    T = T_cw.copy()
    for _ in range(cfg.rounds):
        if inl.sum() < 6:
            break
        converged = False
        # iterate on this round's inliers only (outliers have zero weight until re-classified)
        sel = np.flatnonzero(inl)
        sub = Observations(np.take(obs.p_w, sel, axis=0), np.take(obs.uv, sel, axis=0), obs.depth_m[sel],
                           obs.inv_sigma[sel])
        delta_s = delta[sel]
        for _ in range(cfg.iterations):
            p_c, r, has_d, front = _residuals(T, sub, K, bf)
            e = np.sqrt(_sq_norm3(r))
            w = np.where(e <= delta_s, 1.0, delta_s / np.maximum(e, 1e-12)) * front  # Huber IRLS weight
            sw = np.sqrt(w)
            Jw = _jacobian(p_c, K, bf, has_d, sub.inv_sigma * sw).reshape(-1, 6)
            H = Jw.T @ Jw
            g = Jw.T @ (r * sw[:, None]).reshape(-1)
            if prior is not None:
                # residual log(exp(dx) T T_pred^-1) ~ dx + log(T T_pred^-1): Jacobian I (first order)
                H[np.diag_indices(6)] += prior.info
                g += prior.info * se3_log(T @ prior.T_wc_pred)
            try:
                dx = -np.linalg.solve(H + 1e-9 * np.eye(6), g)
            except np.linalg.LinAlgError:
                break
            T = se3_exp(dx) @ T
            if np.linalg.norm(dx) < cfg.converged_twist:
                converged = True
                break
        chi2, _ = chi2_of(T, obs, K, bf)
        new_inl = chi2 <= thr
        if converged and np.array_equal(new_inl, inl):
            break  # same inlier set at a converged pose: another round would repeat this one
        inl = new_inl
    return T, inl


def refine_best_start(starts: list[tuple[np.ndarray, np.ndarray | None]], obs: Observations, K: np.ndarray,
                      cfg: PoseConfig, prior: MotionPrior | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refine from every (T_cw (4,4), inliers (N,) bool or None) start; keep the most inliers.

    Why: EPnP-RANSAC scores hypotheses by reprojection alone at ransac_reproj_px, so a few
    consistent matches on an unmasked part of a person can pull it several cm off along the
    poorly constrained direction, and the refinement started there settles in that basin with
    fewer RGB-D inliers than the one started at the motion prediction (demo people sequence,
    frame 144: 510 vs 527 inliers, 6.5 vs 0.5 cm error). Ties keep the earlier start.
    """
    best: tuple[np.ndarray, np.ndarray] | None = None
    for T0, inl0 in starts:
        with np.errstate(all="ignore"):  # a diverged refinement is dropped below, not warned
            T, inl = refine_pose(T0, obs, K, cfg, inl0, prior)
        if not np.isfinite(T).all():
            T, inl = T0, np.zeros(obs.p_w.shape[0], bool)  # no support: loses against any real start
        if best is None or int(inl.sum()) > int(best[1].sum()):
            best = (T, inl)
    return best
