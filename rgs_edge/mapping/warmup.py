"""One mapping step before the first keyframe: loads (and on first use compiles) the rasterizer's
kernels and the losses' (the cpu backend's fused photometric and depth losses are numba too), so
that cost falls before the service's READY=1 and not on the robot's first keyframe, whose
budget is CPU time.

gsplat's PyPI wheel carries no CUDA binaries: its first call JIT-compiles them (minutes on a
Jetson), into torch's extensions folder (TORCH_EXTENSIONS_DIR; the unit points it into its
StateDirectory), and later starts load them in seconds.
"""

from __future__ import annotations

import time

import torch

from rgs_edge.mapping.camera import Camera, RasterSettings
from rgs_edge.mapping.gaussians import random_gaussians
from rgs_edge.mapping.losses import depth_l1, photometric_loss
from rgs_edge.mapping.rasterizer import rasterize

_WARM_W, _WARM_H = 64, 48


def warm_rasterizer(settings: RasterSettings, device: torch.device | str, sh_degree: int = 0,
                    n_gaussians: int = 256, ssim_lambda: float = 0.2) -> float:
    """Forward, the mapper's losses (photometric with a per-pixel weight, depth) and backward of
    a small random scene with `settings.backend` on `device`, as a mapping step does; returns the
    seconds it took (the compile, the first time)."""
    dev = torch.device(device)
    t0 = time.perf_counter()
    g = random_gaussians(n_gaussians, sh_degree=sh_degree, seed=0).to(dev)
    for t in g.tensors().values():
        t.requires_grad_(True)
    cam = Camera(torch.eye(4, device=dev), 60.0, 60.0, (_WARM_W - 1) / 2, (_WARM_H - 1) / 2, _WARM_W, _WARM_H)
    out = rasterize(g, cam, settings)
    out.retain_means2d_grad()
    gen = torch.Generator().manual_seed(0)
    target = torch.rand(_WARM_H, _WARM_W, 3, generator=gen).to(dev)
    weight = torch.rand(_WARM_H, _WARM_W, generator=gen).to(dev)
    depth_m = (1.0 + torch.rand(_WARM_H, _WARM_W, generator=gen)).to(dev)
    loss = photometric_loss(out.rgb, target, weight, ssim_lambda) + depth_l1(out.depth, depth_m, None)
    (loss + out.alpha.sum()).backward()
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    return time.perf_counter() - t0
