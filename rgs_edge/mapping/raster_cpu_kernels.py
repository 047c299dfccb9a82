"""numba kernels of the CPU rasterizer: tile binning, forward compositing, backward.

Data layout (float32, C-contiguous): params (N,6) = u, v (px), conic A, B, C, opacity; feats
(N,5) = what is composited (rgb, camera z, 1); ext (N,3) = half-width and half-height (px)
of the box outside which opacity * G < ALPHA_MIN, and the exponent below which it is. Tiles are
ts x ts px (ts <= MAX_TILE), row-major over the image. A tile's list holds the Gaussians whose
3-sigma square (the torch reference's rule) and alpha box both touch it, sorted front to back:
the same contributions as the reference's lists, without the entries that add nothing. Both
passes read the lists' entries packed in list order (pack_entries: one 64-byte row per entry,
with the per-Gaussian constants of the exponent computed once).

Both passes vectorise across pixels (SIMD lanes), which is what makes them fast: a tile's pixels
live in one float32 state array, field after field (PMAX lanes each), and inside a field in
columns of LANES pixels (column-major within a column block: lane i = xb*ts*LANES + ly*LANES +
lx%LANES). A Gaussian visits, per column block its box touches, the contiguous run of lanes of
its box's rows: loops with no branches and no early exit (masks are selects and 0/1 factors),
the exponential a polynomial (exp2_nonpos) in a loop of its own that writes alpha (no
loop-carried state, so the out-of-order core overlaps many lanes' exp chains), the offsets of
the fields compile-time constants, so LLVM's loop vectoriser proves the fields apart without
run-time checks. Indices are unsigned so
numba emits no negative-index wraparound (which defeats the vectoriser).

Forward (per tile; callers split the tiles over threads, the kernels release the GIL): front to
back, a pixel stops once its transmittance would fall below t_min (3DGS's rule: the Gaussian that
would cross it is not composited, nor any later one); the tile stops when all its pixels have
(checked every few Gaussians). Backward walks the same list in reverse from the last entry any
pixel composited, recovering T by division (as 3DGS's CUDA kernel does); with several threads
each (tile, Gaussian) pair's gradient goes into its own row, so tiles never share memory, and the
rows are summed per Gaussian once at the end; one thread adds into the Gaussian's row directly.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

ALPHA_MIN = np.float32(1.0 / 255.0)
ALPHA_MAX = np.float32(0.99)
N_GRAD = 6  # per-pair gradient row: du, dv, dA, dB, dC, dopacity (then dfeat per channel)
N_FEATS = 5  # composited channels: r, g, b, camera z, 1
LANES = 8  # pixels per column block: one AVX2 register of float32 (two NEON registers)
MAX_TILE = 16
PMAX = MAX_TILE * MAX_TILE  # lanes per field of the tile state

# contract: FMA; nsz/arcp: no signed zeros, reciprocals. The backward's per-Gaussian sums also
# need reassoc to vectorise (8 partial sums, added at the end). Never nnan/ninf: the masks rely
# on 0 * x staying 0 and on ordered comparisons.
_FM = {"contract", "nsz", "arcp"}
_FM_SUM = {"contract", "nsz", "arcp", "reassoc"}
_JIT = dict(nogil=True, cache=True, fastmath=_FM, error_model="numpy", boundscheck=False)
_JIT_SUM = dict(_JIT, fastmath=_FM_SUM)


def _field(k: int) -> np.uint64:
    return np.uint64(k * PMAX)


# forward tile state: pixel x, y (px), transmittance, stop position, accumulated feats
_F_PX, _F_PY, _F_T, _F_STOP = _field(0), _field(1), _field(2), _field(3)
_F_ACC0, _F_ACC1, _F_ACC2, _F_ACC3, _F_ACC4 = (_field(4 + c) for c in range(N_FEATS))
_F_A = _field(4 + N_FEATS)
_N_FWD_FIELDS = 5 + N_FEATS
# backward tile state: pixel x, y, transmittance, S (sum of later w_j g.f_j), n_last, dL/dout
_B_PX, _B_PY, _B_T, _B_S, _B_NL = (_field(k) for k in range(5))
_B_D0, _B_D1, _B_D2, _B_D3, _B_D4 = (_field(5 + c) for c in range(N_FEATS))
_B_A = _field(5 + N_FEATS)
_N_BWD_FIELDS = 6 + N_FEATS
_NEVER = np.float32(2.0**20)  # stop position of a pixel still compositing
_ZERO = np.float32(0.0)
_HALF = np.float32(0.5)
_ONE = np.float32(1.0)


@intrinsic
def _f32_from_bits(typingctx, bits):
    """int32 -> the float32 with those bits (a register move; vectorises)."""
    sig = types.float32(types.int32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())

    return sig, codegen


# exp2 by range reduction: 2^x = 2^n 2^f, n = round(x), f = x - n in [-1/2, 1/2] (exact), 2^f
# its degree-7 Taylor polynomial (truncation 5e-9, so float32 rounding dominates: ~1e-7
# relative), 2^n put into the exponent bits. Written out (math.exp is a libm call per lane) so
# the compositing loops vectorise; the kernels fold log2(e) into each Gaussian's conic.
_LOG2E = np.float32(1.4426950408889634)
_EXP2_C = tuple(np.float32(math.log(2.0) ** k / math.factorial(k)) for k in range(8))
_C0, _C1, _C2, _C3, _C4, _C5, _C6, _C7 = _EXP2_C
_EXP2_XMIN = np.float32(-126.0)  # 2^n stays a normal float32 above this


@numba.njit(inline="always")
def exp2_nonpos(x):
    """2^min(x, 0) for float32 x, relative error ~1e-7; inputs below -126 give 2^-126."""
    x = max(min(x, _ZERO), _EXP2_XMIN)
    n = np.floor(x + _HALF)
    f = x - n
    f2 = f * f  # Estrin's scheme: a shorter dependency chain than Horner's
    p = ((_C0 + _C1 * f) + (_C2 + _C3 * f) * f2) + ((_C4 + _C5 * f) + (_C6 + _C7 * f) * f2) * (f2 * f2)
    return p * _f32_from_bits((np.int32(n) + np.int32(127)) << np.int32(23))


@numba.njit(**_JIT)
def alpha_extents(params):
    """params (N,6) -> (N,3): half extents (px) of the box where opacity * G can reach
    ALPHA_MIN (0.5 d^T Sigma^-1 d <= log(opacity / ALPHA_MIN)), and that bound on the exponent."""
    n = params.shape[0]
    ext = np.zeros((n, 3), np.float32)
    for i in range(n):
        A = np.float64(params[i, 2])
        B = np.float64(params[i, 3])
        C = np.float64(params[i, 4])
        op = np.float64(params[i, 5])
        ext[i, 2] = np.float32(1.0)  # exponents are <= 0: nothing passes
        if op <= ALPHA_MIN:
            continue
        ext[i, 2] = np.float32(math.log(np.float64(ALPHA_MIN) / op))
        tau = 2.0 * math.log(op / np.float64(ALPHA_MIN)) * 1.001 + 1e-4  # margin for rounding
        det = A * C - B * B
        if det <= 0.0:
            continue
        ext[i, 0] = math.sqrt(tau * C / det) + 1e-3
        ext[i, 1] = math.sqrt(tau * A / det) + 1e-3
    return ext


@numba.njit(**_JIT)
def _argsort_positive(keys, idx):
    """idx (n,) int32 reordered so that keys[idx] ascends; keys (N,) float32 > 0 at idx (their
    bits then order as unsigned ints). LSD radix sort, 11 bits a pass: stable, O(n)."""
    bits = keys.view(np.uint32)
    n = idx.shape[0]
    tmp = np.empty_like(idx)
    count = np.empty(2049, np.int64)
    for shift in (0, 11, 22):
        count[:] = 0
        for j in range(n):
            count[((bits[idx[j]] >> np.uint32(shift)) & np.uint32(2047)) + 1] += 1
        for d in range(2048):
            count[d + 1] += count[d]
        for j in range(n):
            d = (bits[idx[j]] >> np.uint32(shift)) & np.uint32(2047)
            tmp[count[d]] = idx[j]
            count[d] += 1
        idx, tmp = tmp, idx
    return idx


@numba.njit(**_JIT)
def bin_tiles(params, ext, radii, z, width, height, ts):
    """params (N,6), ext (N,3) from alpha_extents, radii (N,) int (0 = culled), z (N,) camera
    depth -> (tile_start (T+1,) int64, glist (M,) int32): tile t's Gaussians are
    glist[tile_start[t]:tile_start[t+1]], near first (equal depths in index order). A tile
    lists a Gaussian when its 3-sigma square touches the tile (the torch reference's rule) and
    so does its alpha box (outside it every alpha is below ALPHA_MIN, so leaving those tiles out
    changes no pixel)."""
    n = params.shape[0]
    tiles_x = (width + ts - 1) // ts
    tiles_y = (height + ts - 1) // ts
    rect = np.zeros((n, 4), np.int64)  # tx0, tx1, ty0, ty1
    counts = np.zeros(tiles_x * tiles_y + 1, np.int64)
    n_vis = 0
    for i in range(n):
        r = radii[i]
        if r <= 0:
            continue
        u = params[i, 0]
        v = params[i, 1]
        rf = np.float32(r)
        tx0 = min(max(int(np.floor((u - rf) / ts)), 0), tiles_x)
        tx1 = min(max(int(np.floor((u + rf) / ts)) + 1, 0), tiles_x)
        ty0 = min(max(int(np.floor((v - rf) / ts)), 0), tiles_y)
        ty1 = min(max(int(np.floor((v + rf) / ts)) + 1, 0), tiles_y)
        # the pixels of the alpha box (as entry_box clips it), then their tiles
        px0 = max(int(np.ceil(u - ext[i, 0])), 0)
        px1 = min(int(np.floor(u + ext[i, 0])), width - 1)
        py0 = max(int(np.ceil(v - ext[i, 1])), 0)
        py1 = min(int(np.floor(v + ext[i, 1])), height - 1)
        if px1 < px0 or py1 < py0:
            continue
        tx0 = max(tx0, px0 // ts)
        tx1 = min(tx1, px1 // ts + 1)
        ty0 = max(ty0, py0 // ts)
        ty1 = min(ty1, py1 // ts + 1)
        if tx1 <= tx0 or ty1 <= ty0:
            continue
        rect[i, 0] = tx0
        rect[i, 1] = tx1
        rect[i, 2] = ty0
        rect[i, 3] = ty1
        n_vis += 1
        for ty in range(ty0, ty1):
            for tx in range(tx0, tx1):
                counts[ty * tiles_x + tx + 1] += 1
    order = np.empty(n_vis, np.int32)
    j = 0
    for i in range(n):
        if rect[i, 1] > rect[i, 0]:
            order[j] = i
            j += 1
    order = _argsort_positive(z, order)  # listed Gaussians are in front of the camera: z > 0
    tile_start = np.cumsum(counts)
    fill = tile_start[:-1].copy()
    glist = np.empty(tile_start[-1], np.int32)
    for j in range(n_vis):
        i = order[j]
        for ty in range(rect[i, 2], rect[i, 3]):
            for tx in range(rect[i, 0], rect[i, 1]):
                t = ty * tiles_x + tx
                glist[fill[t]] = i
                fill[t] += 1
    return tile_start, glist


# A packed entry (pack_entries): what a tile's pass reads of its Gaussian, one 64-byte row
_P_U, _P_V, _P_HA, _P_NB, _P_HC, _P_OP = 0, 1, 2, 3, 4, 5  # u, v, exponent coefficients (base 2), opacity
_P_F0 = 6  # .. _P_F0 + N_FEATS - 1: the composited features
_P_X0, _P_X1, _P_Y0, _P_Y1 = 11, 12, 13, 14  # the alpha box in image pixels, [x0, x1] x [y0, y1]
P_COLS = 16


@numba.njit(**_JIT)
def pack_entries(params, feats, ext, glist):
    """params (N,6), feats (N,N_FEATS), ext (N,3), glist (M,) -> (M, P_COLS) f32: entry k's
    Gaussian's u, v, -log2(e) A / 2, -log2(e) B, -log2(e) C / 2, opacity, feats and alpha box,
    in list order. A tile's pass then reads its entries as one contiguous run, where gathering
    three rows of per-Gaussian arrays at random cost a cache miss or more per entry (the
    arrays outgrow L2 at ~20k Gaussians); both passes share it."""
    n = params.shape[0]
    per = np.empty((n, P_COLS), np.float32)
    half = np.float32(-0.5)
    for g in range(n):
        u = params[g, 0]
        v = params[g, 1]
        per[g, _P_U] = u
        per[g, _P_V] = v
        per[g, _P_HA] = half * _LOG2E * params[g, 2]
        per[g, _P_NB] = -_LOG2E * params[g, 3]
        per[g, _P_HC] = half * _LOG2E * params[g, 4]
        per[g, _P_OP] = params[g, 5]
        for c in range(N_FEATS):
            per[g, _P_F0 + c] = feats[g, c]
        per[g, _P_X0] = np.float32(np.ceil(u - ext[g, 0]))
        per[g, _P_X1] = np.float32(np.floor(u + ext[g, 0]))
        per[g, _P_Y0] = np.float32(np.ceil(v - ext[g, 1]))
        per[g, _P_Y1] = np.float32(np.floor(v + ext[g, 1]))
        per[g, P_COLS - 1] = _ZERO
    out = np.empty((glist.shape[0], P_COLS), np.float32)
    for k in range(glist.shape[0]):
        g = glist[k]
        for c in range(P_COLS):
            out[k, c] = per[g, c]
    return out


@numba.njit(inline="always")
def entry_box(pk, k, ox, oy, w_t, h_t):
    """Packed entry k's alpha box in tile-local pixels, [bx0, bx1) x [by0, by1), clipped to the tile."""
    bx0 = max(int(pk[k, _P_X0]) - ox, 0)
    bx1 = min(int(pk[k, _P_X1]) - ox + 1, w_t)
    by0 = max(int(pk[k, _P_Y0]) - oy, 0)
    by1 = min(int(pk[k, _P_Y1]) - oy + 1, h_t)
    return bx0, bx1, by0, by1


@numba.njit(inline="always")
def _lane(lx, ly, ts):
    """Lane of tile pixel (lx, ly) within a field."""
    return np.uint64((lx // LANES) * ts * LANES + ly * LANES + lx % LANES)


@numba.njit(inline="always")
def _n_lanes(ts):
    return ((ts + LANES - 1) // LANES) * LANES * ts


@numba.njit(inline="always")
def _init_coords(st, f_px, f_py, ox, oy, ts):
    col = ts * LANES
    for xb in range((ts + LANES - 1) // LANES):
        for ly in range(ts):
            for j in range(LANES):
                i = np.uint64(xb * col + ly * LANES + j)
                st[f_px + i] = np.float32(ox + xb * LANES + j)
                st[f_py + i] = np.float32(oy + ly)


@numba.njit(inline="always", **_JIT)
def _alpha_run(st, f_px, f_py, f_a, start, stop, u, v, hA, nB, hC, op):
    """alpha (unclamped) of one Gaussian at the lanes [start, stop) into field f_a. A loop of its
    own: no loop-carried state, so the out-of-order core overlaps many lanes' exp chains."""
    for i in range(np.uint64(start), np.uint64(stop)):
        dx = st[f_px + i] - u
        dy = st[f_py + i] - v
        st[f_a + i] = op * exp2_nonpos((hA * dx + nB * dy) * dx + hC * dy * dy)


@numba.njit(inline="always", **_JIT)
def _forward_run(st, start, stop, u, v, hA, nB, hC, op, t_min, pos, f0, f1, f2, f3, f4):
    """Composite one Gaussian into the lanes [start, stop) of the forward state."""
    _alpha_run(st, _F_PX, _F_PY, _F_A, start, stop, u, v, hA, nB, hC, op)
    for i in range(np.uint64(start), np.uint64(stop)):
        a = min(st[_F_A + i], ALPHA_MAX)
        stop_i = st[_F_STOP + i]
        t = st[_F_T + i]
        a = a if a >= ALPHA_MIN else _ZERO
        a = a if stop_i > pos else _ZERO  # the pixel stopped at an earlier entry
        keep = np.float32(t * (_ONE - a) >= t_min)  # 0: this entry stops the pixel (not composited)
        a = a * keep
        st[_F_STOP + i] = (stop_i - pos) * keep + pos
        st[_F_T + i] = t * (_ONE - a)
        w = a * t
        st[_F_ACC0 + i] += w * f0
        st[_F_ACC1 + i] += w * f1
        st[_F_ACC2 + i] += w * f2
        st[_F_ACC3 + i] += w * f3
        st[_F_ACC4 + i] += w * f4


@numba.njit(**_JIT)
def _forward_tile(pk, tile_start, tile, width, height, ts, t_min, out, T_final, n_last, st):
    tiles_x = (width + ts - 1) // ts
    ox = (tile % tiles_x) * ts
    oy = (tile // tiles_x) * ts
    w_t = min(ts, width - ox)
    h_t = min(ts, height - oy)
    col = ts * LANES
    n_lanes = np.uint64(_n_lanes(ts))
    _init_coords(st, _F_PX, _F_PY, ox, oy, ts)
    for i in range(n_lanes):
        st[_F_T + i] = _ONE
        st[_F_STOP + i] = _NEVER
        st[_F_ACC0 + i] = _ZERO
        st[_F_ACC1 + i] = _ZERO
        st[_F_ACC2 + i] = _ZERO
        st[_F_ACC3 + i] = _ZERO
        st[_F_ACC4 + i] = _ZERO
    for ly in range(ts):  # lanes outside the image never composite
        for lx in range(((ts + LANES - 1) // LANES) * LANES):
            if lx >= w_t or ly >= h_t:
                st[_F_STOP + _lane(lx, ly, ts)] = _ZERO
    s0 = tile_start[tile]
    n = tile_start[tile + 1] - s0
    for k in range(s0, s0 + n):
        pos = k - s0
        if pos % 8 == 7:  # every pixel stopped: the rest of the list changes nothing
            n_live = 0
            for i in range(n_lanes):
                n_live += 1 if st[_F_STOP + i] == _NEVER else 0
            if n_live == 0:
                break
        bx0, bx1, by0, by1 = entry_box(pk, k, ox, oy, w_t, h_t)
        if bx1 <= bx0 or by1 <= by0:
            continue
        posf = np.float32(pos)
        for xb in range(bx0 // LANES, (bx1 - 1) // LANES + 1):
            _forward_run(st, xb * col + by0 * LANES, xb * col + by1 * LANES, pk[k, _P_U], pk[k, _P_V], pk[k, _P_HA],
                         pk[k, _P_NB], pk[k, _P_HC], pk[k, _P_OP], t_min, posf, pk[k, _P_F0], pk[k, _P_F0 + 1],
                         pk[k, _P_F0 + 2], pk[k, _P_F0 + 3], pk[k, _P_F0 + 4])
    nf = np.float32(n)
    for ly in range(h_t):
        for lx in range(w_t):
            i = _lane(lx, ly, ts)
            T_final[oy + ly, ox + lx] = st[_F_T + i]
            n_last[oy + ly, ox + lx] = np.int32(min(st[_F_STOP + i], nf))
            out[oy + ly, ox + lx, 0] = st[_F_ACC0 + i]
            out[oy + ly, ox + lx, 1] = st[_F_ACC1 + i]
            out[oy + ly, ox + lx, 2] = st[_F_ACC2 + i]
            out[oy + ly, ox + lx, 3] = st[_F_ACC3 + i]
            out[oy + ly, ox + lx, 4] = st[_F_ACC4 + i]


@numba.njit(**_JIT)
def forward_tiles(pk, tile_start, tiles, width, height, ts, t_min, out, T_final, n_last):
    """pk (M, P_COLS) the tile lists' entries (pack_entries). Composite the tiles listed in `tiles` into out (H,W,5) (alpha_k T_k feats_k summed),
    T_final (H,W) and n_last (H,W) int32 = how many entries of its tile's list each pixel
    considered (the list position of the entry that stopped it, else the list length). Tiles
    write disjoint pixels: threads may split `tiles`."""
    st = np.empty(_N_FWD_FIELDS * PMAX, np.float32)
    t_min32 = np.float32(t_min)
    for i in range(tiles.shape[0]):
        _forward_tile(pk, tile_start, tiles[i], width, height, ts, t_min32, out, T_final, n_last, st)


@numba.njit(inline="always", **_JIT_SUM)
def _backward_run(st, start, stop, u, v, hA, nB, hC, op, pos, f0, f1, f2, f3, f4):
    _alpha_run(st, _B_PX, _B_PY, _B_A, start, stop, u, v, hA, nB, hC, op)
    """One Gaussian over the lanes [start, stop) of the backward state, back to front: updates
    T and S there and returns its sums: dpow, dpow*dx, dpow*dy, dpow*dx*dx, dpow*dx*dy,
    dpow*dy*dy (dpow = dL/dexponent) and w*dL/dout per channel."""
    d0 = _ZERO
    d1 = _ZERO
    d2 = _ZERO
    d3 = _ZERO
    d4 = _ZERO
    for i in range(np.uint64(start), np.uint64(stop)):
        a_raw = st[_B_A + i]
        a = min(a_raw, ALPHA_MAX)
        a = a if a >= ALPHA_MIN else _ZERO
        a = a if st[_B_NL + i] > pos else _ZERO  # after the entry that stopped the pixel
        inv = _ONE / (_ONE - a)
        t = st[_B_T + i] * inv  # T before this entry
        st[_B_T + i] = t
        w = a * t
        g0 = st[_B_D0 + i]
        g1 = st[_B_D1 + i]
        g2 = st[_B_D2 + i]
        g3 = st[_B_D3 + i]
        g4 = st[_B_D4 + i]
        d0 += w * g0
        d1 += w * g1
        d2 += w * g2
        d3 += w * g3
        d4 += w * g4
        gf = g0 * f0 + g1 * f1 + g2 * f2 + g3 * f3 + g4 * f4  # dL/dw of this entry
        s = st[_B_S + i]
        d_alpha = t * gf - s * inv
        st[_B_S + i] = s + w * gf
        st[_B_A + i] = d_alpha * a if a_raw < ALPHA_MAX else _ZERO  # dL/dexponent; clamped alphas pass none
    s1 = _ZERO
    sx = _ZERO
    sy = _ZERO
    sxx = _ZERO
    sxy = _ZERO
    syy = _ZERO
    for i in range(np.uint64(start), np.uint64(stop)):
        dpow = st[_B_A + i]
        dx = st[_B_PX + i] - u
        dy = st[_B_PY + i] - v
        s1 += dpow
        sx += dpow * dx
        sy += dpow * dy
        sxx += dpow * dx * dx
        sxy += dpow * dx * dy
        syy += dpow * dy * dy
    return s1, sx, sy, sxx, sxy, syy, d0, d1, d2, d3, d4


@numba.njit(**_JIT_SUM)
def _backward_tile(params, pk, tile_start, glist, tile, T_final, n_last, dout, width, height, ts, rows, st,
                   direct):
    tiles_x = (width + ts - 1) // ts
    ox = (tile % tiles_x) * ts
    oy = (tile // tiles_x) * ts
    w_t = min(ts, width - ox)
    h_t = min(ts, height - oy)
    col = ts * LANES
    n_lanes = np.uint64(_n_lanes(ts))
    _init_coords(st, _B_PX, _B_PY, ox, oy, ts)
    for i in range(n_lanes):  # lanes outside the image: n_last 0, nothing composited
        st[_B_T + i] = _ONE
        st[_B_S + i] = _ZERO
        st[_B_NL + i] = _ZERO
        st[_B_D0 + i] = _ZERO
        st[_B_D1 + i] = _ZERO
        st[_B_D2 + i] = _ZERO
        st[_B_D3 + i] = _ZERO
        st[_B_D4 + i] = _ZERO
    k_max = 0
    for ly in range(h_t):
        for lx in range(w_t):
            i = _lane(lx, ly, ts)
            st[_B_T + i] = T_final[oy + ly, ox + lx]
            nl = n_last[oy + ly, ox + lx]
            k_max = max(k_max, nl)
            st[_B_NL + i] = np.float32(nl)
            st[_B_D0 + i] = dout[oy + ly, ox + lx, 0]
            st[_B_D1 + i] = dout[oy + ly, ox + lx, 1]
            st[_B_D2 + i] = dout[oy + ly, ox + lx, 2]
            st[_B_D3 + i] = dout[oy + ly, ox + lx, 3]
            st[_B_D4 + i] = dout[oy + ly, ox + lx, 4]
    s0 = tile_start[tile]
    half = np.float32(-0.5)
    for k in range(s0 + k_max - 1, s0 - 1, -1):
        bx0, bx1, by0, by1 = entry_box(pk, k, ox, oy, w_t, h_t)
        if bx1 <= bx0 or by1 <= by0:
            continue
        g = glist[k]
        u = pk[k, _P_U]
        v = pk[k, _P_V]
        op = pk[k, _P_OP]
        posf = np.float32(k - s0)
        s1 = sx = sy = sxx = sxy = syy = d0 = d1 = d2 = d3 = d4 = _ZERO
        for xb in range(bx0 // LANES, (bx1 - 1) // LANES + 1):
            r = _backward_run(st, xb * col + by0 * LANES, xb * col + by1 * LANES, u, v, pk[k, _P_HA], pk[k, _P_NB],
                              pk[k, _P_HC], op, posf, pk[k, _P_F0], pk[k, _P_F0 + 1], pk[k, _P_F0 + 2],
                              pk[k, _P_F0 + 3], pk[k, _P_F0 + 4])
            s1 += r[0]
            sx += r[1]
            sy += r[2]
            sxx += r[3]
            sxy += r[4]
            syy += r[5]
            d0 += r[6]
            d1 += r[7]
            d2 += r[8]
            d3 += r[9]
            d4 += r[10]
        A = params[g, 2]  # the conic itself for its gradient (one row, only for entries that have pixels)
        B = params[g, 3]
        C = params[g, 4]
        # exponent = -(A dx^2 + 2B dx dy + C dy^2) / 2 with dx = x - u, dy = y - v
        if direct:  # one thread: straight into the Gaussian's gradient
            rows[g, 0] += A * sx + B * sy
            rows[g, 1] += B * sx + C * sy
            rows[g, 2] += half * sxx
            rows[g, 3] += -sxy
            rows[g, 4] += half * syy
            rows[g, 5] += s1 / op
            rows[g, N_GRAD + 0] += d0
            rows[g, N_GRAD + 1] += d1
            rows[g, N_GRAD + 2] += d2
            rows[g, N_GRAD + 3] += d3
            rows[g, N_GRAD + 4] += d4
        else:
            rows[k, 0] = A * sx + B * sy
            rows[k, 1] = B * sx + C * sy
            rows[k, 2] = half * sxx
            rows[k, 3] = -sxy
            rows[k, 4] = half * syy
            rows[k, 5] = s1 / op
            rows[k, N_GRAD + 0] = d0
            rows[k, N_GRAD + 1] = d1
            rows[k, N_GRAD + 2] = d2
            rows[k, N_GRAD + 3] = d3
            rows[k, N_GRAD + 4] = d4


@numba.njit(**_JIT_SUM)
def backward_tiles(params, pk, tile_start, glist, tiles, T_final, n_last, dout, width, height, ts, rows,
                   direct=False):
    """pk: pack_entries of the forward pass; dout (H,W,5) = dL/dout -> rows (M, N_GRAD + 5) of the pairs of the listed tiles: du, dv,
    dA, dB, dC, dopacity, dfeats; row m belongs to Gaussian glist[m] (rows of different tiles
    are disjoint: threads may split `tiles`). Rows of entries no pixel composited are left as
    they are (the caller zeroes them). direct: rows is (N, N_GRAD + 5), one row per Gaussian,
    added to in list order (one thread over all tiles: no per-pair rows and no reduce)."""
    st = np.empty(_N_BWD_FIELDS * PMAX, np.float32)
    for i in range(tiles.shape[0]):
        _backward_tile(params, pk, tile_start, glist, tiles[i], T_final, n_last, dout, width, height, ts,
                       rows, st, direct)


@numba.njit(**_JIT)
def reduce_rows(rows, glist, n):
    """Sum per-pair rows (M,K) into per-Gaussian gradients (n,K)."""
    out = np.zeros((n, rows.shape[1]), np.float32)
    for m in range(glist.shape[0]):
        g = glist[m]
        for c in range(rows.shape[1]):
            out[g, c] += rows[m, c]
    return out


@numba.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def split_over_background(out, bg):
    """out (H,W,5) composited rgb, z, alpha; bg (3,) -> (rgb (H,W,3) = rgb + (1 - alpha) bg,
    depth (H,W), alpha (H,W)), each contiguous (numpy's broadcast over the strided 5-channel
    view costs as much as the projection)."""
    h, w = out.shape[0], out.shape[1]
    rgb = np.empty((h, w, 3), np.float32)
    depth = np.empty((h, w), np.float32)
    alpha = np.empty((h, w), np.float32)
    for i in range(h):
        for j in range(w):
            a = out[i, j, 4]
            t = np.float32(1.0) - a
            rgb[i, j, 0] = out[i, j, 0] + t * bg[0]
            rgb[i, j, 1] = out[i, j, 1] + t * bg[1]
            rgb[i, j, 2] = out[i, j, 2] + t * bg[2]
            depth[i, j] = out[i, j, 3]
            alpha[i, j] = a
    return rgb, depth, alpha


@numba.njit(nogil=True, cache=True, error_model="numpy", boundscheck=False)
def join_over_background(d_rgb, d_depth, d_alpha, bg, has_rgb, has_depth, has_alpha):
    """The gradient of split_over_background's outputs (each read only when its has_* is True;
    (H,W,3), (H,W), (H,W)) -> dL/dout (H,W,5)."""
    h, w = d_rgb.shape[0], d_rgb.shape[1]
    if not has_rgb:
        h, w = (d_depth.shape[0], d_depth.shape[1]) if has_depth else (d_alpha.shape[0], d_alpha.shape[1])
    dout = np.zeros((h, w, 5), np.float32)
    for i in range(h):
        for j in range(w):
            if has_rgb:
                g0, g1, g2 = d_rgb[i, j, 0], d_rgb[i, j, 1], d_rgb[i, j, 2]
                dout[i, j, 0] = g0
                dout[i, j, 1] = g1
                dout[i, j, 2] = g2
                dout[i, j, 4] = -(g0 * bg[0] + g1 * bg[1] + g2 * bg[2])
            if has_depth:
                dout[i, j, 3] = d_depth[i, j]
            if has_alpha:
                dout[i, j, 4] += d_alpha[i, j]
    return dout
