"""GaussianMapper: the budgeted 3DGS mapper (the Mapper protocol of mapping/base.py).

Thread ownership: a GaussianMapper is owned by the mapper stage thread; every method and field
is used from that thread only, except `interrupt()`, which any thread may call (it only sets a
threading.Event that refine() polls between iterations and waits on when idle). No lock is
needed beyond that Event. (`accepts_keyframes()` only reads two numbers, so the runtime's
real-time tracker thread may also ask it; a stale answer costs one keyframe at most.)

Per keyframe: insert_keyframe() stores the view at the mapping resolution and seeds Gaussians
where the map does not explain it; then refine(budget_s) calls optimise the map on the current
window plus random past keyframes until the keyframe's time or iteration budget is spent, the
caller's budget_s is used up, or interrupt() asks for the next keyframe (honoured once the
keyframe's `min_iterations` are done; accepts_keyframes() is False before that).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from rgs_edge.core.spans import span
from rgs_edge.core.types import Intrinsics, Keyframe, MapStats
from rgs_edge.mapping.config import BudgetConfig, MapperConfig
from rgs_edge.mapping.density import GradStats, densify_and_prune, reset_opacities
from rgs_edge.mapping.export import save_ply
from rgs_edge.mapping.gaussians import Gaussians
from rgs_edge.mapping.losses import depth_l1, photometric_loss
from rgs_edge.mapping.optim import GaussianOptimizer
from rgs_edge.mapping.camera import Camera
from rgs_edge.mapping.rasterizer import rasterize, settings_for
from rgs_edge.mapping.seeding import keypoints_to_mapping, needs_seeds, seed_gaussians

log = logging.getLogger(__name__)

_BYTES_PER_FLOAT = 4
_COPIES_PER_PARAM = 4  # value, gradient, Adam exp_avg, exp_avg_sq
_ITER_MARGIN = 1.1  # an iteration is assumed to take up to 1.1x the slowest of the last 8


@dataclass
class TrainView:
    """A keyframe at the mapping resolution (mapper thread only)."""

    kf_id: int
    frame_id: int
    name: str
    t_sensor_s: float
    T_cw: torch.Tensor  # (4,4)
    rgb_u8: torch.Tensor  # (h,w,3) uint8 target (restored where restoration gave one)
    depth_m: torch.Tensor  # (h,w) float32, 0 = invalid or dynamic
    rgb_weight: torch.Tensor | None  # (h,w) float32 per-pixel photometric weight; None = all 1

    @property
    def nbytes(self) -> int:
        m = 0 if self.rgb_weight is None else 4 * self.rgb_weight.numel()
        return self.rgb_u8.numel() + 4 * self.depth_m.numel() + m


def keyframe_budget_s(b: BudgetConfig, t_s: float, last_t_s: float | None) -> float:
    """Time budget (s, on b.clock) of a keyframe at sensor time t_s after one at last_t_s (None:
    the first): b.time_s, or less with b.share_s_per_s > 0 (see BudgetConfig)."""
    if b.share_s_per_s <= 0 or last_t_s is None:
        return b.time_s
    return min(b.time_s, b.share_s_per_s * max(t_s - last_t_s, 0.0))


def static_depth_full(kf: Keyframe) -> np.ndarray:
    """(H,W) float32 camera-resolution depth with the keyframe's dynamic pixels 0."""
    if kf.depth_static_m is not None:
        return kf.depth_static_m
    return np.where(kf.mask.dynamic, 0.0, kf.frame.depth_m).astype(np.float32)


def downscale_keyframe(kf: Keyframe, intr: Intrinsics, restored_weight: float = 0.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Keyframe -> (rgb (h,w,3) uint8, depth (h,w) float32 with dynamic pixels 0, photometric
    weight (h,w) float32 or None (= 1 everywhere), dynamic (h,w) bool) at the size of `intr`
    (the mapping intrinsics).

    Dynamic pixels: if restoration gave rgb_restored, it is the target and its dynamic pixels
    weigh `restored_weight`; otherwise they weigh 0 (out of the loss). Depth always drops
    dynamic pixels (depth_static_m when present), and dynamic pixels are never seeded."""
    w, h = intr.width, intr.height
    dyn = kf.mask.dynamic
    rgb_src = kf.rgb_restored if kf.rgb_restored is not None else kf.frame.rgb
    depth_src = static_depth_full(kf)
    rgb = cv2.resize(np.ascontiguousarray(rgb_src), (w, h), interpolation=cv2.INTER_AREA)
    # Nearest for depth: averaging across an object edge invents depths that exist nowhere.
    depth = cv2.resize(np.ascontiguousarray(depth_src, dtype=np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
    # A low-res pixel is dynamic if any of its full-res pixels is.
    dyn_small = cv2.resize(dyn.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0
    depth[dyn_small] = 0.0
    weight = None
    if dyn_small.any():
        w_dyn = restored_weight if kf.rgb_restored is not None else 0.0
        weight = np.where(dyn_small, np.float32(w_dyn), np.float32(1.0)).astype(np.float32)
    return rgb, depth, weight, dyn_small


class GaussianMapper:
    """Budgeted 3DGS mapper. `GaussianMapper(cfg, out_dir=None)`; checkpoints go to
    out_dir/map.ply every `cfg.checkpoint_every_kf` keyframes when out_dir is given."""

    def __init__(self, cfg: MapperConfig, out_dir: Path | None = None):
        self.cfg = cfg
        self.out_dir = Path(out_dir) if out_dir is not None else None
        dev = cfg.device
        if dev == "auto":
            dev = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(dev)
        if cfg.torch_threads > 0 and self.device.type == "cpu":
            torch.set_num_threads(cfg.torch_threads)
        self.raster = settings_for(cfg, self.device)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.opt = GaussianOptimizer(Gaussians.empty(cfg.sh_degree, self.device), cfg.lr)
        self.stats = GradStats.zeros(0, self.device)
        self.views: list[TrainView] = []
        self.trained: list[tuple[int, int, float, str]] = []  # (kf_id, frame_id, t_s, name), all ever
        self.intr: Intrinsics | None = None  # mapping-resolution intrinsics, from the first keyframe
        self.scene_extent = 1.0
        self.total_iterations = 0
        self.n_inserted = 0
        self.skipped_holdout = 0
        self.seeded_keypoints = 0  # Gaussians seeded at tracked keypoints (bench figure)
        self.final_iterations = 0  # iterations of finish()'s pass
        self.evicted = 0  # Gaussians dropped at the cap to seed new parts of the scene
        self._interrupt = threading.Event()  # the only state shared with other threads
        self._kf_t0_ns = 0
        self._kf_time_s = cfg.budget.time_s  # the current keyframe's time budget (budget.share_s_per_s)
        self._last_kf_t_s: float | None = None  # sensor time of the last keyframe trained on
        self._kf_iters = 0
        self._kf_spent_s = 0.0
        self._recent_iter_s: collections.deque[float] = collections.deque(maxlen=8)
        self._render_bytes = 0
        self._warm = False  # warmup() done (the service calls it before READY; else the first keyframe)
        self.kf_time_s: list[float] = []  # mapping time per finished keyframe (bench figures)
        self.kf_iterations: list[int] = []

    # ---- the Mapper protocol -------------------------------------------------------------
    def warmup(self) -> None:
        """One step's render, losses and backward with the configured backend (gsplat compiles
        its kernels on first use, the cpu backend and its fused losses compile or load their
        numba kernels), so the first keyframe does not pay for it."""
        from rgs_edge.mapping.warmup import warm_rasterizer

        s = warm_rasterizer(self.raster, self.device, self.cfg.sh_degree, ssim_lambda=self.cfg.ssim_lambda)
        self._warm = True
        log.info("mapper: %s rasterizer warm on %s in %.1f s", self.raster.backend, self.device, s)

    def accepts_keyframes(self) -> bool:
        """False while the newest keyframe has not had its minimum iterations and its budget
        still has room for one: the caller keeps new keyframes queued meanwhile."""
        if not self.views:
            return True
        return self._kf_iters >= self.cfg.budget.min_iterations or not self._kf_budget_left()

    def _kf_budget_left(self) -> bool:
        """Whether the current keyframe's budgets allow one more iteration."""
        b = self.cfg.budget
        next_s = _ITER_MARGIN * max(self._recent_iter_s, default=0.0)
        # A keyframe's first iteration only needs time left: planning with an estimate alone
        # would stop every keyframe for good after one slow iteration (the estimate only
        # changes when iterations run).
        if self._kf_iters == 0:
            return self._kf_spent_s < self._kf_time_s
        return self._kf_iters < b.iterations and self._kf_spent_s + next_s <= self._kf_time_s

    def _now_ns(self) -> int:
        """The budget's clock: the mapper thread's CPU time or wall time (budget.clock)."""
        return time.thread_time_ns() if self.cfg.budget.clock == "thread" else time.perf_counter_ns()

    def interrupt(self) -> None:
        """Ask refine() to return at the next iteration boundary. Safe from any thread."""
        self._interrupt.set()

    def insert_keyframe(self, kf: Keyframe) -> None:
        """Store the keyframe and seed Gaussians where the map does not yet explain it."""
        if not self._warm:
            # A kernel compile inside the first keyframe's budget would also make its planning
            # (the slowest recent iteration) refuse every later iteration.
            self.warmup()
        t0 = self._now_ns()
        self._finish_keyframe()
        self._interrupt.clear()
        if self.cfg.holdout_every > 0 and kf.frame.frame_id % self.cfg.holdout_every == 0:
            # Held-out views are never trained on (eval_render's protocol).
            self.skipped_holdout += 1
            log.debug("keyframe %d (frame %d) is a held-out view; not trained on", kf.kf_id, kf.frame.frame_id)
            return
        if self.intr is None:
            self.intr = kf.frame.intrinsics.scaled(self.cfg.resolution_scale)
        rgb, depth, weight, dyn_small = downscale_keyframe(kf, self.intr, self.cfg.restored_weight)
        view = TrainView(
            kf_id=kf.kf_id, frame_id=kf.frame.frame_id, name=kf.frame.name, t_sensor_s=kf.frame.t_sensor_s,
            T_cw=torch.tensor(np.array(kf.pose.T_cw), dtype=torch.float32, device=self.device),
            rgb_u8=torch.from_numpy(rgb).to(self.device),
            depth_m=torch.from_numpy(depth).to(self.device),
            rgb_weight=None if weight is None else torch.from_numpy(weight).to(self.device),
        )
        self._add_view(view)
        self.trained.append((view.kf_id, view.frame_id, view.t_sensor_s, view.name))
        kp_uv = kp_z = None
        if kf.keypoints_px is not None and self.cfg.seed_points.use_keypoints:
            kp_uv, kp_z = keypoints_to_mapping(kf.keypoints_px, static_depth_full(kf), self.cfg.resolution_scale)
        self._seed(view, kf.pose.T_wc, torch.from_numpy(~dyn_small).to(self.device), kp_uv, kp_z)
        self.n_inserted += 1
        self._kf_time_s = keyframe_budget_s(self.cfg.budget, view.t_sensor_s, self._last_kf_t_s)
        self._last_kf_t_s = view.t_sensor_s
        self._kf_t0_ns = t0
        self._kf_iters = 0
        self._kf_spent_s = (self._now_ns() - t0) / 1e9
        every = self.cfg.checkpoint_every_kf
        if self.out_dir is not None and every > 0 and self.n_inserted % every == 0:
            self.save(self.out_dir / "map.ply")

    def refine(self, budget_s: float) -> MapStats:
        """Optimise for about budget_s seconds, within the current keyframe's budgets.

        Times are on the budget's clock (budget.clock), budget_s too.
        budget_s is honoured at iteration granularity: one iteration always runs when the
        keyframe's own time and iteration budgets allow it (a slice shorter than an iteration
        would otherwise never make progress on the CPU). With the keyframe's budget spent, it
        waits up to budget_s for interrupt() instead of spinning, and returns 0 iterations."""
        t0 = self._now_ns()
        b = self.cfg.budget
        iters, losses, interrupted = 0, [], False
        kf_left_s = self._kf_time_s - self._kf_spent_s
        if self.views and self._kf_budget_left():
            limit_s = min(budget_s, kf_left_s)
            while self._kf_iters < b.iterations:
                if self._interrupt.is_set() and self._kf_iters >= b.min_iterations:
                    interrupted = True
                    break
                elapsed = (self._now_ns() - t0) / 1e9
                # Iteration times vary (densification, other load): plan with the slowest recent one.
                next_s = _ITER_MARGIN * max(self._recent_iter_s, default=0.0)
                if iters > 0 and elapsed + next_s > limit_s:
                    break
                if (self._kf_iters > 0 and elapsed + next_s > kf_left_s) or elapsed >= kf_left_s:
                    break
                ti = self._now_ns()
                losses.append(self.step())
                dt = (self._now_ns() - ti) / 1e9
                self._recent_iter_s.append(dt)
                iters += 1
                self._kf_iters += 1
        else:
            interrupted = self._interrupt.wait(timeout=max(0.0, budget_s))
        # spent_s is mapping work only: an idle wait for the next keyframe reports 0.
        spent = (self._now_ns() - t0) / 1e9 if iters else 0.0
        self._kf_spent_s += spent
        return MapStats(n_gaussians=len(self.opt), iterations=iters, spent_s=spent,
                        loss=float(np.mean(losses)) if losses else float("nan"), interrupted=interrupted)

    def save(self, path: Path) -> None:
        """Write the map (3DGS PLY, atomically) and beside it <stem>.keyframes.txt
        (kf_id frame_id t_sensor_s name of every keyframe trained on, also those no longer
        stored)."""
        path = Path(path)
        save_ply(path, self.opt.gaussians().detached())
        lines = ["# kf_id frame_id t_sensor_s name"]
        lines += [f"{k} {f} {t:.6f} {n}" for k, f, t, n in self.trained]
        from rgs_edge.io.atomic import atomic_write_text

        atomic_write_text(path.with_suffix(".keyframes.txt"), "\n".join(lines) + "\n")

    # ---- helpers ---------------------------------------------------------------------------
    def gaussians(self) -> Gaussians:
        """The current map (detached)."""
        return self.opt.gaussians().detached()

    def finish(self) -> None:
        """Close the per-keyframe accounting, then refine over every stored keyframe, drawn
        uniformly, for budget.final_time_s (on the budget's clock; interrupt() ends it early).
        Call once at the end of a run. Each keyframe's own budget mostly trains the newest
        views; the pass evens out what the early ones left underfitted."""
        self._finish_keyframe()
        b = self.cfg.budget
        if b.final_time_s <= 0.0 or not self.views:
            return
        self._interrupt.clear()
        t0 = self._now_ns()
        while not self._interrupt.is_set():
            next_s = _ITER_MARGIN * max(self._recent_iter_s, default=0.0)
            elapsed = (self._now_ns() - t0) / 1e9
            if elapsed + next_s > b.final_time_s:
                break
            ti = self._now_ns()
            self.step(uniform=True)
            self._recent_iter_s.append((self._now_ns() - ti) / 1e9)
            self.final_iterations += 1

    def memory_estimate_mb(self) -> float:
        """Estimate of the mapper's own memory: Gaussians with grads and Adam moments, stored
        keyframes, and the last render's working set."""
        return (len(self.opt) * self._bytes_per_gaussian() + sum(v.nbytes for v in self.views)
                + self._render_bytes) / 2**20

    def _bytes_per_gaussian(self) -> int:
        floats = sum(p[0].numel() for p in self.opt.params.values()) if len(self.opt) else 0
        per = floats // max(len(self.opt), 1) if floats else 14 + 3 * ((self.cfg.sh_degree + 1) ** 2 - 1)
        return per * _BYTES_PER_FLOAT * _COPIES_PER_PARAM + 3 * _BYTES_PER_FLOAT

    def room(self) -> int:
        """How many more Gaussians the count cap and the memory cap allow."""
        b = self.cfg.budget
        n = len(self.opt)
        per = self._bytes_per_gaussian() + (self._render_bytes / max(n, 1))
        free_b = b.max_memory_mb * 2**20 - self.memory_estimate_mb() * 2**20
        return int(max(0, min(b.max_gaussians - n, free_b / per)))

    def _finish_keyframe(self) -> None:
        if self.views and self._kf_t0_ns:
            self.kf_time_s.append(self._kf_spent_s)
            self.kf_iterations.append(self._kf_iters)
            self._kf_t0_ns = 0

    def _add_view(self, view: TrainView) -> None:
        self.views.append(view)
        b = self.cfg.budget
        over = len(self.views) - b.max_keyframes
        if b.max_keyframes_mb > 0:  # the store's bytes too: as many more as it takes
            excess = sum(v.nbytes for v in self.views) - b.max_keyframes_mb * 2**20
            over = max(over, int(np.ceil(excess / view.nbytes)) if excess > 0 else 0)
        older = len(self.views) - self.cfg.window_size
        over = min(over, older)  # the window is always kept
        if over > 0:
            # Drop random keyframes outside the window (the map keeps what they taught it).
            for i in sorted(self.rng.choice(older, size=over, replace=False), reverse=True):
                del self.views[int(i)]
        d = view.depth_m[view.depth_m > 0]
        centres = torch.stack([-(v.T_cw[:3, :3].T @ v.T_cw[:3, 3]) for v in self.views])
        spread = float((centres - centres.mean(0)).norm(dim=1).max()) if len(self.views) > 1 else 0.0
        med = float(d.median()) if d.numel() else 1.0
        self.scene_extent = max(self.scene_extent if len(self.views) > 1 else 0.0, 1.1 * spread + med)

    def _camera(self, view: TrainView) -> Camera:
        i = self.intr
        return Camera(view.T_cw, i.fx, i.fy, i.cx, i.cy, i.width, i.height)

    def _seed(self, view: TrainView, T_wc: np.ndarray, static: torch.Tensor,
              kp_uv: np.ndarray | None, kp_z: np.ndarray | None) -> None:
        """Seed where the map does not explain `view` and the pixel is static (h,w) bool."""
        depth = view.depth_m
        if len(self.opt):
            with torch.no_grad():
                out = rasterize(self.opt.gaussians().detached(), self._camera(view), self.raster)
            need = needs_seeds(out.alpha, out.depth, depth, self.cfg.seed_points)
        else:
            need = torch.ones_like(depth, dtype=torch.bool)
        need &= static
        self._evict_for_seeds(need, depth)
        i = self.intr
        new, px = seed_gaussians(view.rgb_u8.float() / 255.0, depth, need, np.asarray(T_wc, dtype=np.float64),
                             i.fx, i.fy, i.cx, i.cy, self.cfg.seed_points, self.cfg.sh_degree,
                             self.room(), self.gen, kp_uv, kp_z)
        if len(new):
            self.opt.edit(None, new)
            self.stats = GradStats(torch.cat([self.stats.grad_sum, torch.zeros(len(new), device=self.device)]),
                                   torch.cat([self.stats.count, torch.zeros(len(new), device=self.device)]),
                                   torch.cat([self.stats.max_radius, torch.zeros(len(new), device=self.device)]))
        self.seeded_keypoints += int(px.from_keypoint.sum())
        log.debug("kf %d: seeded %d Gaussians (%d at keypoints; total %d)", view.kf_id, len(new),
                  int(px.from_keypoint.sum()), len(self.opt))

    def _evict_for_seeds(self, need: torch.Tensor, depth: torch.Tensor) -> None:
        """At the cap, drop the least opaque Gaussians (up to budget.evict_fraction of the cap)
        so that the grid seeds `need` (h,w) bool asks for fit."""
        b, sp = self.cfg.budget, self.cfg.seed_points
        n = len(self.opt)
        if b.evict_fraction <= 0.0 or n == 0:
            return
        o = sp.stride // 2
        d = depth[o::sp.stride, o::sp.stride]
        wanted = int((need[o::sp.stride, o::sp.stride] & (d >= sp.min_depth_m) & (d <= sp.max_depth_m)).sum())
        k = min(wanted - self.room(), int(b.evict_fraction * b.max_gaussians), n)
        if k <= 0:
            return
        order = torch.argsort(self.opt.params["logit_opacities"].detach())
        keep = torch.ones(n, dtype=torch.bool, device=self.device)
        keep[order[:k]] = False
        self.opt.edit(keep, None)
        self.stats = GradStats(self.stats.grad_sum[keep], self.stats.count[keep], self.stats.max_radius[keep])
        self.evicted += k
        log.debug("evicted %d Gaussians to seed %d grid pixels", k, wanted)

    def _pick_view(self, uniform: bool = False) -> TrainView:
        n = len(self.views)
        if n == 1:
            return self.views[0]
        if uniform:
            return self.views[int(self.rng.integers(n))]
        if self.rng.random() < self.cfg.window_prob:
            return self.views[n - 1 - int(self.rng.integers(min(self.cfg.window_size, n)))]
        return self.views[int(self.rng.integers(n))]

    def step(self, uniform: bool = False) -> float:
        """One optimisation step on a sampled stored view (the window-weighted draw, or any
        stored view alike when `uniform`): render, loss, backward, optimiser step (the
        `mapper.step` span), then density control when it is due -> the loss."""
        cfg = self.cfg
        with span("mapper.step"):
            view = self._pick_view(uniform)
            self.opt.zero_grad()
            out = rasterize(self.opt.gaussians(), self._camera(view), self.raster)
            target = view.rgb_u8.float() / 255.0
            loss = photometric_loss(out.rgb, target, view.rgb_weight, cfg.ssim_lambda)
            if cfg.depth_weight > 0:
                loss = loss + cfg.depth_weight * depth_l1(out.depth, view.depth_m, None)
            out.retain_means2d_grad()
            loss.backward()
            grad = out.means2d_grad()
            if grad is not None:
                self.stats.accumulate(grad, out.radii, self.intr.width, self.intr.height)
            self.opt.step()
        self.total_iterations += 1
        self._render_bytes = self._working_set_bytes(out)
        d = cfg.densify
        it = self.total_iterations
        if d.every > 0 and it >= d.start_after and it % d.every == 0:
            self._densify()
        if d.opacity_reset_every > 0 and it % d.opacity_reset_every == 0:
            self.opt.set_values("logit_opacities",
                                reset_opacities(self.opt.params["logit_opacities"].detach(), d.opacity_reset_value))
        return float(loss.detach())

    def _working_set_bytes(self, out) -> int:
        radii = out.radii.detach().cpu().numpy()  # numpy: a few torch reductions cost ~0.4 ms a step
        vis = int(np.count_nonzero(radii))
        r = float(radii.sum()) / vis if vis else 0.0
        ts = self.raster.tile_size
        pairs = vis * (2 * r / ts + 1) ** 2
        if self.raster.backend == "cpu":
            # One gradient row (11 floats) per tile-Gaussian pair, a few image-sized buffers.
            return int((11 * pairs + 16 * out.alpha.numel()) * _BYTES_PER_FLOAT)
        # Autograd keeps about a dozen (intersections x tile pixels) float tensors alive.
        return int(12 * pairs * ts**2 * _BYTES_PER_FLOAT)

    def _densify(self) -> None:
        keep, new = densify_and_prune(self.opt.gaussians(), self.stats, self.cfg.densify, self.scene_extent,
                                      self.intr.width, self.room(), self.gen)
        n_before = len(self.opt)
        self.opt.edit(keep, new)
        self.stats = GradStats.zeros(len(self.opt), self.device)
        log.debug("densify: %d -> %d Gaussians (+%d new, -%d pruned)", n_before, len(self.opt), len(new),
                  int((~keep).sum()))
