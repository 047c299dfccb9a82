"""The cpu rasterizer's kernels on their own: the polynomial exponential the compositing loops
use instead of libm's, and the tile-size limit of their lane layout."""

from __future__ import annotations

import numba
import numpy as np
import pytest
import torch

from rgs_edge.errors import ConfigError
from rgs_edge.mapping import raster_cpu_kernels as k
from rgs_edge.mapping.camera import Camera, RasterSettings
from rgs_edge.mapping.gaussians import random_gaussians
from rgs_edge.mapping.rasterizer import rasterize


@numba.njit(cache=False, fastmath={"contract"})
def _exp2_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = k.exp2_nonpos(x[i])
    return out


def test_exp2_nonpos_is_accurate_to_float32_rounding():
    rng = np.random.default_rng(0)
    # the range compositing needs (alpha >= 1/255 means exponents above about -8 in base 2) and beyond
    x = np.concatenate([-rng.random(200_000) * 9.0, -rng.random(50_000) * 126.0,
                        np.array([0.0, -1e-8, -0.5, -0.49999997, -1.0, -125.9])]).astype(np.float32)
    got = _exp2_many(x).astype(np.float64)
    want = np.exp2(x.astype(np.float64))
    assert float(np.max(np.abs(got - want) / want)) < 2.0e-7
    assert float(_exp2_many(np.zeros(1, np.float32))[0]) == 1.0


def test_exp2_nonpos_clamps_positive_and_very_negative_inputs():
    got = _exp2_many(np.array([3.0, 1e-3, -200.0, -np.inf], np.float32))
    assert got[0] == 1.0 and got[1] == 1.0
    assert 0.0 < got[2] <= np.exp2(-125.9) and got[3] == got[2]


@pytest.mark.parametrize("tile_size", [3, 12, 16])
def test_tile_sizes_that_are_not_a_lane_multiple_match_reference(tile_size):
    g = random_gaussians(300, seed=11, spread=0.8, center_z=2.0)
    cam = Camera(torch.eye(4), 55.0, 52.0, 31.5, 23.5, 64, 48)
    with torch.no_grad():
        ref = rasterize(g, cam, RasterSettings(backend="torch", tile_size=tile_size))
        out = rasterize(g, cam, RasterSettings(backend="cpu", tile_size=tile_size, threads=1))
    assert float((out.rgb - ref.rgb).norm() / ref.rgb.norm()) < 1e-4
    assert float((out.alpha - ref.alpha).norm() / ref.alpha.norm()) < 1e-4


def test_tiles_larger_than_the_lane_layout_are_refused():
    g = random_gaussians(10, seed=0)
    cam = Camera(torch.eye(4), 55.0, 52.0, 31.5, 23.5, 64, 48)
    with pytest.raises(ConfigError, match="cpu_tile_size"):
        rasterize(g, cam, RasterSettings(backend="cpu", tile_size=k.MAX_TILE + 1))


def test_backend_checks_the_kernels_tile_limit():
    from rgs_edge.mapping import raster_cpu

    assert raster_cpu.MAX_TILE == k.MAX_TILE


def test_radix_argsort_is_a_stable_ascending_sort_of_positive_floats():
    rng = np.random.default_rng(3)
    z = np.concatenate([rng.random(5000) * 20.0 + 1e-3, np.full(300, 2.5), [1e-30, 3e38]]).astype(np.float32)
    idx = np.flatnonzero(rng.random(z.size) < 0.8).astype(np.int32)
    got = k._argsort_positive(z, idx.copy())
    want = idx[np.argsort(z[idx], kind="stable")]
    np.testing.assert_array_equal(got, want)


def test_tile_lists_are_depth_ordered_and_drop_only_tiles_the_alpha_box_misses():
    ts, w, h = 8, 64, 48
    rng = np.random.default_rng(5)
    n = 400
    params = np.zeros((n, 6), np.float32)
    params[:, 0] = rng.uniform(-20, w + 20, n)
    params[:, 1] = rng.uniform(-20, h + 20, n)
    sig = rng.uniform(0.3, 6.0, n)
    params[:, 2] = 1.0 / sig**2
    params[:, 4] = 1.0 / sig**2
    params[:, 5] = rng.uniform(0.001, 1.0, n)
    radii = np.ceil(3.0 * sig).astype(np.int64)
    z = rng.uniform(0.5, 5.0, n).astype(np.float32)
    ext = k.alpha_extents(params)
    tile_start, glist = k.bin_tiles(params, ext, radii, z, w, h, ts)
    # every Gaussian's own packed row (a list of all of them) gives its alpha box
    pk_all = k.pack_entries(params, np.zeros((n, k.N_FEATS), np.float32), ext, np.arange(n, dtype=np.int32))
    tiles_x = -(-w // ts)
    for t in range(tile_start.size - 1):
        ids = glist[tile_start[t]:tile_start[t + 1]]
        assert np.all(np.diff(z[ids]) >= 0)
        ox, oy = (t % tiles_x) * ts, (t // tiles_x) * ts
        for i in range(n):
            u, v, r = params[i, 0], params[i, 1], radii[i]
            in_square = (np.floor((u - r) / ts) <= t % tiles_x <= np.floor((u + r) / ts)
                         and np.floor((v - r) / ts) <= t // tiles_x <= np.floor((v + r) / ts))
            bx0, bx1, by0, by1 = k.entry_box(pk_all, i, ox, oy, min(ts, w - ox), min(ts, h - oy))
            assert (i in ids) == (in_square and bx1 > bx0 and by1 > by0)
