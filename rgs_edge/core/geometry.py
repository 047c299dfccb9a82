"""SE(3) and quaternions, pure numpy.

Conventions: T_a_b (4,4) maps points of frame b into frame a; T_wc maps camera points to world.
Quaternions are wxyz inside the package; xyzw exists only at the TUM/ROS boundary (io/).
"""

from __future__ import annotations

import numpy as np

from rgs_edge.core.checks import check_array


def quat_wxyz_to_rotmat(q_wxyz: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion wxyz -> (3,3) rotation matrix. Normalises the input."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    check_array("q_wxyz", q, (4,))
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"q_wxyz: cannot normalise quaternion {q}")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotmat_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(3,3) rotation -> (4,) unit quaternion wxyz with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    check_array("R", R, (3, 3))
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(3,3) rotation and (3,) translation -> (4,4) homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).reshape(3)
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid (4,4) transform without a general matrix inverse."""
    check_array("T", T, (4, 4))
    R = T[:3, :3]
    t = T[:3, 3]
    return make_T(R.T, -R.T @ t)


def hat(w: np.ndarray) -> np.ndarray:
    """(3,) -> (3,3) skew-symmetric matrix."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# Below this angle (rad) the SO(3)/SE(3) coefficients are taken from their Taylor series: the
# closed forms cancel catastrophically there (1 - cos(th) is exactly 0 below ~1e-8 rad, which
# made se3_log return NaN for rotations of 1e-10..1e-8 rad and sent NaN into the pose graph).
_SERIES_RAD = 1e-3


def _sinc(th: float) -> float:
    """sin(th) / th."""
    return 1.0 - th * th / 6.0 + th**4 / 120.0 if th < _SERIES_RAD else np.sin(th) / th


def _cosc(th: float) -> float:
    """(1 - cos th) / th^2, computed as 2 sin^2(th/2) / th^2 (no cancellation)."""
    return 0.5 * _sinc(0.5 * th) ** 2


def _sinc3(th: float) -> float:
    """(th - sin th) / th^3."""
    return 1.0 / 6.0 - th * th / 120.0 + th**4 / 5040.0 if th < _SERIES_RAD else (th - np.sin(th)) / th**3


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: axis-angle (3,) -> (3,3) rotation."""
    w = np.asarray(w, dtype=np.float64).reshape(3)
    th = float(np.linalg.norm(w))
    K = hat(w)
    return np.eye(3) + _sinc(th) * K + _cosc(th) * K @ K


def so3_log(R: np.ndarray) -> np.ndarray:
    """(3,3) rotation -> axis-angle (3,)."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    # atan2(sin, cos): arccos(c) alone loses half the digits for small angles (1 - c ~ th^2 / 2)
    th = float(np.arctan2(0.5 * np.linalg.norm(v), c))
    if th < _SERIES_RAD:
        return 0.5 * v / _sinc(th)
    if np.pi - th < 1e-5:
        # Near pi: take the axis from the symmetric part.
        A = (R + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(A), 0, None))
        i = int(np.argmax(axis))
        axis = A[:, i] / np.sqrt(max(A[i, i], 1e-12))
        if axis @ v < 0:  # v = 2 sin(th) axis keeps the sign the symmetric part loses
            axis = -axis
        return axis * th
    return th / (2.0 * np.sin(th)) * v


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Twist (6,) = (rho, phi) -> (4,4). Translation part uses the left Jacobian of SO(3)."""
    xi = np.asarray(xi, dtype=np.float64).reshape(6)
    rho, phi = xi[:3], xi[3:]
    R = so3_exp(phi)
    th = float(np.linalg.norm(phi))
    K = hat(phi)
    V = np.eye(3) + _cosc(th) * K + _sinc3(th) * K @ K
    return make_T(R, V @ rho)


def se3_log(T: np.ndarray) -> np.ndarray:
    """(4,4) -> twist (6,) = (rho, phi); inverse of se3_exp."""
    R, t = T[:3, :3], T[:3, 3]
    phi = so3_log(R)
    th = float(np.linalg.norm(phi))
    K = hat(phi)
    # (1 - (th/2) cot(th/2)) / th^2, series 1/12 + th^2/720 + th^4/30240 near 0
    if th < _SERIES_RAD:
        c = 1.0 / 12.0 + th * th / 720.0 + th**4 / 30240.0
    else:
        c = (1.0 - 0.5 * th / np.tan(0.5 * th)) / th**2
    Vinv = np.eye(3) - 0.5 * K + c * K @ K
    return np.concatenate([Vinv @ t, phi])


def invert_T_batch(T: np.ndarray) -> np.ndarray:
    """Inverses of rigid transforms (N,4,4) -> (N,4,4), as invert_T each."""
    check_array("T", T, (None, 4, 4))
    R_t = np.swapaxes(T[:, :3, :3], 1, 2)
    out = np.zeros_like(T, dtype=np.float64)
    out[:, :3, :3] = R_t
    out[:, :3, 3] = -np.einsum("nij,nj->ni", R_t, T[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def _hat_batch(w: np.ndarray) -> np.ndarray:
    """(N,3) -> (N,3,3) skew-symmetric matrices."""
    K = np.zeros((w.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return K


def _sinc_batch(th: np.ndarray) -> np.ndarray:
    small = th < _SERIES_RAD
    safe = np.where(small, 1.0, th)
    return np.where(small, 1.0 - th * th / 6.0 + th**4 / 120.0, np.sin(safe) / safe)


def se3_exp_batch(xi: np.ndarray) -> np.ndarray:
    """Twists (N,6) = (rho, phi) -> (N,4,4), as se3_exp each (the same series near 0): a pose
    graph's every node per evaluation in a few array passes instead of N Python calls."""
    check_array("xi", xi, (None, 6))
    xi = np.asarray(xi, np.float64)
    rho, phi = xi[:, :3], xi[:, 3:]
    th = np.linalg.norm(phi, axis=1)
    K = _hat_batch(phi)
    KK = K @ K
    cosc = 0.5 * _sinc_batch(0.5 * th) ** 2
    small = th < _SERIES_RAD
    safe = np.where(small, 1.0, th)
    sinc3 = np.where(small, 1.0 / 6.0 - th * th / 120.0 + th**4 / 5040.0, (safe - np.sin(safe)) / safe**3)
    eye = np.eye(3)
    R = eye + _sinc_batch(th)[:, None, None] * K + cosc[:, None, None] * KK
    V = eye + cosc[:, None, None] * K + sinc3[:, None, None] * KK
    out = np.zeros((xi.shape[0], 4, 4))
    out[:, :3, :3] = R
    out[:, :3, 3] = np.einsum("nij,nj->ni", V, rho)
    out[:, 3, 3] = 1.0
    return out


def se3_log_batch(T: np.ndarray) -> np.ndarray:
    """(N,4,4) -> twists (N,6), as se3_log each; rotations within 1e-5 rad of pi (the axis from
    the symmetric part) go through so3_log one by one."""
    check_array("T", T, (None, 4, 4))
    R, t = T[:, :3, :3], T[:, :3, 3]
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1)
    th = np.arctan2(0.5 * np.linalg.norm(v, axis=1), c)
    small = th < _SERIES_RAD
    safe = np.where(small, 1.0, th)
    scale = np.where(small, 0.5 / _sinc_batch(th), safe / (2.0 * np.sin(safe)))
    phi = scale[:, None] * v
    for i in np.flatnonzero(np.pi - th < 1e-5):
        phi[i] = so3_log(R[i])
    th = np.linalg.norm(phi, axis=1)
    K = _hat_batch(phi)
    small = th < _SERIES_RAD
    safe = np.where(small, 1.0, th)
    cc = np.where(small, 1.0 / 12.0 + th * th / 720.0 + th**4 / 30240.0,
                  (1.0 - 0.5 * safe / np.tan(0.5 * safe)) / safe**2)
    Vinv = np.eye(3) - 0.5 * K + cc[:, None, None] * (K @ K)
    return np.concatenate([np.einsum("nij,nj->ni", Vinv, t), phi], axis=1)


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Apply (4,4) T_a_b to (N,3) points of frame b -> (N,3) points in frame a."""
    check_array("p_b", p_b, (None, 3))
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def rotation_angle_deg(R: np.ndarray) -> float:
    """Geodesic angle of a rotation in degrees."""
    return float(np.degrees(np.linalg.norm(so3_log(R))))


def backproject(u: np.ndarray, v: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels (N,) u, v with depth (N,) metres -> (N,3) camera points (OpenCV axes)."""
    x = (u - K[0, 2]) / K[0, 0] * depth_m
    y = (v - K[1, 2]) / K[1, 1] * depth_m
    return np.stack([x, y, depth_m], axis=-1)


def project(p_c: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,3) camera points -> ((N,2) pixels, (N,) depth). Points behind the camera give z <= 0."""
    check_array("p_c", p_c, (None, 3))
    z = p_c[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = np.stack([K[0, 0] * p_c[:, 0] / zs + K[0, 2], K[1, 1] * p_c[:, 1] / zs + K[1, 2]], axis=-1)
    return uv, z
