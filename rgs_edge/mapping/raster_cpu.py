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
    rgb, depth, acc = _Composite.apply(means2d, conics, g.logit_opacities, view_colors(g, cam.T_cw), z, radii,
                                       cam.width, cam.height, settings)
    return RenderOut(rgb=rgb, depth=depth, alpha=acc, means2d=means2d, radii=radii)


def _f32(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    """float32 logistic without overflow (exp of -|x| only), as torch.sigmoid."""
    e = np.exp(-np.abs(x))
    return np.where(x >= 0, 1.0 / (1.0 + e), e / (1.0 + e)).astype(np.float32)


class _Composite(torch.autograd.Function):
    """(means2d (N,2), conics (N,3), logit_opacities (N,), colors (N,3), z (N,)) -> (rgb (H,W,3)
    over the background, depth (H,W) = sum w z, alpha (H,W)).

    The opacity's sigmoid, the per-Gaussian features (rgb, z, 1) and the background blend are
    done here in numpy, forward and backward, instead of as autograd ops around the kernels:
    each of those is a graph node with its own image- or Gaussian-sized buffers, and together
    they cost more than the projection."""

    @staticmethod
    def forward(ctx, means2d, conics, logit_opacities, colors, z, radii, width: int, height: int,
                settings: RasterSettings):
        k = _kernels()
        ts = settings.tile_size
        n = means2d.shape[0]
        params = np.empty((n, 6), np.float32)
        params[:, 0:2] = _f32(means2d)
        params[:, 2:5] = _f32(conics)
        params[:, 5] = _sigmoid(_f32(logit_opacities))
        z_np = _f32(z)
        feats_np = np.empty((n, 5), np.float32)  # rgb, z, 1: colour, depth and alpha in one pass
        feats_np[:, 0:3] = _f32(colors)
        feats_np[:, 3] = z_np
        feats_np[:, 4] = 1.0
        radii_np = np.ascontiguousarray(radii.cpu().numpy(), dtype=np.int64)
        with span("mapper.raster.bin"):
            ext = k.alpha_extents(params)
            tile_start, glist = k.bin_tiles(params, ext, radii_np, z_np, width, height, ts)
            pk = k.pack_entries(params, feats_np, ext, glist)
        threads = _n_threads(settings.threads)
        shares = _split_tiles(tile_start, threads)
        out = np.zeros((height, width, feats_np.shape[1]), np.float32)
        T_final = np.ones((height, width), np.float32)
        n_last = np.zeros((height, width), np.int32)
        t_min = float(settings.min_transmittance)

        def fwd(share):
            k.forward_tiles(pk, tile_start, share, width, height, ts, t_min, out, T_final, n_last)

        with span("mapper.raster.forward"):
            _run(fwd, shares, threads)
        bg = np.asarray(settings.background, np.float32)
        rgb, depth, acc = k.split_over_background(out, bg)
        ctx.state = (params, pk, tile_start, glist, T_final, n_last, width, height, ts, shares, threads, bg)
        ctx.dtype = dt = means2d.dtype
        return torch.from_numpy(rgb).to(dt), torch.from_numpy(depth).to(dt), torch.from_numpy(acc).to(dt)

    @staticmethod
    def backward(ctx, d_rgb, d_depth, d_alpha):
        k = _kernels()
        params, pk, tile_start, glist, T_final, n_last, width, height, ts, shares, threads, bg = ctx.state
        none = np.zeros((1, 1, 3), np.float32)
        dout_np = k.join_over_background(none if d_rgb is None else _f32(d_rgb),
                                         none[..., 0] if d_depth is None else _f32(d_depth),
                                         none[..., 0] if d_alpha is None else _f32(d_alpha), bg,
                                         d_rgb is not None, d_depth is not None, d_alpha is not None)
        n_cols = k.N_GRAD + k.N_FEATS
        if len(shares) <= 1:  # one thread: into the Gaussians' rows directly, in tile order
            grad = np.zeros((params.shape[0], n_cols), np.float32)
            with span("mapper.raster.backward"):
                for share in shares:
                    k.backward_tiles(params, pk, tile_start, glist, share, T_final, n_last, dout_np, width, height,
                                     ts, grad, True)
        else:  # threads write disjoint per-pair rows, summed per Gaussian in list order
            rows = np.zeros((glist.shape[0], n_cols), np.float32)

            def bwd(share):
                k.backward_tiles(params, pk, tile_start, glist, share, T_final, n_last, dout_np, width, height, ts,
                                 rows, False)

            with span("mapper.raster.backward"):
                _run(bwd, shares, threads)
            with span("mapper.raster.reduce"):
                grad = k.reduce_rows(rows, glist, params.shape[0])
        n_g, dt = k.N_GRAD, ctx.dtype
        op = params[:, 5]
        d_logit = grad[:, 5] * op * (1.0 - op)  # sigmoid'
        g_t = torch.from_numpy(grad).to(dt)
        return (g_t[:, 0:2], g_t[:, 2:5], torch.from_numpy(d_logit).to(dt), g_t[:, n_g:n_g + 3], g_t[:, n_g + 3],
                None, None, None, None)
