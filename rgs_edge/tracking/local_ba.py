"""Windowed local bundle adjustment over the newest keyframes (own Levenberg-Marquardt + Schur).

Unknowns: the window's keyframe poses (left twists on their current T_cw) and the points they
observe; keyframes outside the window that see those points enter fixed, as in ORB-SLAM's
LocalBundleAdjustment (if there are none, the window's oldest keyframe fixes the gauge).
Residuals are pose_opt's whitened reprojection + virtual-disparity terms with a Huber kernel,
analytic Jacobians. Solver: LM on the Schur complement; the per-observation passes (cost,
normal equations) compiled with numba (ba_kernels.py), the reduced system in numpy. scipy's least_squares
('trf' + 'lsmr', sparse analytic Jacobian) was tried first and took ~1 s per keyframe on this
CPU (lsmr needs hundreds of iterations on BA's conditioning); the Schur LM takes tens of ms.
No g2o/GTSAM: no extra native dependency to build on the Jetson for a problem this small.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from rgs_edge.core.geometry import se3_exp
from rgs_edge.tracking import ba_kernels, guards
from rgs_edge.tracking.config import TrackerConfig
from rgs_edge.tracking.local_map import KeyframeData, MapPoints, alive_indices
from rgs_edge.tracking.pose_opt import Observations, _jacobian, _residuals

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BAProblem:
    """T_cw0 (C,4,4) initial poses; free (C,) bool; p_w0 (P,3); per observation (O,):
    cam (O,) int, pt (O,) int, uv (O,2), depth_m (O,) (0 = none), inv_sigma (O,)."""

    T_cw0: np.ndarray
    free: np.ndarray
    p_w0: np.ndarray
    cam: np.ndarray
    pt: np.ndarray
    uv: np.ndarray
    depth_m: np.ndarray
    inv_sigma: np.ndarray


def _linearise(T: np.ndarray, p_w: np.ndarray, prob: BAProblem, K: np.ndarray, bf: float):
    """-> whitened residuals r (O,3), d r / d twist (O,3,6), d r / d p_w (O,3,3)."""
    T_o = np.take(T, prob.cam, axis=0)  # take: far cheaper than fancy indexing of (C,4,4)
    R, t = T_o[:, :3, :3], T_o[:, :3, 3]
    p_cam = np.einsum("oij,oj->oi", R, np.take(p_w, prob.pt, axis=0)) + t
    # pose_opt's residuals take world points and one pose; every row has its own pose here, so
    # feed camera points with an identity pose.
    obs = Observations(p_cam, prob.uv, prob.depth_m, prob.inv_sigma)
    _, r, has_d, _ = _residuals(np.eye(4), obs, K, bf)
    J_x = _jacobian(p_cam, K, bf, has_d, prob.inv_sigma)
    J_p = J_x[:, :, :3] @ R  # d p_cam / d p_w = R
    return r, J_x, J_p


def _robust_cost(r: np.ndarray, delta: np.ndarray) -> tuple[float, np.ndarray]:
    """Huber cost of whitened residuals (O,3) per observation and its IRLS weights (O,)."""
    e = np.sqrt((r**2).sum(1))
    w = np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-12))
    cost = np.where(e <= delta, e**2, 2 * delta * e - delta**2)
    return float(cost.sum()), w


def solve_ba(prob: BAProblem, K: np.ndarray, bf: float, delta: np.ndarray, iterations: int,
             converged_rel: float = 0.0):
    """Levenberg-Marquardt with the Schur complement on the (few) poses.

    Each observation touches one pose and one point, so H_pp is 3x3 block-diagonal (inverted
    block by block). The free poses' coupling to the points, H_cp, is held dense as a
    (6 nf, 3 P) matrix (nf <= the window, a few thousand points: well under a MB), so the
    reduced camera system S = H_cc - H_cp H_pp^-1 H_cp^T is one matrix product instead of a
    sum over every pair of observations of the same point. The observation passes are
    ba_kernels' (compiled, GIL released).
    delta (O,) Huber thresholds. Stops after `iterations` accepted steps, or earlier once a
    step changes nothing (|dp| < 1e-6 m and |dc| < 1e-7) or lowers the robust cost by less
    than the share converged_rel of it (0 = never on that test).
    -> (T_cw (C,4,4), p_w (P,3), whitened chi2 per observation (O,)).
    """
    T, p_w = prob.T_cw0.copy(), prob.p_w0.copy()
    C, P = T.shape[0], p_w.shape[0]
    free = np.flatnonzero(prob.free)
    fpos = np.full(C, -1, np.int64)
    fpos[free] = np.arange(free.size)
    nf = free.size
    # the observation passes run compiled (ba_kernels.py); contiguous typed inputs once per solve
    cam, pt = (np.ascontiguousarray(a, np.int64) for a in (prob.cam, prob.pt))
    uv, depth, inv_sigma, dlt = (np.ascontiguousarray(a, np.float64)
                                 for a in (prob.uv, prob.depth_m, prob.inv_sigma, delta))
    Kf = np.ascontiguousarray(K, np.float64)
    bf = float(bf)
    obs = (cam, pt, uv, depth, inv_sigma, Kf, bf, dlt)
    chi2, chi2_new = np.empty(cam.size), np.empty(cam.size)
    cost = ba_kernels.robust_cost(T, p_w, *obs, chi2)
    lam = 1e-3
    eye3, eye6 = np.eye(3), np.eye(6)
    H_pp, g_p = np.empty((P, 3, 3)), np.empty((P, 3))
    H_cc, g_c, W = np.empty((nf, 6, 6)), np.empty((nf, 6)), np.empty((6 * nf, 3 * P))
    for _ in range(iterations):
        for a in (H_pp, g_p, H_cc, g_c, W):
            a.fill(0.0)
        ba_kernels.normal_equations(T, p_w, *obs, fpos, H_pp, g_p, H_cc, g_c, W)  # W = H_cp (6nf, 3P)
        cost_before = cost
        while True:
            Hpp_d = H_pp + lam * np.einsum("pii->pi", H_pp)[:, :, None] * eye3 + 1e-9 * eye3
            Hpp_inv = np.linalg.inv(Hpp_d)
            dc = np.zeros((nf, 6))
            if nf:
                # Y = H_cp H_pp^-1: the block-diagonal inverse applied point by point
                Y = np.einsum("kpj,pjl->kpl", W.reshape(6 * nf, P, 3), Hpp_inv, optimize=True).reshape(6 * nf, 3 * P)
                S = -(Y @ W.T)
                Hcc_d = H_cc + lam * np.einsum("cii->ci", H_cc)[:, :, None] * eye6
                for j in range(nf):
                    S[6 * j:6 * j + 6, 6 * j:6 * j + 6] += Hcc_d[j]
                b = -(g_c.ravel() - Y @ g_p.ravel())
                try:
                    dc = np.linalg.solve(S + 1e-9 * np.eye(6 * nf), b).reshape(nf, 6)
                except np.linalg.LinAlgError:
                    return T, p_w, chi2
                rhs = -g_p - (W.T @ dc.ravel()).reshape(P, 3)
            else:
                rhs = -g_p
            dp = (Hpp_inv @ rhs[:, :, None])[:, :, 0]
            T_new = T.copy()
            for j, c in enumerate(free):
                T_new[c] = se3_exp(dc[j]) @ T[c]
            p_new = p_w + dp
            cost_new = ba_kernels.robust_cost(T_new, p_new, *obs, chi2_new)
            if cost_new < cost:
                T, p_w, cost = T_new, p_new, cost_new
                chi2, chi2_new = chi2_new, chi2
                lam = max(lam / 3.0, 1e-7)
                break
            lam *= 4.0
            if lam > 1e4:
                return T, p_w, chi2
        if np.abs(dp).max(initial=0) < 1e-6 and np.abs(dc).max(initial=0) < 1e-7:
            break
        if cost_before - cost < converged_rel * cost_before:
            break
    return T, p_w, chi2


@dataclass(frozen=True, slots=True)
class LocalBAJob:
    """A window problem cut from the map (copies only: solving it touches no map state, so it
    can run on another thread while the tracker goes on).

    prob: the problem; cams (C,) keyframe indices of prob's cameras; point_ids (P,) map ids of
    prob's points; kp (O,) keypoint index of each observation in its keyframe; pid (O,) its map
    point id; thr (O,) chi-square bound; bf virtual-stereo focal * baseline; iterations and
    converged_rel: solve_ba's stopping rule."""

    prob: BAProblem
    cams: np.ndarray
    point_ids: np.ndarray
    kp: np.ndarray
    pid: np.ndarray
    thr: np.ndarray
    bf: float
    iterations: int
    converged_rel: float = 0.0


@dataclass(frozen=True, slots=True)
class LocalBAResult:
    """T_cw (C,4,4), p_w (P,3), chi2 (O,) of a solved LocalBAJob."""

    T_cw: np.ndarray
    p_w: np.ndarray
    chi2: np.ndarray


def build_local_ba(kfs: list[KeyframeData], points: MapPoints, K: np.ndarray, cfg: TrackerConfig) -> LocalBAJob | None:
    """The window problem of the newest keyframes (None: nothing to optimise)."""
    cb = cfg.local_ba
    alive = alive_indices(kfs).tolist()  # culled keyframes are neither optimised nor fixed
    win = alive[-cb.window_kfs:]
    if not win:
        return None
    local_ids = np.unique(np.concatenate([kfs[i].point_ids for i in win]))
    local_ids = local_ids[local_ids >= 0]
    local_ids = local_ids[points.good[local_ids]]
    if local_ids.size == 0:
        return None
    is_local = np.zeros(points.n, bool)  # one lookup table instead of an isin per keyframe
    is_local[local_ids] = True
    fixed: list[int] = []
    for i in reversed(alive[: len(alive) - len(win)]):
        if len(fixed) >= cb.max_fixed_kfs:
            break
        pid = kfs[i].point_ids
        if is_local[pid[pid >= 0]].any():
            fixed.append(i)
    cams = fixed[::-1] + win
    free = np.array([c in win for c in cams])
    if not fixed:
        free[0] = False  # gauge: the oldest window keyframe stays put
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("cam", "kp", "pid", "uv", "depth", "octave")}
    for ci, k in enumerate(cams):
        pid = kfs[k].point_ids
        kp = np.flatnonzero(pid >= 0)
        kp = kp[is_local[pid[kp]]]
        f = kfs[k].feats
        for name, val in (("cam", np.full(kp.size, ci)), ("kp", kp), ("pid", pid[kp]),
                          ("uv", f.uv[kp]), ("depth", f.depth_m[kp]), ("octave", f.octave[kp])):
            cols[name].append(val)
    cam, kp, pid, uv, depth, octave = (np.concatenate(cols[n]) for n in ("cam", "kp", "pid", "uv", "depth", "octave"))
    uniq, pt, counts = np.unique(pid, return_inverse=True, return_counts=True)
    keep = counts[pt] >= cb.min_point_obs
    if keep.sum() < 20:
        return None
    uniq_keep = np.flatnonzero(counts >= cb.min_point_obs)
    remap = np.full(uniq.size, -1)
    remap[uniq_keep] = np.arange(uniq_keep.size)
    cam, kp, pid, uv, depth, octave = cam[keep], kp[keep], pid[keep], uv[keep], depth[keep], octave[keep]
    pt = remap[pt[keep]]
    cams_a = np.array(cams, np.int64)
    prob = BAProblem(np.stack([kfs[c].T_cw for c in cams]), free, points.p_w[uniq[uniq_keep]].copy(), cam, pt,
                     uv, depth, 1.0 / cfg.features.scale_factor ** octave)
    thr = np.where(depth > 0, cfg.pose.chi2_rgbd, cfg.pose.chi2_mono)
    return LocalBAJob(prob, cams_a, uniq[uniq_keep], kp, pid, thr, K[0, 0] * cfg.pose.virtual_baseline_m,
                      cb.iterations, cb.converged_rel)


def job_problem(job: LocalBAJob) -> str | None:
    """Why a job must not reach the solver (non-finite or non-rigid inputs), None when it may."""
    pr = job.prob
    return (guards.rigid_problem(pr.T_cw0, "local BA poses") or guards.points_problem(pr.p_w0, "local BA points")
            or (None if guards.all_finite(pr.uv, pr.depth_m, pr.inv_sigma) else "local BA: non-finite observations"))


def result_problem(res: LocalBAResult | None) -> str | None:
    """Why a solved job must not reach the map, None when it may."""
    if res is None:
        return "local BA: the solver failed (singular system)"
    return guards.rigid_problem(res.T_cw, "local BA poses") or guards.points_problem(res.p_w, "local BA points")


def solve_local_ba(job: LocalBAJob, K: np.ndarray) -> LocalBAResult | None:
    """Pure: solve a job (any thread). None when its input is unusable or the solver fails
    (see job_problem / result_problem: the caller skips and counts it)."""
    if job_problem(job) is not None:
        return None
    try:
        with np.errstate(all="ignore"):  # a diverging step is caught by result_problem, not warned
            T, p_w, chi2 = solve_ba(job.prob, K, job.bf, np.sqrt(job.thr), job.iterations, job.converged_rel)
    except np.linalg.LinAlgError:
        return None
    return LocalBAResult(T, p_w, chi2)


def apply_local_ba(job: LocalBAJob, res: LocalBAResult, kfs: list[KeyframeData], points: MapPoints) -> int:
    """Write a solved job back: free keyframe poses, point positions, and erase outlier
    observations (only where the keyframe still holds that point: a job solved on another
    thread may come back after a merge re-linked the keypoint). Returns the outliers erased."""
    for ci, k in enumerate(job.cams):
        if job.prob.free[ci]:
            kfs[k].T_cw = res.T_cw[ci]
    points.p_w[job.point_ids] = res.p_w
    bad = np.flatnonzero(res.chi2 > job.thr)
    n_erased = 0
    for o in bad:  # erase outlier observations (few)
        kf = kfs[job.cams[job.prob.cam[o]]]
        if kf.culled:  # culled while the job was solved on the worker: nothing to erase
            continue
        if kf.point_ids[job.kp[o]] == job.pid[o]:
            kf.point_ids[job.kp[o]] = -1
            points.n_kf_obs[job.pid[o]] -= 1
            n_erased += 1
    log.debug("local BA: %d cams (%d free), %d points, %d obs, %d outliers erased", job.cams.size,
              int(job.prob.free.sum()), job.point_ids.size, job.prob.cam.size, n_erased)
    return n_erased


def run_local_ba(kfs: list[KeyframeData], points: MapPoints, K: np.ndarray, cfg: TrackerConfig) -> int:
    """Build the window problem from the newest keyframes, solve, write poses/points back and
    drop outlier observations (inline). Returns the number of observations used (0 = nothing,
    -1 = refused by the guards: the map is unchanged)."""
    job = build_local_ba(kfs, points, K, cfg)
    if job is None:
        return 0
    res = solve_local_ba(job, K)
    why = job_problem(job) or result_problem(res)
    if why is not None:
        log.warning("local BA skipped: %s (map unchanged)", why)
        return -1
    apply_local_ba(job, res, kfs, points)
    return int(job.prob.cam.size)
