"""The motion check's kernels against the numpy formulation of the same maths, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from rgs_edge.core.geometry import make_T, so3_exp
from rgs_edge.perception.motion_flow import DEBIAS_MAX_PX, DEBIAS_MIN_PIXELS
from rgs_edge.perception.motion_kernels import depth_lookup_residual, flow_residual, project_dense

K = np.array([[180.0, 0, 106.5], [0, 180.0, 79.5], [0, 0, 1]])


def _np_project(depth_m, T, K):
    h, w = depth_m.shape
    z = np.where(depth_m > 0, depth_m, np.nan).astype(np.float64)
    x = (np.arange(w, dtype=np.float64) - K[0, 2]) / K[0, 0] * z
    y = (np.arange(h, dtype=np.float64)[:, None] - K[1, 2]) / K[1, 1] * z
    R, t = T[:3, :3], T[:3, 3]
    zd = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * (R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]) / zd + K[0, 2]
        v = K[1, 1] * (R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]) / zd + K[1, 2]
    return u, v, zd


def _np_lookup(u, v, z, ref_near):
    h, w = ref_near.shape
    ui, vi = np.rint(u), np.rint(v)
    with np.errstate(invalid="ignore"):
        ok = (z > 1e-6) & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    zr = ref_near.ravel().take(np.where(ok, vi * w + ui, 0).astype(np.intp))
    ok &= np.isfinite(zr)
    return np.where(ok, zr - z, np.nan).astype(np.float32)


def _np_flow_residual(obs, u, v, z, ok_in, debias):
    h, w = z.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    rx = (obs[..., 0] + xx) - u
    ry = (obs[..., 1] + yy) - v
    with np.errstate(invalid="ignore"):
        ok = (z > 1e-6) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1) & ok_in
    mag = np.sqrt(rx * rx + ry * ry)
    if debias:
        small = ok & (mag < DEBIAS_MAX_PX)
        if np.count_nonzero(small) > DEBIAS_MIN_PIXELS:
            mx, my = rx - np.median(rx[small]), ry - np.median(ry[small])
            mag = np.sqrt(mx * mx + my * my)
    mag = mag.astype(np.float32)
    mag[~ok] = np.nan
    return mag


def _scene(seed: int, h: int = 60, w: int = 80):
    """Depth with holes and NaN, a pose that takes some points out of view and one behind."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.4, 5.0, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.1] = 0
    depth[rng.random((h, w)) < 0.02] = np.nan
    T = make_T(so3_exp(rng.normal(0, 0.05, 3)), rng.normal(0, 0.15, 3))
    return depth, T, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_project_dense_matches_numpy(seed):
    depth, T, _ = _scene(seed)
    depth[5, 5] = 1.0
    got = project_dense(depth, T[:3, :3].copy(), T[:3, 3].copy(), K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    for a, b in zip(got, _np_project(depth, T, K)):
        np.testing.assert_array_equal(a, b)
    # a point on the destination camera's plane (z = 0) divides by zero as numpy does: no raise
    R, t = np.eye(3), np.array([0.0, 0.0, -1.0])
    u, v, z = project_dense(np.ones((4, 5), np.float32), R, t, 1.0, 1.0, 2.0, 1.5)
    assert (z == 0).all() and not np.isfinite(u).any()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_depth_lookup_residual_matches_numpy(seed):
    depth, T, rng = _scene(seed)
    u, v, z = _np_project(depth, T, K)
    ref = rng.uniform(0.4, 5.0, depth.shape).astype(np.float32)
    ref[rng.random(depth.shape) < 0.2] = np.inf
    got = depth_lookup_residual(u, v, z, ref)
    want = _np_lookup(u, v, z, ref)
    assert np.isfinite(want).mean() > 0.3 and np.isnan(want).mean() > 0.05
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed,debias", [(0, True), (1, True), (2, False)])
def test_flow_residual_matches_numpy(seed, debias):
    depth, T, rng = _scene(seed)
    u, v, z = _np_project(depth, T, K)
    h, w = depth.shape
    yy, xx = np.mgrid[0:h, 0:w]
    # observed flow = predicted + a shift (a pose error: the debias removes it) + noise, and a
    # moving block
    obs = np.stack([u - xx + 0.7, v - yy - 0.4], -1).astype(np.float32)
    obs = np.nan_to_num(obs) + rng.normal(0, 0.2, obs.shape).astype(np.float32)
    obs[10:30, 20:40] += 6.0
    ok_in = rng.random((h, w)) > 0.2
    got = flow_residual(obs, u, v, z, ok_in, DEBIAS_MAX_PX, DEBIAS_MIN_PIXELS, debias)
    want = _np_flow_residual(obs, u, v, z, ok_in, debias)
    assert np.isfinite(want).mean() > 0.3
    np.testing.assert_array_equal(got, want)
    # no more than DEBIAS_MIN_PIXELS small residuals: no debias, as in numpy
    few = ok_in & (np.arange(h * w).reshape(h, w) < 80)
    np.testing.assert_array_equal(flow_residual(obs, u, v, z, few, DEBIAS_MAX_PX, DEBIAS_MIN_PIXELS, True),
                                  _np_flow_residual(obs, u, v, z, few, True))
