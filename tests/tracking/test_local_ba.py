"""Local BA reduces pose and point noise on a synthetic window."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgs_edge.core.geometry import invert_T, make_T, project, se3_exp, so3_exp
from rgs_edge.tracking.local_ba import BAProblem, _linearise, _robust_cost, solve_ba

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def test_solve_ba_reduces_error():
    rng = np.random.default_rng(0)
    n_cam, n_pt = 5, 300
    T_true = np.stack([invert_T(make_T(so3_exp(np.array([0, 0.05 * i, 0])), np.array([0.1 * i, 0, 0])))
                       for i in range(n_cam)])
    p_true = np.column_stack([rng.uniform(-2, 2, n_pt), rng.uniform(-1, 1, n_pt), rng.uniform(2, 5, n_pt)])
    cam, pt, uv, dep = [], [], [], []
    for c in range(n_cam):
        p_c = p_true @ T_true[c, :3, :3].T + T_true[c, :3, 3]
        q, z = project(p_c, K)
        vis = (q[:, 0] > 0) & (q[:, 0] < 640) & (q[:, 1] > 0) & (q[:, 1] < 480)
        idx = np.flatnonzero(vis)
        cam.append(np.full(idx.size, c))
        pt.append(idx)
        uv.append(q[idx] + rng.normal(0, 0.5, (idx.size, 2)))
        dep.append(z[idx] * (1 + rng.normal(0, 0.002, idx.size)))
    cam, pt, uv, dep = map(np.concatenate, (cam, pt, uv, dep))
    uv[:30] += 50.0  # outlier observations
    T0 = T_true.copy()
    for c in range(1, n_cam):
        T0[c] = se3_exp(rng.normal(0, 0.01, 6)) @ T_true[c]
    p0 = p_true + rng.normal(0, 0.02, p_true.shape)
    free = np.arange(n_cam) > 0
    prob = BAProblem(T0, free, p0, cam, pt, uv, dep, np.ones(cam.size))
    bf = 525.0 * 0.25
    T, p, chi2 = solve_ba(prob, K, bf, np.full(cam.size, np.sqrt(7.815)), 10)

    def pose_err(Ts):
        return max(np.linalg.norm((invert_T(Ts[c]) @ T_true[c])[:3, 3]) for c in range(n_cam))

    # the solver reaches (at least) the cost of the true solution: it found the optimum, whatever
    # the noise makes the optimum's error; and the errors shrink well below the start's
    delta = np.full(cam.size, np.sqrt(7.815))
    cost_found = _robust_cost(_linearise(T, p, prob, K, bf)[0], delta)[0]
    cost_truth = _robust_cost(_linearise(T_true, p_true, prob, K, bf)[0], delta)[0]
    assert cost_found <= cost_truth * 1.001
    assert pose_err(T) < 0.5 * pose_err(T0)
    # median: the 30 points with an outlier observation may slide along their ray (depth is weak)
    assert np.median(np.sqrt(((p - p_true) ** 2).sum(1))) < 0.5 * np.median(np.sqrt(((p0 - p_true) ** 2).sum(1)))
    assert np.array_equal(T[0], T0[0])  # the fixed pose stays put
    # an outlier on a point seen by two cameras can be absorbed by that point: most are flagged
    assert (chi2[:30] > 7.815).mean() >= 0.8 and (chi2[30:] <= 7.815).mean() > 0.95


def test_solve_ba_noise_free_is_exact():
    rng = np.random.default_rng(1)
    T_true = np.stack([invert_T(make_T(so3_exp(np.array([0.02 * i, 0.05 * i, 0])), np.array([0.1 * i, 0.02, 0])))
                       for i in range(4)])
    p_true = np.column_stack([rng.uniform(-1, 1, 100), rng.uniform(-1, 1, 100), rng.uniform(2, 4, 100)])
    cam = np.repeat(np.arange(4), 100)
    pt = np.tile(np.arange(100), 4)
    p_c = np.einsum("oij,oj->oi", T_true[cam, :3, :3], p_true[pt]) + T_true[cam, :3, 3]
    uv, z = project(p_c, K)
    T0 = T_true.copy()
    for c in range(1, 4):
        T0[c] = se3_exp(rng.normal(0, 0.01, 6)) @ T_true[c]
    prob = BAProblem(T0, np.arange(4) > 0, p_true + rng.normal(0, 0.01, p_true.shape), cam, pt, uv, z,
                     np.ones(cam.size))
    T, p, chi2 = solve_ba(prob, K, 42.0, np.full(cam.size, 2.8), 20)
    assert np.abs(T - T_true).max() < 1e-6 and np.abs(p - p_true).max() < 1e-6 and chi2.max() < 1e-8


def _noisy_window(seed: int, n_cam: int = 6, n_pt: int = 400, n_fixed: int = 2):
    """A window like local BA's: n_fixed fixed poses then free ones, noisy observations (some with
    no depth), 5 % gross outliers, perturbed free poses and points."""
    rng = np.random.default_rng(seed)
    T_true = np.stack([invert_T(make_T(so3_exp(np.array([0.01 * i, 0.04 * i, 0])), np.array([0.08 * i, 0.01 * i, 0])))
                       for i in range(n_cam)])
    p_true = np.column_stack([rng.uniform(-2, 2, n_pt), rng.uniform(-1.5, 1.5, n_pt), rng.uniform(1.5, 6, n_pt)])
    cam, pt, uv, dep = [], [], [], []
    for c in range(n_cam):
        p_c = p_true @ T_true[c, :3, :3].T + T_true[c, :3, 3]
        q, z = project(p_c, K)
        vis = (q[:, 0] > 0) & (q[:, 0] < 640) & (q[:, 1] > 0) & (q[:, 1] < 480) & (rng.random(n_pt) < 0.8)
        idx = np.flatnonzero(vis)
        cam.append(np.full(idx.size, c))
        pt.append(idx)
        uv.append(q[idx] + rng.normal(0, 0.7, (idx.size, 2)))
        dep.append(np.where(rng.random(idx.size) < 0.85, z[idx] * (1 + rng.normal(0, 0.003, idx.size)), 0.0))
    cam, pt, uv, dep = map(np.concatenate, (cam, pt, uv, dep))
    bad = rng.random(cam.size) < 0.05
    uv[bad] += rng.normal(0, 40.0, (int(bad.sum()), 2))
    free = np.arange(n_cam) >= n_fixed
    T0 = T_true.copy()
    for c in np.flatnonzero(free):
        T0[c] = se3_exp(rng.normal(0, 0.01, 6)) @ T_true[c]
    inv_sigma = 1.0 / 1.3 ** rng.integers(0, 4, cam.size)
    prob = BAProblem(T0, free, p_true + rng.normal(0, 0.02, p_true.shape), cam, pt, uv, dep, inv_sigma)
    delta = np.sqrt(np.where(dep > 0, 7.815, 5.991))
    return prob, delta


@pytest.mark.parametrize("seed,n_fixed", [(3, 2), (4, 1), (5, 0)])
def test_dense_schur_solver_equals_the_pair_sum_solver(seed, n_fixed):
    """The dense camera-by-point Schur complement is the same LM as the per-pair sums it
    replaced: on a fixed problem both take the same steps (all iterations, no early stop)."""
    from tests.tracking.ba_reference import solve_ba_pairs

    prob, delta = _noisy_window(seed, n_fixed=n_fixed)
    if n_fixed == 0:  # the gauge: local BA then holds the oldest window keyframe
        prob = dataclasses.replace(prob, free=np.arange(prob.T_cw0.shape[0]) > 0)
    T_ref, p_ref, chi2_ref = solve_ba_pairs(prob, K, 131.25, delta, 6)
    T, p, chi2 = solve_ba(prob, K, 131.25, delta, 6, converged_rel=0.0)
    assert np.abs(T - T_ref).max() < 1e-9
    assert np.abs(p - p_ref).max() < 1e-8
    assert np.allclose(chi2, chi2_ref, rtol=1e-6, atol=1e-9)
    assert np.abs(T - prob.T_cw0).max() > 1e-4  # it did move the free poses


def test_solve_ba_stops_once_a_step_gains_nothing(monkeypatch):
    """converged_rel ends the run when a step lowers the robust cost by less than that share:
    fewer linearisations (normal-equation passes), and a cost within that share of the full run's."""
    from rgs_edge.tracking import ba_kernels

    prob, delta = _noisy_window(6)
    calls = []
    real_ne = ba_kernels.normal_equations
    monkeypatch.setattr(ba_kernels, "normal_equations", lambda *a: calls.append(1) or real_ne(*a))
    real = _linearise
    T_all, p_all, _ = solve_ba(prob, K, 131.25, delta, 8, converged_rel=0.0)
    n_all = len(calls)
    calls.clear()
    T_early, p_early, _ = solve_ba(prob, K, 131.25, delta, 8, converged_rel=1e-4)
    n_early = len(calls)
    cost_all = _robust_cost(real(T_all, p_all, prob, K, 131.25)[0], delta)[0]
    cost_early = _robust_cost(real(T_early, p_early, prob, K, 131.25)[0], delta)[0]
    assert n_early < n_all
    assert cost_all <= cost_early <= cost_all * (1 + 1e-3)
