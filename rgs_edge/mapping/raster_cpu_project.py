"""EWA projection of the cpu backend: numba forward and hand-written backward of
raster_torch.project_ewa, in one torch.autograd.Function.

The same formulas as the torch reference (3-sigma radius, eps2d low-pass, the Jacobian's lever
arm clamped off-screen, culled Gaussians given z = 1 and conic (C, -B, A)) in float64, rounded
to float32 at the end: autograd through the reference's ~40 small tensor ops costs more than the
arithmetic, which is ~300 flops per Gaussian both ways. The kernels take the per-Gaussian arrays
transposed (a row per component) and choose between cases by selects, not branches, so LLVM
vectorises the loop across Gaussians. The
backward is autograd's chain rule written out (clamps pass gradients inside their closed
range, as torch.clamp does), so gradients match the reference's to float rounding.
Gradients flow to means, log_scales and quats_wxyz; a camera pose that needs gradients goes
through the reference instead (see rasterize_cpu).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch

from rgs_edge.errors import ShapeError
from rgs_edge.mapping.camera import Camera, RasterSettings

# arcp: repeated divisions by one divisor (z, the quaternion norm, det) become one reciprocal and
# multiplications; contract: FMA. Float64 throughout, rounded to float32 at the end, so neither
# changes a result beyond float32 rounding. Never nnan/ninf: culling relies on ordered compares.
_JIT = dict(nogil=True, cache=True, fastmath={"arcp", "contract"}, error_model="numpy")


@numba.njit(inline="always")
def _rotmat(qw, qx, qy, qz):
    """Normalised quaternion (w, x, y, z) -> 3x3 rotation matrix entries, row-major."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


@numba.njit(**_JIT)
def project_forward(means, scales, quats, R, t, cam, out2d, out_z, out_conic, out_radii):
    """Per-Gaussian arrays transposed (a row per component, N columns: the loop vectorises across
    Gaussians): means (3,N), quats (4,N) wxyz f32, scales (3,N) f64 = exp(log_scales); R (3,3),
    t (3,) f64 = T_cw; cam (9,) f64 = fx, fy, cx, cy, width, height, near_m, eps2d, unused ->
    fills out2d (2,N), out_z (N,), out_conic (3,N) f32 and out_radii (N,) int64 (0 = culled)."""
    _project_forward_rows(means[0], means[1], means[2], scales[0], scales[1], scales[2], quats[0], quats[1], quats[2],
                          quats[3], R, t, cam, out2d[0], out2d[1], out_z, out_conic[0], out_conic[1], out_conic[2],
                          out_radii)


# The kernels proper take every row as an argument of its own: indexing row views made inside
# the loop's function left LLVM unable to vectorise it (it did with the same rows as arguments).
@numba.njit(**_JIT)
def _project_forward_rows(mean_0, mean_1, mean_2, scale_0, scale_1, scale_2, quat_0, quat_1, quat_2, quat_3, R, t,
                          cam, o2d_0, o2d_1, out_z, oconic_0, oconic_1, oconic_2, out_radii):
    fx, fy, cx, cy, width, height, near, eps2d = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7]
    tan_x = 0.5 * width / fx
    tan_y = 0.5 * height / fy
    lo_x, hi_x = -(cx / fx + 0.3 * tan_x), (width - cx) / fx + 0.3 * tan_x
    lo_y, hi_y = -(cy / fy + 0.3 * tan_y), (height - cy) / fy + 0.3 * tan_y
    for i in range(mean_0.shape[0]):
        mx, my, mz = np.float64(mean_0[i]), np.float64(mean_1[i]), np.float64(mean_2[i])
        x = R[0, 0] * mx + R[0, 1] * my + R[0, 2] * mz + t[0]
        y = R[1, 0] * mx + R[1, 1] * my + R[1, 2] * mz + t[1]
        z = R[2, 0] * mx + R[2, 1] * my + R[2, 2] * mz + t[2]
        in_front = z > near
        zs = z if in_front else 1.0
        u = fx * x / zs + cx
        v = fy * y / zs + cy
        tx = zs * min(max(x / zs, lo_x), hi_x)
        ty = zs * min(max(y / zs, lo_y), hi_y)
        j00, j02 = fx / zs, -fx * tx / (zs * zs)
        j11, j12 = fy / zs, -fy * ty / (zs * zs)
        # world covariance M M^T, M = Rq diag(s)
        qw, qx, qy, qz = np.float64(quat_0[i]), np.float64(quat_1[i]), np.float64(quat_2[i]), \
            np.float64(quat_3[i])
        qn = max(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz), 1e-12)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotmat(qw / qn, qx / qn, qy / qn, qz / qn)
        s0, s1, s2 = scale_0[i], scale_1[i], scale_2[i]
        # Mc = R_cw M (camera-frame square root of the covariance)
        m00 = (R[0, 0] * r00 + R[0, 1] * r10 + R[0, 2] * r20) * s0
        m01 = (R[0, 0] * r01 + R[0, 1] * r11 + R[0, 2] * r21) * s1
        m02 = (R[0, 0] * r02 + R[0, 1] * r12 + R[0, 2] * r22) * s2
        m10 = (R[1, 0] * r00 + R[1, 1] * r10 + R[1, 2] * r20) * s0
        m11 = (R[1, 0] * r01 + R[1, 1] * r11 + R[1, 2] * r21) * s1
        m12 = (R[1, 0] * r02 + R[1, 1] * r12 + R[1, 2] * r22) * s2
        m20 = (R[2, 0] * r00 + R[2, 1] * r10 + R[2, 2] * r20) * s0
        m21 = (R[2, 0] * r01 + R[2, 1] * r11 + R[2, 2] * r21) * s1
        m22 = (R[2, 0] * r02 + R[2, 1] * r12 + R[2, 2] * r22) * s2
        # rows of J Mc (2x3); cov2d = (J Mc)(J Mc)^T
        p0 = j00 * m00 + j02 * m20
        p1 = j00 * m01 + j02 * m21
        p2 = j00 * m02 + j02 * m22
        q0 = j11 * m10 + j12 * m20
        q1 = j11 * m11 + j12 * m21
        q2 = j11 * m12 + j12 * m22
        a = p0 * p0 + p1 * p1 + p2 * p2 + eps2d
        b = p0 * q0 + p1 * q1 + p2 * q2
        c = q0 * q0 + q1 * q1 + q2 * q2 + eps2d
        det = a * c - b * b
        ok = in_front and det > 0.0
        det_s = det if ok else 1.0
        o2d_0[i] = u
        o2d_1[i] = v
        out_z[i] = z
        oconic_0[i] = c / det_s
        oconic_1[i] = -b / det_s
        oconic_2[i] = a / det_s
        # radius from float32 values, as the reference computes it
        af, cf, detf = np.float32(a), np.float32(c), np.float32(a) * np.float32(c) - np.float32(b) * np.float32(b)
        mid = np.float32(0.5) * (af + cf)
        lam = mid + np.float32(math.sqrt(max(mid * mid - detf, np.float32(0.1))))
        r = math.ceil(np.float32(3.0) * np.float32(math.sqrt(lam)))
        uf, vf = np.float32(u), np.float32(v)
        vis = ok and uf + r >= -0.5 and uf - r <= width - 0.5 and vf + r >= -0.5 and vf - r <= height - 0.5
        out_radii[i] = np.int64(r) if vis else 0


@numba.njit(**_JIT)
def project_backward(means, scales, quats, R, t, cam, g2d, gz, gconic):
    """Gradients of the loss w.r.t. means, log_scales, quats -> (N,10) f32 (3, 3 and 4 columns)
    from those of means2d g2d (2,N), z gz (N,) and conics gconic (3,N); the rest as
    project_forward's."""
    return _project_backward_rows(means[0], means[1], means[2], scales[0], scales[1], scales[2], quats[0], quats[1],
                                  quats[2], quats[3], R, t, cam, g2d[0], g2d[1], gz, gconic[0], gconic[1], gconic[2])


@numba.njit(**_JIT)
def _project_backward_rows(mean_0, mean_1, mean_2, scale_0, scale_1, scale_2, quat_0, quat_1, quat_2, quat_3, R, t,
                           cam, g2d_0, g2d_1, gz, gconic_0, gconic_1, gconic_2):
    """-> (N,10) f32: d means, d log_scales, d quats. One array of rows, not ten of columns: LLVM
    checks at run time that every array the loop stores to overlaps none it loads from, and
    with ten stored arrays it needed more checks than it allows itself and left the loop scalar."""
    d = np.empty((mean_0.shape[0], 10), np.float32)
    fx, fy, cx, cy, width, height, near, eps2d = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7]
    tan_x = 0.5 * width / fx
    tan_y = 0.5 * height / fy
    lo_x, hi_x = -(cx / fx + 0.3 * tan_x), (width - cx) / fx + 0.3 * tan_x
    lo_y, hi_y = -(cy / fy + 0.3 * tan_y), (height - cy) / fy + 0.3 * tan_y
    for i in range(mean_0.shape[0]):
        # ---- recompute the forward pass
        mx, my, mz = np.float64(mean_0[i]), np.float64(mean_1[i]), np.float64(mean_2[i])
        x = R[0, 0] * mx + R[0, 1] * my + R[0, 2] * mz + t[0]
        y = R[1, 0] * mx + R[1, 1] * my + R[1, 2] * mz + t[1]
        z = R[2, 0] * mx + R[2, 1] * my + R[2, 2] * mz + t[2]
        in_front = z > near
        zs = z if in_front else 1.0
        rx, ry = x / zs, y / zs
        clamp_x = (rx < lo_x) | (rx > hi_x)  # | and &, not or/and: no branches in the loop
        clamp_y = (ry < lo_y) | (ry > hi_y)
        tx = zs * min(max(rx, lo_x), hi_x)
        ty = zs * min(max(ry, lo_y), hi_y)
        j00, j02 = fx / zs, -fx * tx / (zs * zs)
        j11, j12 = fy / zs, -fy * ty / (zs * zs)
        qw0, qx0, qy0, qz0 = np.float64(quat_0[i]), np.float64(quat_1[i]), np.float64(quat_2[i]), \
            np.float64(quat_3[i])
        qn_raw = math.sqrt(qw0 * qw0 + qx0 * qx0 + qy0 * qy0 + qz0 * qz0)
        qn = max(qn_raw, 1e-12)
        qw, qx, qy, qz = qw0 / qn, qx0 / qn, qy0 / qn, qz0 / qn
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotmat(qw, qx, qy, qz)
        s0, s1, s2 = scale_0[i], scale_1[i], scale_2[i]
        # A = R_cw Rq (camera-frame rotation of the Gaussian), Mc = A diag(s)
        a00 = R[0, 0] * r00 + R[0, 1] * r10 + R[0, 2] * r20
        a01 = R[0, 0] * r01 + R[0, 1] * r11 + R[0, 2] * r21
        a02 = R[0, 0] * r02 + R[0, 1] * r12 + R[0, 2] * r22
        a10 = R[1, 0] * r00 + R[1, 1] * r10 + R[1, 2] * r20
        a11 = R[1, 0] * r01 + R[1, 1] * r11 + R[1, 2] * r21
        a12 = R[1, 0] * r02 + R[1, 1] * r12 + R[1, 2] * r22
        a20 = R[2, 0] * r00 + R[2, 1] * r10 + R[2, 2] * r20
        a21 = R[2, 0] * r01 + R[2, 1] * r11 + R[2, 2] * r21
        a22 = R[2, 0] * r02 + R[2, 1] * r12 + R[2, 2] * r22
        m00, m01, m02 = a00 * s0, a01 * s1, a02 * s2
        m10, m11, m12 = a10 * s0, a11 * s1, a12 * s2
        m20, m21, m22 = a20 * s0, a21 * s1, a22 * s2
        p0 = j00 * m00 + j02 * m20
        p1 = j00 * m01 + j02 * m21
        p2 = j00 * m02 + j02 * m22
        q0 = j11 * m10 + j12 * m20
        q1 = j11 * m11 + j12 * m21
        q2 = j11 * m12 + j12 * m22
        a = p0 * p0 + p1 * p1 + p2 * p2 + eps2d
        b = p0 * q0 + p1 * q1 + p2 * q2
        c = q0 * q0 + q1 * q1 + q2 * q2 + eps2d
        det = a * c - b * b
        ok = in_front & (det > 0.0)
        # ---- conics -> (a, b, c)
        gA, gB, gC = np.float64(gconic_0[i]), np.float64(gconic_1[i]), np.float64(gconic_2[i])
        # culled: the conic is (c, -b, a) itself. Both sides computed, one chosen (selects
        # vectorise, branches do not); a culled det may be 0, its quotients are discarded.
        det_g = det if ok else 1.0
        g_det = -(gA * c - gB * b + gC * a) / (det_g * det_g)
        ga_ok = gC / det_g + g_det * c
        gb_ok = -gB / det_g - 2.0 * b * g_det
        gc_ok = gA / det_g + g_det * a
        ga = ga_ok if ok else gC
        gb = gb_ok if ok else -gB
        gc = gc_ok if ok else gA
        # ---- (a, b, c) -> P = J Mc rows p, q: a = p.p, b = p.q, c = q.q
        gp0, gp1, gp2 = 2.0 * ga * p0 + gb * q0, 2.0 * ga * p1 + gb * q1, 2.0 * ga * p2 + gb * q2
        gq0, gq1, gq2 = 2.0 * gc * q0 + gb * p0, 2.0 * gc * q1 + gb * p1, 2.0 * gc * q2 + gb * p2
        # ---- P -> J and Mc
        gj00 = gp0 * m00 + gp1 * m01 + gp2 * m02
        gj02 = gp0 * m20 + gp1 * m21 + gp2 * m22
        gj11 = gq0 * m10 + gq1 * m11 + gq2 * m12
        gj12 = gq0 * m20 + gq1 * m21 + gq2 * m22
        gm00, gm01, gm02 = j00 * gp0, j00 * gp1, j00 * gp2
        gm10, gm11, gm12 = j11 * gq0, j11 * gq1, j11 * gq2
        gm20, gm21, gm22 = j02 * gp0 + j12 * gq0, j02 * gp1 + j12 * gq1, j02 * gp2 + j12 * gq2
        # ---- Mc = A diag(s) -> log-scales and A
        d[i, 3] = (gm00 * a00 + gm10 * a10 + gm20 * a20) * s0
        d[i, 4] = (gm01 * a01 + gm11 * a11 + gm21 * a21) * s1
        d[i, 5] = (gm02 * a02 + gm12 * a12 + gm22 * a22) * s2
        ga00, ga01, ga02 = gm00 * s0, gm01 * s1, gm02 * s2
        ga10, ga11, ga12 = gm10 * s0, gm11 * s1, gm12 * s2
        ga20, ga21, ga22 = gm20 * s0, gm21 * s1, gm22 * s2
        # ---- A = R_cw Rq -> Rq: gRq = R_cw^T gA
        gr00 = R[0, 0] * ga00 + R[1, 0] * ga10 + R[2, 0] * ga20
        gr01 = R[0, 0] * ga01 + R[1, 0] * ga11 + R[2, 0] * ga21
        gr02 = R[0, 0] * ga02 + R[1, 0] * ga12 + R[2, 0] * ga22
        gr10 = R[0, 1] * ga00 + R[1, 1] * ga10 + R[2, 1] * ga20
        gr11 = R[0, 1] * ga01 + R[1, 1] * ga11 + R[2, 1] * ga21
        gr12 = R[0, 1] * ga02 + R[1, 1] * ga12 + R[2, 1] * ga22
        gr20 = R[0, 2] * ga00 + R[1, 2] * ga10 + R[2, 2] * ga20
        gr21 = R[0, 2] * ga01 + R[1, 2] * ga11 + R[2, 2] * ga21
        gr22 = R[0, 2] * ga02 + R[1, 2] * ga12 + R[2, 2] * ga22
        # ---- Rq -> normalised quaternion
        gqw = 2.0 * (-qz * gr01 + qy * gr02 + qz * gr10 - qx * gr12 - qy * gr20 + qx * gr21)
        gqx = 2.0 * (qy * gr01 + qz * gr02 + qy * gr10 - 2.0 * qx * gr11 - qw * gr12 + qz * gr20 + qw * gr21
                     - 2.0 * qx * gr22)
        gqy = 2.0 * (-2.0 * qy * gr00 + qx * gr01 + qw * gr02 + qx * gr10 + qz * gr12 - qw * gr20 + qz * gr21
                     - 2.0 * qy * gr22)
        gqz = 2.0 * (-2.0 * qz * gr00 - qw * gr01 + qx * gr02 + qw * gr10 - 2.0 * qz * gr11 + qy * gr12
                     + qx * gr20 + qy * gr21)
        # ---- normalisation q / max(|q|, 1e-12)
        # below the clamp the norm is a constant: no projection onto the sphere's tangent
        dot_t = qw * gqw + qx * gqx + qy * gqy + qz * gqz
        dot = dot_t if qn_raw > 1e-12 else 0.0
        d[i, 6] = (gqw - qw * dot) / qn
        d[i, 7] = (gqx - qx * dot) / qn
        d[i, 8] = (gqy - qy * dot) / qn
        d[i, 9] = (gqz - qz * dot) / qn
        # ---- J -> zs, tx, ty; tx = zs clamp(x / zs) -> x, zs
        izs = 1.0 / zs
        g_zs = (-gj00 * fx - gj11 * fy) * izs * izs + 2.0 * (gj02 * fx * tx + gj12 * fy * ty) * izs * izs * izs
        g_tx = -gj02 * fx * izs * izs
        g_ty = -gj12 * fy * izs * izs
        # clamped: tx = zs * const; else tx = zs (x / zs): d/dx = 1, d/dzs = r - zs x / zs^2 (0 up
        # to rounding, as autograd)
        gx = 0.0 if clamp_x else g_tx
        gy = 0.0 if clamp_y else g_ty
        zx_clamped, zx_free = min(max(rx, lo_x), hi_x), rx - x * izs
        zy_clamped, zy_free = min(max(ry, lo_y), hi_y), ry - y * izs
        g_zs += g_tx * (zx_clamped if clamp_x else zx_free)
        g_zs += g_ty * (zy_clamped if clamp_y else zy_free)
        # ---- means2d -> x, y, zs
        gu, gv = np.float64(g2d_0[i]), np.float64(g2d_1[i])
        gx += gu * fx * izs
        gy += gv * fy * izs
        g_zs += -(gu * fx * x + gv * fy * y) * izs * izs
        gzz = np.float64(gz[i]) + (g_zs if in_front else 0.0)
        # ---- p_c = R_cw m + t -> means
        d[i, 0] = R[0, 0] * gx + R[1, 0] * gy + R[2, 0] * gzz
        d[i, 1] = R[0, 1] * gx + R[1, 1] * gy + R[2, 1] * gzz
        d[i, 2] = R[0, 2] * gx + R[1, 2] * gy + R[2, 2] * gzz
    return d


def _rows_f32(t: torch.Tensor) -> np.ndarray:
    """(N,K) tensor -> (K,N) contiguous float32: a row per component."""
    return np.ascontiguousarray(t.detach().numpy().T, dtype=np.float32)


def _cam_vec(cam: Camera, settings: RasterSettings) -> np.ndarray:
    return np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, settings.near_m, settings.eps2d, 0.0],
                    np.float64)


class _Project(torch.autograd.Function):
    """(means (N,3), log_scales (N,3), quats_wxyz (N,4)) -> (means2d (N,2), z (N,), conics (N,3),
    radii (N,) int64, not differentiable)."""

    @staticmethod
    def forward(ctx, means, log_scales, quats, T_cw, cam_vec):
        n = means.shape[0]
        T = T_cw.detach().to(torch.float64).numpy()
        R, t = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
        m, q = _rows_f32(means), _rows_f32(quats)
        # exp in numpy's SIMD loop: a libm call per scale in the kernels cost a third of the projection
        s = np.exp(_rows_f32(log_scales).astype(np.float64))
        out2d = np.empty((2, n), np.float32)
        out_z = np.empty(n, np.float32)
        out_conic = np.empty((3, n), np.float32)
        out_radii = np.empty(n, np.int64)
        project_forward(m, s, q, R, t, cam_vec, out2d, out_z, out_conic, out_radii)
        radii = torch.from_numpy(out_radii)
        ctx.mark_non_differentiable(radii)
        ctx.state = (m, s, q, R, t, cam_vec)
        dt = means.dtype
        return (torch.from_numpy(np.ascontiguousarray(out2d.T)).to(dt), torch.from_numpy(out_z).to(dt),
                torch.from_numpy(np.ascontiguousarray(out_conic.T)).to(dt), radii)

    @staticmethod
    def backward(ctx, g2d, gz, gconic, _gradii):
        m, s, q, R, t, cam_vec = ctx.state
        n = m.shape[1]
        g2d_np = np.zeros((2, n), np.float32) if g2d is None else _rows_f32(g2d)
        gz_np = np.zeros(n, np.float32) if gz is None else np.ascontiguousarray(gz.detach().numpy(), np.float32)
        gc_np = np.zeros((3, n), np.float32) if gconic is None else _rows_f32(gconic)
        d = project_backward(m, s, q, R, t, cam_vec, g2d_np, gz_np, gc_np)
        dt = ctx.needs_input_grad
        return (torch.from_numpy(np.ascontiguousarray(d[:, 0:3])) if dt[0] else None,
                torch.from_numpy(np.ascontiguousarray(d[:, 3:6])) if dt[1] else None,
                torch.from_numpy(np.ascontiguousarray(d[:, 6:10])) if dt[2] else None, None, None)


def project_ewa_cpu(means: torch.Tensor, log_scales: torch.Tensor, quats_wxyz: torch.Tensor, cam: Camera,
                    settings: RasterSettings):
    """project_ewa's outputs (means2d (N,2) px, z (N,), conics (N,3), radii (N,) int64) and
    gradients for CPU float32 tensors means (N,3), log_scales (N,3), quats_wxyz (N,4)."""
    n = means.shape[0]
    for name, t, k in (("means", means, 3), ("log_scales", log_scales, 3), ("quats_wxyz", quats_wxyz, 4)):
        if tuple(t.shape) != (n, k):
            raise ShapeError(f"project_ewa_cpu: {name} must be ({n}, {k}), got {tuple(t.shape)}")
        if t.device.type != "cpu" or t.dtype != torch.float32:
            raise ShapeError(f"project_ewa_cpu: {name} must be a CPU float32 tensor, got {t.dtype} on {t.device}")
    return _Project.apply(means, log_scales, quats_wxyz, cam.T_cw, _cam_vec(cam, settings))
