import numpy as np
import pytest

from rgs_edge.core import geometry as g
from rgs_edge.core.types import Pose
from rgs_edge.errors import ShapeError


def _rand_R(rng):
    return g.so3_exp(rng.normal(size=3))


def test_quat_roundtrip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = _rand_R(rng)
        q = g.rotmat_to_quat_wxyz(R)
        assert q[0] >= 0
        np.testing.assert_allclose(g.quat_wxyz_to_rotmat(q), R, atol=1e-12)


def test_se3_exp_log_roundtrip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        xi = rng.normal(size=6) * 0.7
        np.testing.assert_allclose(g.se3_log(g.se3_exp(xi)), xi, atol=1e-9)


def test_invert_T():
    rng = np.random.default_rng(2)
    T = g.make_T(_rand_R(rng), rng.normal(size=3))
    np.testing.assert_allclose(g.invert_T(T) @ T, np.eye(4), atol=1e-12)


def test_pose_tum_roundtrip_uses_xyzw():
    # 90 deg about z: xyzw = (0, 0, sin45, cos45)
    s = np.sqrt(0.5)
    p = Pose.from_tum(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, s, s]))
    np.testing.assert_allclose(p.T_wc[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    t, q = p.to_tum()
    np.testing.assert_allclose(t, [1, 2, 3])
    np.testing.assert_allclose(q, [0, 0, s, s], atol=1e-12)


def test_pose_rejects_bad_shape_and_nan():
    with pytest.raises(ShapeError, match="T_wc"):
        Pose(np.eye(3))
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(ShapeError, match="NaN"):
        Pose(T)


def test_project_backproject():
    K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])
    u = np.array([10.0, 320.0, 600.0])
    v = np.array([5.0, 240.0, 470.0])
    d = np.array([0.5, 2.0, 4.0])
    uv, z = g.project(g.backproject(u, v, d, K), K)
    np.testing.assert_allclose(uv, np.stack([u, v], 1))
    np.testing.assert_allclose(z, d)



@pytest.mark.parametrize("th", [0.0, 1e-12, 1e-9, 5e-9, 1e-8, 2e-8, 1e-7, 1e-5, 9.99e-4, 1e-3, 1.01e-3, 0.3, 3.1])
def test_se3_log_exp_round_trip_at_every_angle(th):
    """se3_log gave NaN for rotations of 1e-10..1e-8 rad (1 - cos = 0): the soak's NaN source."""
    from rgs_edge.core.geometry import se3_exp, se3_log, so3_exp, so3_log

    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    xi = np.concatenate([[0.1, -0.2, 0.3], th * axis])
    assert np.abs(se3_log(se3_exp(xi)) - xi).max() < 1e-12
    assert np.abs(so3_log(so3_exp(th * axis)) - th * axis).max() <= 1e-12 * max(th, 1e-12)


def test_so3_log_keeps_the_axis_sign_near_pi():
    from rgs_edge.core.geometry import so3_exp, so3_log

    w = (np.pi - 1e-4) * np.array([0.0, 0.6, -0.8])
    assert np.abs(so3_log(so3_exp(w)) - w).max() < 1e-8


def test_batch_se3_exp_log_and_inverse_equal_the_single_ones():
    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    xi = np.vstack([rng.normal(0, 1, (40, 6)), rng.normal(0, 1e-4, (10, 6)),  # both sides of the series
                    rng.normal(0, 1e-10, (3, 6)), np.zeros((1, 6)),
                    np.r_[0.3, 0.1, 0.2, axis * (np.pi - 1e-7)]])  # near pi: the symmetric-part axis
    T = np.stack([g.se3_exp(x) for x in xi])
    np.testing.assert_allclose(g.se3_exp_batch(xi), T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(g.se3_log_batch(T), np.stack([g.se3_log(M) for M in T]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(g.invert_T_batch(T), np.stack([g.invert_T(M) for M in T]))
    with pytest.raises(ShapeError):
        g.se3_log_batch(T[0])
