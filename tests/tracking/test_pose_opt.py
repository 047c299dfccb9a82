"""PnP-RANSAC and the robust refinement on synthetic correspondences."""

from __future__ import annotations

import numpy as np

from rgs_edge.core.geometry import invert_T, make_T, project, rotation_angle_deg, so3_exp
from rgs_edge.tracking.config import PoseConfig
from rgs_edge.tracking.pose_opt import MotionPrior, Observations, pnp_ransac, refine_best_start, refine_pose

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def _scene(n=300, outliers=0.3, seed=0, depth_share=1.0):
    rng = np.random.default_rng(seed)
    T_cw = make_T(so3_exp(np.array([0.05, -0.1, 0.02])), np.array([0.1, -0.05, 0.2]))
    p_c = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n), rng.uniform(1.0, 4.0, n)])
    p_w = (p_c - T_cw[:3, 3]) @ T_cw[:3, :3]  # = T_wc p_c
    uv, z = project(p_c, K)
    uv = uv + rng.normal(0, 0.7, uv.shape)
    depth = z * (1 + rng.normal(0, 0.003, n))
    depth[rng.random(n) > depth_share] = 0.0
    bad = rng.random(n) < outliers
    uv[bad] += rng.uniform(-80, 80, (bad.sum(), 2))  # gross outliers (dynamic objects, mismatches)
    return T_cw, Observations(p_w, uv, depth, np.ones(n)), bad


def _err(T_a, T_b):
    d = invert_T(T_a) @ T_b
    return np.linalg.norm(d[:3, 3]), rotation_angle_deg(d[:3, :3])


def test_pnp_ransac_recovers_pose_with_outliers():
    T_true, obs, bad = _scene()
    T, inl = pnp_ransac(obs.p_w, obs.uv, K, PoseConfig())
    t_err, r_err = _err(T, T_true)
    assert t_err < 0.02 and r_err < 0.5
    assert (inl & bad).sum() < 0.05 * bad.sum() and (inl & ~bad).mean() > 0.5 * (~bad).mean()


def test_refine_rejects_outliers_and_improves_on_ransac():
    T_true, obs, bad = _scene(seed=1)
    T0 = make_T(so3_exp(np.array([0.01, 0.0, -0.01])), np.array([0.03, 0.0, 0.0])) @ T_true  # a prediction
    T, inl = refine_pose(T0, obs, K, PoseConfig())
    t_err, r_err = _err(T, T_true)
    assert t_err < 0.005 and r_err < 0.1
    assert not (inl & bad).any() or (inl & bad).sum() <= 2
    assert inl[~bad].mean() > 0.95


def test_refine_without_depth_is_still_accurate():
    T_true, obs, _ = _scene(seed=2, outliers=0.1, depth_share=0.0)
    T, _ = refine_pose(T_true @ make_T(np.eye(3), [0.01, 0.01, 0.0]), obs, K, PoseConfig())
    assert _err(T, T_true)[0] < 0.01


def test_too_few_points():
    T, inl = pnp_ransac(np.zeros((4, 3)), np.zeros((4, 2)), K, PoseConfig())
    assert T is None and inl.shape == (4,) and not inl.any()


def test_jacobian_matches_finite_differences():
    from rgs_edge.core.geometry import se3_exp
    from rgs_edge.tracking.pose_opt import _jacobian, _residuals

    T_true, obs, _ = _scene(n=20, outliers=0.0, seed=3, depth_share=0.5)
    bf = 525.0 * 0.25
    obs = Observations(obs.p_w, obs.uv, obs.depth_m, np.linspace(0.5, 1.0, 20))
    p_c, _, has_d, _ = _residuals(T_true, obs, K, bf)
    J = _jacobian(p_c, K, bf, has_d, obs.inv_sigma)
    eps = 1e-6
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = eps
        r_p = _residuals(se3_exp(dx) @ T_true, obs, K, bf)[1]
        r_m = _residuals(se3_exp(-dx) @ T_true, obs, K, bf)[1]
        assert np.allclose((r_p - r_m) / (2 * eps), J[:, :, k], rtol=1e-5, atol=1e-4)


def test_single_frame_outlier_ransac_basin_loses_to_prediction_start():
    """Regression (demo people seq, frame 144): a RANSAC start pulled ~5 cm off by a consistent
    cluster of unmasked dynamic matches refined into that cluster's basin; refining from the
    motion prediction too and keeping the start with more inliers recovers the true pose."""
    T_true, obs, _ = _scene(n=400, outliers=0.0, seed=3)
    rng = np.random.default_rng(3)
    T_dyn = make_T(so3_exp(np.array([0.0, 0.01, 0.0])), np.array([0.05, 0.0, 0.03])) @ T_true
    dyn = rng.random(400) < 0.4  # a rigid "person" moving with T_dyn: minority, self-consistent
    p_c = obs.p_w[dyn] @ T_dyn[:3, :3].T + T_dyn[:3, 3]
    uv_d, z_d = project(p_c, K)
    uv = obs.uv.copy()
    depth = obs.depth_m.copy()
    uv[dyn], depth[dyn] = uv_d, z_d
    obs = Observations(obs.p_w, uv, depth, obs.inv_sigma)
    T_pred = make_T(so3_exp(np.array([0.002, 0.0, 0.0])), np.array([0.003, 0.0, 0.0])) @ T_true
    cfg = PoseConfig()
    T_only, inl_only = refine_best_start([(T_dyn, dyn.copy())], obs, K, cfg)
    assert _err(T_only, T_true)[0] > 0.03  # trapped: the failure this guards against
    T, inl = refine_best_start([(T_dyn, dyn.copy()), (T_pred, None)], obs, K, cfg)
    t_err, r_err = _err(T, T_true)
    assert t_err < 0.005 and r_err < 0.2
    assert inl.sum() > inl_only.sum() and not (inl & dyn).any()


def test_non_finite_points_never_reach_pnp_and_nan_refinement_loses():
    T_cw, obs, _ = _scene(outliers=0.0)
    p = obs.p_w.copy()
    p[7] = np.nan
    T, inl = pnp_ransac(p, obs.uv, K, PoseConfig())
    assert T is None and not inl.any()
    # a start that refines to NaN is never chosen over a finite one
    bad_start = np.full((4, 4), np.nan)
    T_best, inl_best = refine_best_start([(bad_start, None), (T_cw, None)], obs, K, PoseConfig())
    assert np.isfinite(T_best).all() and inl_best.sum() > 0.9 * inl_best.size


def _strip_scene(seed=0, n=120):
    """The static scene reduced to a narrow vertical strip at one depth (a wall's corner between
    two people): camera x-translation and y-rotation move its points almost alike."""
    rng = np.random.default_rng(seed)
    T_cw = make_T(so3_exp(np.array([0.05, -0.1, 0.02])), np.array([0.1, -0.05, 0.2]))
    p_c = np.column_stack([rng.uniform(-0.08, 0.08, n), rng.uniform(-1, 1, n), rng.uniform(2.0, 2.1, n)])
    uv, z = project(p_c, K)
    uv = uv + rng.normal(0, 0.7, uv.shape)
    depth = z * (1 + rng.normal(0, 0.003, n))
    return T_cw, Observations((p_c - T_cw[:3, 3]) @ T_cw[:3, :3], uv, depth, np.ones(n))


def test_motion_prior_holds_the_direction_a_narrow_strip_leaves_loose():
    cfg = PoseConfig()
    free, held = [], []
    for seed in range(6):
        T_true, obs = _strip_scene(seed)
        T_pred = make_T(so3_exp(np.array([0.001, 0.0, 0.0])), np.array([0.002, 0.0, 0.0])) @ T_true
        T_free, inl_free = refine_pose(T_pred, obs, K, cfg)
        T_prior, inl_prior = refine_pose(T_pred, obs, K, cfg, prior=MotionPrior.of(T_pred, 0.02, 1.0))
        free.append(_err(T_free, T_true)[0])
        held.append(_err(T_prior, T_true)[0])
        assert held[-1] < free[-1] and inl_prior.mean() > 0.95 and inl_free.mean() > 0.95  # both fit the data
    # image noise alone slides the free solve along the loose direction (~2 cm); the prior holds it
    assert np.mean(free) > 0.01 and np.mean(held) < 0.5 * np.mean(free), (free, held)


def test_motion_prior_weighs_nothing_against_matches_spread_over_the_view():
    T_true, obs, _ = _scene(seed=4, outliers=0.1)
    T_pred = make_T(so3_exp(np.array([0.004, -0.003, 0.0])), np.array([0.01, -0.008, 0.005])) @ T_true
    cfg = PoseConfig()
    T_free, inl_free = refine_pose(T_pred, obs, K, cfg)
    T_prior, inl_prior = refine_pose(T_pred, obs, K, cfg, prior=MotionPrior.of(T_pred, 0.02, 1.0))
    d_m, d_deg = _err(T_free, T_prior)
    assert d_m < 5e-4 and d_deg < 0.01
    assert _err(T_prior, T_true)[0] < 0.005 and np.array_equal(inl_free, inl_prior)


def test_motion_prior_of_converts_sigmas_to_information():
    pr = MotionPrior.of(np.eye(4), 0.02, 1.0)
    assert np.allclose(pr.info[:3], 1 / 0.02**2) and np.allclose(pr.info[3:], 1 / np.radians(1.0) ** 2)
