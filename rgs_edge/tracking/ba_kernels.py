"""Local BA's per-observation passes, compiled (numba, no GIL held): robust cost, and the normal
equations of the Schur-complement LM in local_ba.py.

Each pass walks the observations once, computing the whitened residual (reprojection u, v and
the virtual-stereo disparity bf/z, pose_opt's model) and its Jacobians in registers, and adds
its blocks straight into H_pp / g_p (per point), H_cc / g_c (per free pose) and the dense H_cp.
The numpy formulation built (O,3,6), (O,6,6) ... arrays for the same sums and spent most of a
solve moving them through memory. Same arithmetic as pose_opt._residuals / _jacobian and
local_ba's Huber weights; the sums only run in another order.
"""

from __future__ import annotations

import numba
import numpy as np

_JIT = dict(nogil=True, cache=True, error_model="numpy", boundscheck=False)


@numba.njit(inline="always")
def _residual(T, p_w, c, q, uv, depth, inv_sigma, K, bf, o, out_pc, out_r):
    """Whitened residual of observation o (camera c, point q) into out_r (3,), camera point into
    out_pc (3,). Returns has_depth."""
    for i in range(3):
        out_pc[i] = T[c, i, 0] * p_w[q, 0] + T[c, i, 1] * p_w[q, 1] + T[c, i, 2] * p_w[q, 2] + T[c, i, 3]
    z = out_pc[2]
    zs = z if z > 1e-3 else 1.0
    s = inv_sigma[o]
    out_r[0] = (K[0, 0] * out_pc[0] / zs + K[0, 2] - uv[o, 0]) * s
    out_r[1] = (K[1, 1] * out_pc[1] / zs + K[1, 2] - uv[o, 1]) * s
    has_d = depth[o] > 0
    out_r[2] = (bf / zs - bf / depth[o]) * s if has_d else 0.0
    return has_d


@numba.njit(inline="always")
def _huber(e2, delta):
    """(cost, IRLS weight) of a squared whitened error e2 at threshold delta."""
    e = np.sqrt(e2)
    if e <= delta:
        return e2, 1.0
    return 2.0 * delta * e - delta * delta, delta / max(e, 1e-12)


@numba.njit(**_JIT)
def robust_cost(T, p_w, cam, pt, uv, depth, inv_sigma, K, bf, delta, chi2_out):
    """Huber cost of every observation at poses T (C,4,4) and points p_w (P,3); the whitened
    squared error of each goes to chi2_out (O,). -> total cost."""
    pc = np.empty(3)
    r = np.empty(3)
    total = 0.0
    for o in range(cam.size):
        _residual(T, p_w, cam[o], pt[o], uv, depth, inv_sigma, K, bf, o, pc, r)
        e2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        chi2_out[o] = e2
        total += _huber(e2, delta[o])[0]
    return total


@numba.njit(**_JIT)
def normal_equations(T, p_w, cam, pt, uv, depth, inv_sigma, K, bf, delta, fpos,
                     H_pp, g_p, H_cc, g_c, W):
    """IRLS normal equations at (T, p_w), written into the zeroed outputs: H_pp (P,3,3), g_p
    (P,3) over every observation; H_cc (nf,6,6), g_c (nf,6) and H_cp as W (6 nf, 3 P) over the
    observations of free poses (fpos (C,): a pose's index among the free ones, -1 = fixed)."""
    pc = np.empty(3)
    r = np.empty(3)
    Jx = np.zeros((3, 6))
    Jp = np.empty((3, 3))
    fx, fy = K[0, 0], K[1, 1]
    for o in range(cam.size):
        c, q = cam[o], pt[o]
        has_d = _residual(T, p_w, c, q, uv, depth, inv_sigma, K, bf, o, pc, r)
        w = _huber(r[0] * r[0] + r[1] * r[1] + r[2] * r[2], delta[o])[1]
        px, py, pz = pc[0], pc[1], pc[2]
        iz = 1.0 / (pz if pz > 1e-3 else 1.0)
        a = fx * iz
        cc = -a * px * iz
        b = fy * iz
        e = -b * py * iz
        g = -bf * iz * iz if has_d else 0.0
        s = inv_sigma[o]
        # d r / d twist (rho, phi) for T_cw <- exp(twist) T_cw, as pose_opt._jacobian
        Jx[0, 0], Jx[0, 1], Jx[0, 2] = a * s, 0.0, cc * s
        Jx[0, 3], Jx[0, 4], Jx[0, 5] = cc * py * s, (a * pz - cc * px) * s, -a * py * s
        Jx[1, 0], Jx[1, 1], Jx[1, 2] = 0.0, b * s, e * s
        Jx[1, 3], Jx[1, 4], Jx[1, 5] = (e * py - b * pz) * s, -e * px * s, b * px * s
        Jx[2, 0], Jx[2, 1], Jx[2, 2] = 0.0, 0.0, g * s
        Jx[2, 3], Jx[2, 4], Jx[2, 5] = g * py * s, -g * px * s, 0.0
        # d r / d p_w = (d r / d p_c) R
        for i in range(3):
            for j in range(3):
                Jp[i, j] = Jx[i, 0] * T[c, 0, j] + Jx[i, 1] * T[c, 1, j] + Jx[i, 2] * T[c, 2, j]
        for i in range(3):
            g_p[q, i] += w * (Jp[0, i] * r[0] + Jp[1, i] * r[1] + Jp[2, i] * r[2])
            for j in range(3):
                H_pp[q, i, j] += w * (Jp[0, i] * Jp[0, j] + Jp[1, i] * Jp[1, j] + Jp[2, i] * Jp[2, j])
        f = fpos[c]
        if f < 0:
            continue
        for i in range(6):
            g_c[f, i] += w * (Jx[0, i] * r[0] + Jx[1, i] * r[1] + Jx[2, i] * r[2])
            for j in range(6):
                H_cc[f, i, j] += w * (Jx[0, i] * Jx[0, j] + Jx[1, i] * Jx[1, j] + Jx[2, i] * Jx[2, j])
            for j in range(3):
                W[6 * f + i, 3 * q + j] += w * (Jx[0, i] * Jp[0, j] + Jx[1, i] * Jp[1, j] + Jx[2, i] * Jp[2, j])


def warm() -> None:
    """Compile (first run) or load from numba's cache both passes on a one-observation problem,
    so the first keyframe's BA does not stall the tracker for the compile (called when a tracker
    with local BA is built, before the service reports READY)."""
    T = np.eye(4)[None].copy()
    p_w = np.array([[0.0, 0.0, 2.0]])
    cam, pt = np.zeros(1, np.int64), np.zeros(1, np.int64)
    uv, depth, inv_sigma = np.array([[1.0, 1.0]]), np.array([2.0]), np.ones(1)
    K = np.array([[500.0, 0.0, 1.0], [0.0, 500.0, 1.0], [0.0, 0.0, 1.0]])
    delta, fpos = np.ones(1), np.zeros(1, np.int64)
    robust_cost(T, p_w, cam, pt, uv, depth, inv_sigma, K, 40.0, delta, np.empty(1))
    normal_equations(T, p_w, cam, pt, uv, depth, inv_sigma, K, 40.0, delta, fpos,
                     np.zeros((1, 3, 3)), np.zeros((1, 3)), np.zeros((1, 6, 6)), np.zeros((1, 6)),
                     np.zeros((6, 3)))
