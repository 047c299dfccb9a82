"""Pose graph and loop-closing pieces."""

from __future__ import annotations

import numpy as np
import pytest

from rgs_edge.core.geometry import invert_T, invert_T_batch, make_T, se3_exp, so3_exp
from rgs_edge.tracking.local_map import MapPoints
from rgs_edge.tracking.loop_closing import correct_points, loop_candidates
from rgs_edge.tracking.pose_graph import Edge, edge_residual, optimize_pose_graph


def _circle(n):
    out = []
    for i in range(n):
        a = 2 * np.pi * i / n
        out.append(make_T(so3_exp(np.array([0, -a, 0])), np.array([np.cos(a), 0, np.sin(a)])))
    return np.stack(out)


def test_pose_graph_loop_edge_removes_drift():
    rng = np.random.default_rng(0)
    n = 24
    T_true = _circle(n)
    # odometry with a constant yaw bias: drift accumulates around the circle
    rel = [invert_T(T_true[i]) @ T_true[i + 1] for i in range(n - 1)]
    bias = se3_exp(np.array([0.0, 0.0, 0.01, 0.0, 0.01, 0.0]))
    T_est = [T_true[0]]
    for r in rel:
        T_est.append(T_est[-1] @ r @ bias @ se3_exp(rng.normal(0, 1e-4, 6)))
    T_est = np.stack(T_est)
    edges = [Edge(i, i + 1, invert_T(T_est[i]) @ T_est[i + 1]) for i in range(n - 1)]
    edges.append(Edge(0, n - 1, invert_T(T_true[0]) @ T_true[n - 1]))  # the loop: measured exactly
    T_opt = optimize_pose_graph(T_est, edges, fixed=0)
    err_before = np.linalg.norm(T_est[:, :3, 3] - T_true[:, :3, 3], axis=1).max()
    err_after = np.linalg.norm(T_opt[:, :3, 3] - T_true[:, :3, 3], axis=1).max()
    assert err_after < 0.35 * err_before  # a systematic bias is spread, not removed
    assert np.allclose(T_opt[0], T_est[0])


def test_loop_candidates_respect_gap_and_cap():
    assert loop_candidates(10, 9, 30, 5).size == 0
    c = loop_candidates(100, 99, 30, 10)
    assert c.size == 10 and c.max() <= 69 and c.min() == 0 and np.all(np.diff(c) > 0)


def test_correct_points_moves_with_reference_keyframe():
    pts = MapPoints(8)
    pts.add(np.array([[0.0, 0, 1], [1.0, 0, 1]]), np.zeros((2, 32), np.uint8), 0, np.ones(2), np.zeros(2, int))
    pts.add(np.array([[0.0, 1, 1]]), np.zeros((1, 32), np.uint8), 1, np.ones(1), np.zeros(1, int))
    old = np.stack([np.eye(4), np.eye(4)])
    shift = make_T(np.eye(3), [0.0, 0.0, 0.5])
    new = np.stack([np.eye(4), shift])
    correct_points(pts, old, new)
    assert np.allclose(pts.p_w[:3], [[0, 0, 1], [1, 0, 1], [0, 1, 1.5]])


# -- the soak's death (bench soak, frame 3813) and the loop-closure guards ----------------------
def test_pose_graph_survives_tiny_rotation_residuals_soak_3813():
    """se3_log returned NaN for rotations of 1e-10..1e-8 rad (1 - cos = 0), so a loop edge
    disagreeing by a few nano-radians made scipy refuse the graph and killed the tracker."""
    T = np.stack([se3_exp(np.array([0.1 * k, 0, 0, 0, 0.01 * k, 0])) for k in range(5)])
    edges = [Edge(i, i + 1, invert_T(T[i]) @ T[i + 1]) for i in range(4)]
    edges.append(Edge(0, 4, invert_T(T[0]) @ T[4] @ se3_exp(np.array([0.01, 0, 0, 5e-9, 0, 0]))))
    T_opt = optimize_pose_graph(T, edges)
    assert np.isfinite(T_opt).all()
    # the 1 cm loop disagreement is spread over the chain
    assert 0.001 < np.linalg.norm(T_opt[4, :3, 3] - T[4, :3, 3]) < 0.011


def _chain(n=6):
    from rgs_edge.tracking.config import TrackerConfig
    from rgs_edge.tracking.local_map import KeyframeData

    feats = None  # loop correction reads poses and points only
    kfs = []
    for k in range(n):
        T_wc = make_T(so3_exp(np.array([0, 0.05 * k, 0])), [0.2 * k, 0, 0])
        kfs.append(KeyframeData(k, 10 * k, float(k), invert_T(T_wc), feats, np.full(0, -1, np.int64),
                                np.zeros(0, np.int64)))
    pts = MapPoints(8)
    pts.add(np.array([[0.0, 0, 1], [1.0, 0, 2]]), np.zeros((2, 32), np.uint8), 0, np.ones(2), np.zeros(2, int))
    return TrackerConfig(), kfs, pts


def _snapshot(kfs, pts):
    return np.stack([kf.T_cw for kf in kfs]).copy(), pts.p_w[: pts.n].copy()


def test_loop_close_accepts_a_consistent_correction():
    from rgs_edge.tracking.loop_closing import LoopCloser

    cfg, kfs, pts = _chain()
    lc = LoopCloser(cfg)
    # the loop says keyframe 5 is 5 cm off from where the chain put it
    T_wc_loop = kfs[5].T_wc @ make_T(np.eye(3), [0.05, 0, 0])
    assert lc.close(kfs, pts, 5, 0, invert_T(T_wc_loop))
    assert lc.n_rejected == 0 and len(lc.loop_edges) == 1
    assert np.linalg.norm(kfs[5].T_wc[:3, 3] - T_wc_loop[:3, 3]) < 0.03


@pytest.mark.parametrize("case", ["nan_loop_pose", "nan_keyframe", "solver_raises", "solver_nan", "flung"])
def test_loop_close_rejects_and_leaves_the_map(monkeypatch, case):
    import rgs_edge.tracking.loop_closing as lcm

    cfg, kfs, pts = _chain()
    lc = lcm.LoopCloser(cfg)
    T_cw_loop = invert_T(kfs[5].T_wc @ make_T(np.eye(3), [0.05, 0, 0]))
    if case == "nan_loop_pose":
        T_cw_loop[0, 3] = np.nan
    elif case == "nan_keyframe":
        kfs[2].T_cw = kfs[2].T_cw.copy()
        kfs[2].T_cw[1, 1] = np.inf
    elif case == "solver_raises":
        def boom(*a, **k):
            raise ValueError("array must not contain infs or NaNs")
        monkeypatch.setattr(lcm, "optimize_pose_graph", boom)
    elif case == "solver_nan":
        monkeypatch.setattr(lcm, "optimize_pose_graph", lambda T, e, fixed=0: np.full_like(T, np.nan))
    else:  # finite but flung 10 m away: inconsistent with a 5 cm loop
        monkeypatch.setattr(lcm, "optimize_pose_graph",
                            lambda T, e, fixed=0: np.stack([make_T(t[:3, :3], t[:3, 3] + [10.0, 0, 0]) for t in T]))
    before = _snapshot(kfs, pts)
    assert not lc.close(kfs, pts, 5, 0, T_cw_loop)
    assert lc.n_rejected == 1 and lc.loop_edges == [] and lc.last_rejection
    after = _snapshot(kfs, pts)
    assert np.array_equal(before[0], after[0], equal_nan=True) and np.array_equal(before[1], after[1])


# -- keyframe culling: the loop database and the pose graph hold the keyframes not culled -----
def test_loop_candidates_skip_culled_keyframes():
    alive = np.array([0, 3, 4, 10, 40, 41, 70])
    c = loop_candidates(alive, 71, 30, 10)
    assert c.tolist() == [0, 3, 4, 10, 40, 41]


def test_loop_close_over_a_chain_with_a_culled_keyframe():
    from rgs_edge.tracking.loop_closing import LoopCloser

    cfg, kfs, pts = _chain()
    kfs[2].culled = True  # its pose is not a node any more: the chain edge 1 -> 3 re-links the gap
    T_cw_2 = kfs[2].T_cw.copy()
    lc = LoopCloser(cfg)
    T_wc_loop = kfs[5].T_wc @ make_T(np.eye(3), [0.05, 0, 0])
    assert lc.close(kfs, pts, 5, 0, invert_T(T_wc_loop))
    assert np.linalg.norm(kfs[5].T_wc[:3, 3] - T_wc_loop[:3, 3]) < 0.03
    assert np.array_equal(kfs[2].T_cw, T_cw_2)
    assert lc.pinned() == {0, 5}
    # a loop edge naming a culled keyframe is refused, never solved
    kfs[5].culled = True
    assert not lc.close(kfs, pts, 4, 0, invert_T(kfs[4].T_wc @ make_T(np.eye(3), [0.05, 0, 0])))
    assert "culled" in lc.last_rejection


def test_pose_graph_solves_as_the_per_edge_residuals_say():
    """The solver's batched residuals are edge_residual edge by edge: solving the same graph with
    a per-edge reference (the same least_squares set-up) ends at the same poses."""
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    rng = np.random.default_rng(4)
    n = 30
    T = [np.eye(4)]
    for _ in range(n - 1):
        T.append(T[-1] @ se3_exp(np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.02, 3)]))
    T_true = np.stack(T)
    T_est = np.stack([se3_exp(np.r_[0.003 * k, -0.002 * k, 0.001 * k, 0.0, 0.0005 * k, 0.0]) @ T_true[k]
                      for k in range(n)])
    edges = [Edge(a, a + 1, invert_T(T_true[a]) @ T_true[a + 1]) for a in range(n - 1)]
    edges += [Edge(0, n - 1, invert_T(T_true[0]) @ T_true[n - 1], 2.0), Edge(3, 20, invert_T(T_true[3]) @ T_true[20])]

    def poses(x):
        out = T_est.copy()
        for k in range(1, n):
            out[k] = se3_exp(x[6 * (k - 1):6 * k]) @ T_est[k]
        return out

    def fun(x):
        P = poses(x)
        return np.concatenate([edge_residual(P[e.i], P[e.j], e) for e in edges])

    sp = lil_matrix((6 * len(edges), 6 * (n - 1)), dtype=np.int8)
    for r, e in enumerate(edges):
        for k in (e.i, e.j):
            if k > 0:
                sp[6 * r:6 * r + 6, 6 * (k - 1):6 * k] = 1
    ref = poses(least_squares(fun, np.zeros(6 * (n - 1)), jac_sparsity=sp, method="trf", max_nfev=30, x_scale=1.0).x)
    got = optimize_pose_graph(T_est, edges, fixed=0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    assert np.abs(got[:, :3, 3] - T_true[:, :3, 3]).max() < 1e-3 < np.abs(T_est[:, :3, 3] - T_true[:, :3, 3]).max()


# -- the pose graph solved off the tracker thread: built now, applied later --------------------
def test_loop_graph_applied_later_keeps_what_changed_meanwhile():
    """A keyframe refined while the graph was solved keeps its refinement, and a keyframe added
    meanwhile (with its points) follows the newest node's correction."""
    from rgs_edge.tracking.local_map import KeyframeData
    from rgs_edge.tracking.loop_closing import LoopCloser, solve_pose_graph

    cfg, kfs, pts = _chain()
    lc = LoopCloser(cfg)
    T_wc_loop = kfs[5].T_wc @ make_T(np.eye(3), [0.05, 0, 0])
    job = lc.graph_job(kfs, 5, 0, invert_T(T_wc_loop))
    assert job is not None and job.alive.tolist() == list(range(6))
    assert lc.pinned() == {0, 5}  # the loop's keyframes are not culled while it is solved
    assert lc.graph_job(kfs, 5, 0, invert_T(T_wc_loop)) is None  # one graph at a time
    refine = make_T(so3_exp(np.array([0, 0.001, 0])), [0.0, 0.002, 0])
    kfs[3].T_cw = invert_T(kfs[3].T_wc @ refine)  # a local BA applied meanwhile
    T_wc_3, T_wc_5 = kfs[3].T_wc.copy(), kfs[5].T_wc.copy()
    T_wc_6 = kfs[5].T_wc @ make_T(np.eye(3), [0.2, 0, 0])
    kfs.append(KeyframeData(6, 60, 6.0, invert_T(T_wc_6), None, np.full(0, -1, np.int64), np.zeros(0, np.int64)))
    p6 = np.array([[1.5, 0.1, 2.0]])
    pts.add(p6, np.zeros((1, 32), np.uint8), 6, np.ones(1), np.zeros(1, int))

    res = solve_pose_graph(job)
    assert lc.apply(kfs, pts, job, res)
    C = res.T_wc_new @ invert_T_batch(job.T_wc_old)
    assert np.allclose(kfs[3].T_wc, C[3] @ T_wc_3)
    assert np.allclose(kfs[5].T_wc, C[5] @ T_wc_5) and np.allclose(kfs[5].T_wc, res.T_wc_new[5])
    assert np.allclose(kfs[6].T_wc, C[5] @ T_wc_6)
    assert np.allclose(pts.p_w[2], C[5][:3, :3] @ p6[0] + C[5][:3, 3])
    assert np.linalg.norm(kfs[5].T_wc[:3, 3] - T_wc_loop[:3, 3]) < 0.03
    assert len(lc.loop_edges) == 1 and lc.pinned() == {0, 5}


def test_loop_graph_refused_when_its_keyframe_went_meanwhile():
    from rgs_edge.tracking.loop_closing import LoopCloser, solve_pose_graph

    cfg, kfs, pts = _chain()
    lc = LoopCloser(cfg)
    job = lc.graph_job(kfs, 5, 0, invert_T(kfs[5].T_wc @ make_T(np.eye(3), [0.05, 0, 0])))
    before = _snapshot(kfs, pts)
    kfs[5].culled = True
    assert not lc.apply(kfs, pts, job, solve_pose_graph(job))
    assert "culled" in lc.last_rejection and lc.loop_edges == [] and lc.pinned() == set()
    after = _snapshot(kfs, pts)
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])


def test_pose_graph_job_runs_on_the_local_mapping_worker():
    from rgs_edge.tracking.local_mapping import LocalBAWorker
    from rgs_edge.tracking.loop_closing import LoopCloser, PoseGraphResult, solve_pose_graph

    cfg, kfs, pts = _chain()
    job = LoopCloser(cfg).graph_job(kfs, 5, 0, invert_T(kfs[5].T_wc @ make_T(np.eye(3), [0.05, 0, 0])))
    worker = LocalBAWorker(np.eye(3))
    try:
        worker.submit(job, "tag")
        done_job, res, tag = worker.wait(timeout_s=30)
    finally:
        worker.close()
    assert done_job is job and tag == "tag" and isinstance(res, PoseGraphResult) and res.problem is None
    assert np.allclose(res.T_wc_new, solve_pose_graph(job).T_wc_new)
