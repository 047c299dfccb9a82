"""Mapper step time, torch reference against the cpu backend, side by side in one run.

One map is built with the cpu backend at the largest resolution from keyframes of a generated
sequence (ground-truth poses, the profile's losses and learning rates; seeds on a denser depth
grid than the profile's, `seed_stride`, so the map holds as many Gaussians as the running mapper
near its cap, ~20-30k: a bench of a small map would time fixed costs, not the rasterizer). At
each resolution both backends then run the same optimisation steps (render + loss + backward + optimiser step, no density
control) from copies of that map, with the same view order and the same thread count
(torch.set_num_threads for torch, mapper.threads for cpu), their steps taken in turn (a torch
step, a cpu step, ...) so that a drift of the shared machine's speed reaches both alike. Step time is measured as process
CPU time (every thread of the process: fair to both, and robust to other load on a shared
machine) and wall time; PSNR is that of each backend's map over the stored keyframes after
its steps (rendered with the same renderer).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rgs_edge.core.types import Keyframe, Mask
from rgs_edge.mapping.density import GradStats

BACKENDS = ("torch", "cpu")


@dataclass
class StepRow:
    resolution: str
    backend: str
    threads: int
    n_gaussians: int
    cpu_ms_p50: float
    cpu_ms_p95: float
    wall_ms_p50: float
    wall_ms_p95: float
    psnr_db: float
    steps: int


@dataclass
class MapperStepsResult:
    sequence: str
    keyframes: int
    rows: list[StepRow]


def _keyframes(sequence: str, cfg, n_keyframes: int, every: int) -> list[Keyframe]:
    from rgs_edge.errors import EndOfStream, SourceError
    from rgs_edge.sources.factory import open_source

    src = open_source(sequence, cfg)
    gt = src.groundtruth()
    if gt is None:
        raise SourceError(f"{sequence}: no ground truth; the step bench maps with ground-truth poses")
    ts, poses = gt
    ts = np.asarray(ts)
    kfs: list[Keyframe] = []
    src.open()
    try:
        while len(kfs) < n_keyframes:
            try:
                f = src.read()
            except EndOfStream:
                break
            if f is None or f.frame_id % every:
                continue
            j = int(np.argmin(np.abs(ts - f.t_sensor_s)))
            h, w = f.rgb.shape[:2]
            kfs.append(Keyframe(len(kfs), f, poses[j], Mask.empty(f.frame_id, h, w)))
    finally:
        src.close()
    return kfs


def _mapper(cfg_mapper, backend: str, scale: float):
    from rgs_edge.mapping.mapper import GaussianMapper

    # No density control: both backends must optimise the same set of Gaussians.
    densify = dataclasses.replace(cfg_mapper.densify, every=0, opacity_reset_every=0)
    return GaussianMapper(dataclasses.replace(cfg_mapper, backend=backend, resolution_scale=scale,
                                              holdout_every=0, densify=densify))


def _time_steps_interleaved(ms: dict, n_steps: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """n_steps steps of every mapper of `ms`, taken in turn (one of each, then the next round), so
    that a shared machine's changing speed slows every backend alike -> per backend (cpu ms, wall
    ms) per step."""
    times = {k: ([], []) for k in ms}
    for _ in range(n_steps):
        for k, m in ms.items():
            c0, w0 = time.process_time_ns(), time.perf_counter_ns()
            m.step()
            times[k][0].append((time.process_time_ns() - c0) / 1e6)
            times[k][1].append((time.perf_counter_ns() - w0) / 1e6)
    return {k: (np.array(c), np.array(w)) for k, (c, w) in times.items()}


def _psnr(m) -> float:
    from rgs_edge.mapping.camera import Camera
    from rgs_edge.mapping.losses import psnr
    from rgs_edge.mapping.rasterizer import rasterize

    vals = []
    g, i = m.gaussians(), m.intr
    with torch.no_grad():
        for v in m.views:
            out = rasterize(g, Camera(v.T_cw, i.fx, i.fy, i.cx, i.cy, i.width, i.height), m.raster)
            vals.append(psnr(out.rgb.clamp(0, 1), v.rgb_u8.float() / 255.0))
    return float(np.mean(vals))


def bench_mapper_steps(cfg, sequence: str, *, scales: tuple[float, ...] = (0.25, 0.5), n_keyframes: int = 6,
                       keyframe_every: int = 8, iterations_per_kf: int = 10, n_steps: int = 12,
                       seed_stride: int = 2) -> MapperStepsResult:
    """cfg: RunConfig (its mapper section: losses, lr, threads, tile sizes). The map is built once
    at max(scales) from n_keyframes keyframes (every keyframe_every-th frame), seeded every
    seed_stride mapping pixels, iterations_per_kf cpu steps each; every resolution then times
    n_steps steps per backend on copies of it (the first one of each is not timed: warm-up)."""
    kfs = _keyframes(sequence, cfg, n_keyframes, keyframe_every)
    threads = cfg.mapper.threads if cfg.mapper.threads > 0 else torch.get_num_threads()
    rows: list[StepRow] = []
    torch_threads0 = torch.get_num_threads()
    dense = dataclasses.replace(cfg.mapper, seed_points=dataclasses.replace(cfg.mapper.seed_points,
                                                                            stride=seed_stride))
    try:
        torch.set_num_threads(threads)
        builder = _mapper(dense, "cpu", max(scales))
        for kf in kfs:
            builder.insert_keyframe(kf)
            for _ in range(iterations_per_kf):
                builder.step()
        snap = builder.gaussians()  # world frame: the same map at every resolution
        for scale in scales:
            views = _mapper(cfg.mapper, "cpu", scale)  # the keyframes' views at this resolution
            for kf in kfs:
                views.insert_keyframe(kf)
            ms = {}
            for backend in BACKENDS:
                m = _mapper(cfg.mapper, backend, scale)
                m.views, m.intr, m.scene_extent = views.views, views.intr, builder.scene_extent
                m.opt.edit(None, snap)  # a fresh copy of the same map for each backend
                m.stats = GradStats.zeros(len(m.opt), m.device)
                m.rng = np.random.default_rng(0)
                m.step()  # warm-up, not timed
                ms[backend] = m
            times = _time_steps_interleaved(ms, n_steps)
            for backend, m in ms.items():
                cpu, wall = times[backend]
                rows.append(StepRow(f"{m.intr.width}x{m.intr.height}", backend,
                                    threads if backend == "cpu" else torch.get_num_threads(), len(m.opt),
                                    float(np.percentile(cpu, 50)), float(np.percentile(cpu, 95)),
                                    float(np.percentile(wall, 50)), float(np.percentile(wall, 95)),
                                    _psnr(m), n_steps))
    finally:
        torch.set_num_threads(torch_threads0)
    return MapperStepsResult(sequence, len(kfs), rows)


def format_mapper_steps(res: MapperStepsResult) -> str:
    lines = [f"mapper step time (render + loss + backward + optimiser step), {res.keyframes} keyframes of "
             f"{res.sequence}, same map and views per resolution; process CPU ms (all threads) and wall ms:",
             f"  {'resolution':10s} {'backend':7s} {'thr':>3s} {'Gaussians':>9s} {'cpu p50':>8s} {'cpu p95':>8s}"
             f" {'wall p50':>8s} {'wall p95':>8s} {'PSNR dB':>7s} {'x faster':>8s}"]
    by_res: dict[str, dict[str, StepRow]] = {}
    for r in res.rows:
        by_res.setdefault(r.resolution, {})[r.backend] = r
    for reso, rs in by_res.items():
        ref = rs.get("torch")
        for b in BACKENDS:
            r = rs.get(b)
            if r is None:
                continue
            ratio = f"{ref.cpu_ms_p50 / r.cpu_ms_p50:8.1f}" if ref is not None and r.cpu_ms_p50 > 0 else "     n/a"
            lines.append(f"  {reso:10s} {b:7s} {r.threads:3d} {r.n_gaussians:9d} {r.cpu_ms_p50:8.1f}"
                         f" {r.cpu_ms_p95:8.1f} {r.wall_ms_p50:8.1f} {r.wall_ms_p95:8.1f} {r.psnr_db:7.2f} {ratio}")
    lines.append("  x faster = torch cpu p50 / this backend's cpu p50 (same run, same steps)")
    return "\n".join(lines)


def default_sequence(out: Path, frames: int, seed: int) -> str:
    """Generate (once) the static sequence the step bench maps -> its source spec."""
    from rgs_edge.sources.synth import generate

    return f"tum:{generate('static', out / 'seq' / f'static-{frames}-{seed}', n_frames=frames, seed=seed)}"
