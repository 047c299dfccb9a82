"""The local BA solver as it was before the dense camera-by-point Schur complement: the reduced
camera system summed over every pair of observations of the same point. Kept for the tests
only, as the reference the faster solver must agree with on fixed problems."""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix

from rgs_edge.core.geometry import se3_exp
from rgs_edge.tracking.local_ba import BAProblem, _linearise, _robust_cost


def _indicator(idx: np.ndarray, n: int) -> csr_matrix:
    """(n, O) 0/1 matrix grouping O observations by idx (O,): built once per solve, reused."""
    return csr_matrix((np.ones(idx.size), (idx, np.arange(idx.size))), shape=(n, idx.size))


def _block_sum(ind: csr_matrix, vals: np.ndarray) -> np.ndarray:
    """Sum per-observation blocks vals (O,...) into the groups of ind (n, O) -> (n,...)."""
    flat = vals.reshape(vals.shape[0], -1)
    return np.asarray(ind @ flat).reshape((ind.shape[0],) + vals.shape[1:])


def _same_point_pairs(pt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (a, b) of observations of the same point, (a, a) included."""
    order = np.argsort(pt, kind="stable")
    ps = pt[order]
    a_l, b_l = [order], [order]
    for d in range(1, int(np.bincount(pt).max())):
        same = ps[d:] == ps[:-d]
        a, b = order[:-d][same], order[d:][same]
        a_l += [a, b]
        b_l += [b, a]
    return np.concatenate(a_l), np.concatenate(b_l)


def solve_ba_pairs(prob: BAProblem, K: np.ndarray, bf: float, delta: np.ndarray, iterations: int):
    """Levenberg-Marquardt with the Schur complement on the (few) poses.

    Each observation touches one pose and one point, so H_pp is 3x3 block-diagonal (inverted
    block by block) and the reduced camera system is a dense (6C x 6C) matrix, C < 20, summed
    over pairs of observations of the same point.
    delta (O,) Huber thresholds. -> (T_cw (C,4,4), p_w (P,3), whitened chi2 per observation (O,)).
    """
    T, p_w = prob.T_cw0.copy(), prob.p_w0.copy()
    C, P = T.shape[0], p_w.shape[0]
    free = np.flatnonzero(prob.free)
    fpos = np.full(C, -1)
    fpos[free] = np.arange(free.size)
    nf = free.size
    fo = np.flatnonzero(fpos[prob.cam] >= 0)  # observations made by a free pose
    fcam = fpos[prob.cam[fo]]
    pa, pb = _same_point_pairs(prob.pt[fo])  # pairs among free observations (indices into fo)
    pair_idx = fcam[pa] * nf + fcam[pb]
    # the grouping matrices depend on the structure only: once per solve, not per use (the
    # sparse constructions were a quarter of the solve)
    I_pt, I_cam, I_pair, I_pt_fo = (_indicator(prob.pt, P), _indicator(fcam, nf),
                                    _indicator(pair_idx, nf * nf), _indicator(prob.pt[fo], P))
    r, J_x, J_p = _linearise(T, p_w, prob, K, bf)
    cost, w = _robust_cost(r, delta)
    lam = 1e-3
    tr = (0, 2, 1)
    for _ in range(iterations):
        JpT_w = J_p.transpose(tr) * w[:, None, None]
        H_pp = _block_sum(I_pt, JpT_w @ J_p)
        g_p = _block_sum(I_pt, (JpT_w @ r[:, :, None])[:, :, 0])
        JxT_w = J_x[fo].transpose(tr) * w[fo, None, None]
        H_cc = _block_sum(I_cam, JxT_w @ J_x[fo])
        g_c = _block_sum(I_cam, (JxT_w @ r[fo, :, None])[:, :, 0])
        B = JxT_w @ J_p[fo]  # (F,6,3) H_cp block of each free observation
        while True:
            Hpp_d = H_pp + lam * np.einsum("pii->pi", H_pp)[:, :, None] * np.eye(3) + 1e-9 * np.eye(3)
            Hpp_inv = np.linalg.inv(Hpp_d)
            dc = np.zeros((nf, 6))
            if nf:
                Y = B @ Hpp_inv[prob.pt[fo]]  # (F,6,3) = H_cp H_pp^-1 per observation
                S = np.zeros((nf, nf, 6, 6))
                S[np.arange(nf), np.arange(nf)] = H_cc + lam * np.einsum("cii->ci", H_cc)[:, :, None] * np.eye(6)
                S -= _block_sum(I_pair, Y[pa] @ B[pb].transpose(tr)).reshape(nf, nf, 6, 6)
                b = -(g_c - _block_sum(I_cam, (Y @ g_p[prob.pt[fo], :, None])[:, :, 0]))
                S2 = S.transpose(0, 2, 1, 3).reshape(6 * nf, 6 * nf)
                try:
                    dc = np.linalg.solve(S2 + 1e-9 * np.eye(6 * nf), b.ravel()).reshape(nf, 6)
                except np.linalg.LinAlgError:
                    return T, p_w, (r**2).sum(1)
                rhs = -g_p - _block_sum(I_pt_fo, (B.transpose(tr) @ dc[fcam, :, None])[:, :, 0])
            else:
                rhs = -g_p
            dp = (Hpp_inv @ rhs[:, :, None])[:, :, 0]
            T_new = T.copy()
            for j, c in enumerate(free):
                T_new[c] = se3_exp(dc[j]) @ T[c]
            p_new = p_w + dp
            r_new, Jx_new, Jp_new = _linearise(T_new, p_new, prob, K, bf)
            cost_new, w_new = _robust_cost(r_new, delta)
            if cost_new < cost:
                T, p_w, r, J_x, J_p, cost, w = T_new, p_new, r_new, Jx_new, Jp_new, cost_new, w_new
                lam = max(lam / 3.0, 1e-7)
                break
            lam *= 4.0
            if lam > 1e4:
                return T, p_w, (r**2).sum(1)
        if np.abs(dp).max(initial=0) < 1e-6 and np.abs(dc).max(initial=0) < 1e-7:
            break
    return T, p_w, (r**2).sum(1)


