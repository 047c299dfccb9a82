"""Mapper section of the config (3D Gaussian Splatting, budgeted).

Every key is documented here, once. Profiles set them under `mapper:`; the CPU defaults below
are what the CPU profile runs (reduced resolution, SH degree 0, the cpu backend).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from rgs_edge.errors import ConfigError


@dataclass(frozen=True, slots=True)
class LearningRates:
    """Adam learning rates per parameter group (3DGS's, tuned on synth:static at 160x120)."""

    means: float = 3.0e-4  # metres per step
    log_scales: float = 5.0e-3
    quats: float = 1.0e-3
    logit_opacities: float = 5.0e-2
    # high: on the CPU a keyframe gets few iterations (`rgs-edge bench mapper` shows the gain)
    sh_dc: float = 1.0e-2
    sh_rest: float = 5.0e-4  # 1/20 of the DC rate, as 3DGS does


@dataclass(frozen=True, slots=True)
class BudgetConfig:
    """Per-keyframe work limits and the map's size caps (DESIGN.md back-pressure)."""

    # Time the mapper may spend on one keyframe: seeding + refinement until the next one, on
    # `clock`.
    time_s: float = 2.0
    # Mapper time per second of input (sensor time), 0 = off: a keyframe's budget is then
    # min(time_s, share_s_per_s * the sensor time since the previous keyframe the mapper took),
    # so the mapper spends the same per second of input however often keyframes come (a fast
    # camera makes them several times as often, and at time_s each the offline pipeline's
    # throughput fell with the camera's speed). The first keyframe gets time_s.
    share_s_per_s: float = 0.0
    # "wall": time_s is wall time (a live camera's keyframes arrive in wall time); "thread": the
    # mapper thread's CPU time, so a keyframe gets the same work however loaded the CPU is, and
    # more iterations as steps get cheaper (the cpu backend's kernels run on the mapper thread
    # when mapper.threads is 1; with more kernel threads their pool's time is not counted).
    clock: Literal["wall", "thread"] = "wall"
    # Optimisation iterations per keyframe (refinement stops at whichever budget runs out first).
    iterations: int = 60
    # Iterations a new keyframe always gets before interrupt() can stop refinement
    # (accepts_keyframes() is False until they are done, so a keyframe flood cannot starve it).
    min_iterations: int = 10
    # Hard cap on the number of Gaussians (seeding and densification fill up to it, never past).
    max_gaussians: int = 60_000
    # Cap on the mapper's own tensors (Gaussians with gradients and Adam moments + stored
    # keyframes), in MiB; the Gaussian cap is lowered so that the estimate stays under it.
    max_memory_mb: float = 512.0
    # After the last keyframe, refine over all stored keyframes alike for this long (on `clock`;
    # 0 = no final pass). It runs after the last frame's pose is out, before the final save.
    final_time_s: float = 0.0
    # At the Gaussian cap, a keyframe may evict up to this fraction of the cap (the least opaque
    # Gaussians) to seed where the map does not explain it: a capped map otherwise stops growing
    # into new parts of the scene, and every later view of them renders holes. 0 = never evict.
    evict_fraction: float = 0.0
    # Keyframes kept for re-training (oldest non-window ones are dropped at random past it).
    max_keyframes: int = 400
    # ... and at most this many MiB of them (rgb, depth and weight at the mapping resolution:
    # ~0.85 MiB a keyframe at 320x240), dropped the same way; 0 = the count cap only. The count
    # alone bounds the store at a size that depends on the resolution.
    max_keyframes_mb: float = 0.0


@dataclass(frozen=True, slots=True)
class MapKeyframeConfig:
    """Which tracker keyframes the mapper trains on (mapping/keyframe_select.py): one goes to
    the mapper when, since the last one that did, the camera moved at least min_translation_m,
    or turned at least min_rotation_deg, or max_interval_s passed. All 0 = every keyframe."""

    min_translation_m: float = 0.0
    min_rotation_deg: float = 0.0
    max_interval_s: float = 0.0


@dataclass(frozen=True, slots=True)
class DensifyConfig:
    """Adaptive density control (clone / split / prune / opacity reset)."""

    # Densify and prune every this many iterations (0 = never).
    every: int = 100
    # Start densifying after this many iterations of the whole run.
    start_after: int = 100
    # Mean view-space positional gradient (NDC units, as 3DGS) above which a Gaussian is densified.
    grad_threshold: float = 2.0e-4
    # Gaussians with max scale below this fraction of the scene extent are cloned, above it split.
    percent_dense: float = 0.01
    # Prune Gaussians whose opacity falls below this.
    min_opacity: float = 0.01
    # Prune Gaussians larger than this fraction of the scene extent (world size).
    max_world_scale: float = 0.1
    # Prune Gaussians whose projected radius exceeds this fraction of the image width.
    max_screen_fraction: float = 0.25
    # Reset opacities every this many iterations of the run (0 = never).
    opacity_reset_every: int = 3000
    # Opacities are clamped down to this value at a reset.
    opacity_reset_value: float = 0.05


@dataclass(frozen=True, slots=True)
class SeedConfig:
    """New Gaussians from a keyframe's tracked features and depth, where the map does not yet
    explain the view (mapping/seeding.py)."""

    # Seed at the keyframe's tracked keypoints (Keyframe.keypoints_px) when it has them.
    use_keypoints: bool = True
    # Depth-grid spacing (px at the mapping resolution): a grid pixel is seeded when no keypoint
    # falls in its stride x stride cell, so textureless regions are covered too.
    stride: int = 2
    # A pixel needs new Gaussians if the rendered accumulated alpha is below this ...
    alpha_threshold: float = 0.5
    # ... or the rendered depth lies behind the measured one by more than this fraction of it.
    depth_rel_threshold: float = 0.1
    # Colour a seed with the mean of its grid cell (the stride | 1 square around it) instead of
    # the pixel under it: a seed is about a cell wide, and the texture finer than the grid the
    # one pixel carries is aliasing a blob of that size cannot show (mapping/seeding.py).
    cell_colour: bool = False
    # Initial opacity of a new Gaussian.
    init_opacity: float = 0.8
    # Initial std-dev = this x mean 3D distance to the `knn` nearest fellow seeds ...
    scale_factor: float = 0.7
    knn: int = 3
    # ... clamped to [min_scale_px, max_scale_px] pixel footprints (depth / focal) at the seed.
    min_scale_px: float = 0.5
    max_scale_px: float = 8.0
    # Depth range (m) accepted for seeding.
    min_depth_m: float = 0.1
    max_depth_m: float = 10.0


@dataclass(frozen=True, slots=True)
class MapperConfig:
    # Run the mapper stage at all.
    enabled: bool = False
    # Rasterizer: "cpu" = numba kernels (mapping/raster_cpu.py, CPU only), "torch" = the
    # pure-PyTorch tile rasterizer (CPU or CUDA; the reference the others are tested against),
    # "gsplat" = gsplat's CUDA `rasterization` (needs gsplat and CUDA), "auto" = cpu on the CPU,
    # gsplat on CUDA when it imports, else torch.
    backend: Literal["auto", "torch", "cpu", "gsplat"] = "auto"
    # "cpu", "cuda" or "auto" (CUDA when torch sees a device).
    device: Literal["auto", "cpu", "cuda"] = "cpu"
    # Mapping resolution = camera resolution x this (0.25: 640x480 -> 160x120 on the CPU).
    resolution_scale: float = 0.25
    # Spherical-harmonics degree of the colour (0 = view-independent RGB; 3 on CUDA).
    sh_degree: int = 0
    # Weight of (1 - SSIM) in the photometric loss: L = (1 - l) L1 + l (1 - SSIM).
    ssim_lambda: float = 0.2
    # Photometric weight of a keyframe's restored (dynamic) pixels relative to observed ones.
    # Restoration fills them with reprojected earlier views and inpainting guesses; a low weight
    # lets any keyframe that really saw the surface win, while a surface no keyframe saw still
    # learns the restored guess. 1 = train on the restored image as on an observation, 0 =
    # dynamic pixels out of the loss. (A detector's false positive on a static poster,
    # restored at weight 1 in every keyframe, replaces the poster in the map by the guess.)
    restored_weight: float = 0.1
    # Weight of the depth L1 term (metres) added to the photometric loss.
    depth_weight: float = 0.1
    # Keyframes in the current window (the newest ones, sampled with `window_prob`) ...
    window_size: int = 8
    # ... and the probability an iteration trains on the window rather than a random past one.
    window_prob: float = 0.7
    # Tile side (px) of the torch rasterizer ...
    tile_size: int = 4
    # ... and of the cpu backend, at most 16 (its cost per tile is small, and each Gaussian is
    # visited only inside its own box, so larger tiles mean fewer list entries).
    cpu_tile_size: int = 16
    # Kernel threads of the cpu backend (0 = one per CPU the process may use).
    threads: int = 1
    # A pixel stops compositing before its transmittance would fall below this (3DGS's 1e-4;
    # 0 = composite every Gaussian of its tile). torch and cpu backends; gsplat's is fixed.
    min_transmittance: float = 1.0e-4
    # Write OUT/map.ply every this many keyframes (0 = only at the end); written atomically.
    checkpoint_every_kf: int = 25
    # Never train on frames with frame_id % holdout_every == 0 (0 = train on every keyframe).
    # 5 makes a run follow the held-out-view protocol of eval_render strictly; off by default
    # because the tracker's first keyframe is frame 0 (eval_render excludes whatever was trained
    # on from its held-out set anyway, via map.keyframes.txt).
    holdout_every: int = 0
    # RNG seed of keyframe sampling and splits.
    seed: int = 0
    # torch intra-op threads set when the mapper is built (process-wide; 0 = leave torch's
    # default). 1 on the CPU profile: the tracker needs the other core, and OpenMP spinning on
    # an oversubscribed CPU slows the rasterizer's small ops down many times.
    torch_threads: int = 1
    lr: LearningRates = field(default_factory=LearningRates)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    keyframes: MapKeyframeConfig = field(default_factory=MapKeyframeConfig)
    densify: DensifyConfig = field(default_factory=DensifyConfig)
    seed_points: SeedConfig = field(default_factory=SeedConfig)

    def validate(self, path: str = "mapper") -> None:
        if not 0.0 < self.resolution_scale <= 1.0:
            raise ConfigError(f"{path}.resolution_scale: must be in (0, 1], got {self.resolution_scale}")
        if not 0 <= self.sh_degree <= 3:
            raise ConfigError(f"{path}.sh_degree: must be 0..3, got {self.sh_degree}")
        if not 0.0 <= self.ssim_lambda <= 1.0:
            raise ConfigError(f"{path}.ssim_lambda: must be in [0, 1], got {self.ssim_lambda}")
        if not 0.0 <= self.restored_weight <= 1.0:
            raise ConfigError(f"{path}.restored_weight: must be in [0, 1], got {self.restored_weight}")
        if self.tile_size < 1 or not 1 <= self.cpu_tile_size <= 16:
            raise ConfigError(f"{path}.tile_size, cpu_tile_size: must be >= 1 and 1..16, got {self.tile_size}, "
                              f"{self.cpu_tile_size}")
        if self.threads < 0:
            raise ConfigError(f"{path}.threads: must be >= 0, got {self.threads}")
        if not 0.0 <= self.min_transmittance < 1.0:
            raise ConfigError(f"{path}.min_transmittance: must be in [0, 1), got {self.min_transmittance}")
        if self.budget.max_gaussians < 1 or self.budget.iterations < 1:
            raise ConfigError(f"{path}.budget: max_gaussians and iterations must be >= 1")
        if self.budget.min_iterations > self.budget.iterations:
            raise ConfigError(f"{path}.budget.min_iterations: must be <= budget.iterations")
        sp = self.seed_points
        if sp.stride < 1 or sp.knn < 1 or not 0.0 < sp.min_scale_px <= sp.max_scale_px:
            raise ConfigError(f"{path}.seed_points: stride and knn must be >= 1 and "
                              f"0 < min_scale_px <= max_scale_px, got {sp}")
        if not 0.0 < sp.init_opacity < 1.0:
            raise ConfigError(f"{path}.seed_points.init_opacity: must be in (0, 1), got {sp.init_opacity}")
        if self.window_size < 1:
            raise ConfigError(f"{path}.window_size: must be >= 1, got {self.window_size}")
