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


@numba.njit(cache=False)
def _exp_many(x):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = k.exp_nonpos(x[i])
    return out


def test_exp_nonpos_is_accurate_to_float32_rounding():
    rng = np.random.default_rng(0)
    # the range compositing needs (alpha >= 1/255 means exponents above about -5.6) and beyond
    x = np.concatenate([-rng.random(200_000) * 6.0, -rng.random(50_000) * 87.0,
                        np.array([0.0, -1e-8, -0.5, -np.log(2.0), -86.9])]).astype(np.float32)
    got = _exp_many(x).astype(np.float64)
    want = np.exp(x.astype(np.float64))
    assert float(np.max(np.abs(got - want) / want)) < 2.5e-7
    assert float(_exp_many(np.zeros(1, np.float32))[0]) == 1.0


def test_exp_nonpos_clamps_positive_and_very_negative_inputs():
    got = _exp_many(np.array([3.0, 1e-3, -200.0, -np.inf], np.float32))
    assert got[0] == 1.0 and got[1] == 1.0
    assert 0.0 < got[2] <= np.exp(-86.9) and got[3] == got[2]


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
