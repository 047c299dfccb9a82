"""CPU backend: EWA projection and tile compositing in numba kernels.

The projection (raster_cpu_project: N Gaussians, a few hundred flops each, its backward written
out) replaces the reference's autograd graph of small tensor ops; a camera pose that needs
gradients goes through the reference's project_ewa instead. The per-pixel work (binning, compositing, its backward)
runs in raster_cpu_kernels behind one torch.autograd.Function, so the optimiser, the losses and
density control see the same RenderOut as with the torch backend. The first call compiles the
kernels (or loads them from numba's cache, NUMBA_CACHE_DIR): the mapper's warmup() does it.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from rgs_edge.core.spans import span
from rgs_edge.errors import ConfigError
from rgs_edge.mapping.gaussians import Gaussians, view_colors
from rgs_edge.mapping.raster_cpu_project import project_ewa_cpu
from rgs_edge.mapping.raster_torch import project_ewa
from rgs_edge.mapping.camera import Camera, RasterSettings, RenderOut


MAX_TILE = 16  # raster_cpu_kernels.MAX_TILE (not imported here: that would compile numba on import)


def _kernels():
    from rgs_edge.mapping import raster_cpu_kernels as k

    return k


_POOL_LOCK = threading.Lock()
_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(threads: int) -> ThreadPoolExecutor:
    with _POOL_LOCK:
        if threads not in _POOLS:
            _POOLS[threads] = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="raster-cpu")
        return _POOLS[threads]


def _n_threads(threads: int) -> int:
    return threads if threads > 0 else max(1, len(os.sched_getaffinity(0)))


def _split_tiles(tile_start: np.ndarray, n: int) -> list[np.ndarray]:
    """Tiles with work, dealt round-robin by list length (longest first) into n shares."""
    counts = np.diff(tile_start)
    busy = np.nonzero(counts)[0]
    busy = busy[np.argsort(-counts[busy], kind="stable")]
    return [np.ascontiguousarray(busy[i::n]) for i in range(n) if busy[i::n].size]


def _run(fn, shares: list[np.ndarray], threads: int, *args) -> None:
    """fn(share, *args) for every share: on this thread when there is one, else on the pool
    (the kernels release the GIL); a kernel's exception is re-raised here."""
    if len(shares) <= 1:
        for sh in shares:
            fn(sh, *args)
        return
    futures = [_pool(threads).submit(fn, sh, *args) for sh in shares]
    for f in futures:
        f.result()


def rasterize_cpu(g: Gaussians, cam: Camera, settings: RasterSettings = RasterSettings()) -> RenderOut:
    """Render `g` from `cam` on the CPU: same outputs and gradients as rasterize_torch."""
    if not 1 <= settings.tile_size <= MAX_TILE:
        raise ConfigError(f"mapper.cpu_tile_size: the cpu backend's tiles are 1..{MAX_TILE} px, "
                          f"got {settings.tile_size}")
    if cam.T_cw.requires_grad or g.means.dtype != torch.float32 or g.means.device.type != "cpu":
        means2d, z, conics, radii = project_ewa(g, cam, settings)
    else:
        means2d, z, conics, radii = project_ewa_cpu(g.means, g.log_scales, g.quats_wxyz, cam, settings)
    colors = view_colors(g, cam.T_cw)
    feats = torch.cat([colors, z[:, None], torch.ones_like(z)[:, None]], -1)  # rgb, z, 1
    img = _Composite.apply(means2d, conics, torch.sigmoid(g.logit_opacities), feats, radii, z.detach(),
                           cam.width, cam.height, settings)
    acc = img[..., 4]
    bg = torch.tensor(settings.background, device=img.device, dtype=img.dtype)
    rgb = img[..., :3] + (1.0 - acc)[..., None] * bg
    return RenderOut(rgb=rgb, depth=img[..., 3], alpha=acc, means2d=means2d, radii=radii)


def _f32(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)


class _Composite(torch.autograd.Function):
    """(means2d (N,2), conics (N,3), opacities (N,), feats (N,F)) -> image (H,W,F)."""

    @staticmethod
    def forward(ctx, means2d, conics, opacities, feats, radii, z, width: int, height: int,
                settings: RasterSettings):
        k = _kernels()
        ts = settings.tile_size
        params = np.empty((means2d.shape[0], 6), np.float32)
        params[:, 0:2] = _f32(means2d)
        params[:, 2:5] = _f32(conics)
        params[:, 5] = _f32(opacities)
        feats_np = _f32(feats)
        radii_np = np.ascontiguousarray(radii.cpu().numpy(), dtype=np.int64)
        with span("mapper.raster.bin"):
            ext = k.alpha_extents(params)
            tile_start, glist = k.bin_tiles(params, ext, radii_np, _f32(z), width, height, ts)
        threads = _n_threads(settings.threads)
        shares = _split_tiles(tile_start, threads)
        out = np.zeros((height, width, feats_np.shape[1]), np.float32)
        T_final = np.ones((height, width), np.float32)
        n_last = np.zeros((height, width), np.int32)
        t_min = float(settings.min_transmittance)

        def fwd(share):
            k.forward_tiles(params, feats_np, ext, tile_start, glist, share, width, height, ts, t_min, out,
                            T_final, n_last)

        with span("mapper.raster.forward"):
            _run(fwd, shares, threads)
        ctx.state = (params, feats_np, ext, tile_start, glist, T_final, n_last, width, height, ts, shares, threads)
        ctx.dtype = means2d.dtype
        return torch.from_numpy(out).to(means2d.dtype)

    @staticmethod
    def backward(ctx, dout):
        k = _kernels()
        params, feats_np, ext, tile_start, glist, T_final, n_last, width, height, ts, shares, threads = ctx.state
        dout_np = _f32(dout)
        rows = np.zeros((glist.shape[0], k.N_GRAD + feats_np.shape[1]), np.float32)

        def bwd(share):
            k.backward_tiles(params, feats_np, ext, tile_start, glist, share, T_final, n_last, dout_np, width,
                             height, ts, rows)

        with span("mapper.raster.backward"):
            _run(bwd, shares, threads)
        with span("mapper.raster.reduce"):
            grad = torch.from_numpy(k.reduce_rows(rows, glist, params.shape[0])).to(ctx.dtype)
        n_g = k.N_GRAD
        return (grad[:, 0:2], grad[:, 2:5], grad[:, 5], grad[:, n_g:], None, None, None, None, None)
