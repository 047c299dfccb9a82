"""Adaptive density control as pure functions: which Gaussians to clone, split and prune.

The view-space positional gradient is accumulated per Gaussian over the iterations where it was
visible (in NDC units, as 3DGS: pixel gradient x (W/2, H/2)), averaged, and compared to a
threshold. Small Gaussians are cloned, large ones split into two smaller samples of themselves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from rgs_edge.mapping.config import DensifyConfig
from rgs_edge.mapping.gaussians import Gaussians, quat_wxyz_to_rotmat


@dataclass
class GradStats:
    """Per-Gaussian accumulators between two densification steps (mapper thread only)."""

    grad_sum: torch.Tensor  # (N,) sum of |grad means2d| in NDC units
    count: torch.Tensor  # (N,) iterations visible
    max_radius: torch.Tensor  # (N,) max screen radius seen, px

    @staticmethod
    def zeros(n: int, device: torch.device | str = "cpu") -> "GradStats":
        return GradStats(torch.zeros(n, device=device), torch.zeros(n, device=device),
                         torch.zeros(n, device=device))

    def accumulate(self, grad_px: torch.Tensor, radii: torch.Tensor, width: int, height: int) -> None:
        """grad_px (N,2) from RenderOut.means2d_grad(); radii (N,) from the same render."""
        # Dense passes over all rows with the visibility as a select: boolean indexing gathers
        # and scatters every visible row, several times the cost.
        vis = radii > 0
        g = grad_px.detach()
        norm = torch.hypot(g[:, 0] * (width / 2.0), g[:, 1] * (height / 2.0)).to(self.grad_sum.dtype)
        self.grad_sum.add_(torch.where(vis, norm, 0.0))
        self.count.add_(vis.to(self.count.dtype))
        torch.maximum(self.max_radius, radii.to(self.max_radius.dtype), out=self.max_radius)


def densify_and_prune(g: Gaussians, stats: GradStats, cfg: DensifyConfig, scene_extent: float,
                      image_width: int, room: int, gen: torch.Generator) -> tuple[torch.Tensor, Gaussians]:
    """-> (keep (N,) bool over g, new Gaussians to append). At most `room` net new Gaussians.

    g is read only (detached values). Split originals are dropped from `keep`."""
    g = g.detached()
    n = len(g)
    avg = stats.grad_sum / stats.count.clamp_min(1.0)
    scales = torch.exp(g.log_scales)
    max_scale = scales.max(dim=1).values
    cand = avg >= cfg.grad_threshold
    if room <= 0:
        cand[:] = False
    elif int(cand.sum()) > room:
        # Over the cap: densify the Gaussians with the largest gradients first.
        top = torch.topk(torch.where(cand, avg, torch.full_like(avg, -1.0)), room).indices
        cand = torch.zeros_like(cand)
        cand[top] = True
    small = max_scale <= cfg.percent_dense * scene_extent
    clone = cand & small
    split = cand & ~small

    parts = []
    if clone.any():
        parts.append(g.index(clone))
    if split.any():
        s = g.index(split)
        R = quat_wxyz_to_rotmat(s.quats_wxyz)
        for _ in range(2):
            offs = torch.randn(len(s), 3, generator=gen, dtype=s.means.dtype).to(s.means.device) * torch.exp(s.log_scales)
            parts.append(Gaussians(s.means + (R @ offs[:, :, None])[:, :, 0],
                                   s.log_scales - math.log(1.6), s.quats_wxyz, s.logit_opacities,
                                   s.sh_dc, s.sh_rest))
    new = Gaussians.cat(parts) if parts else g.index(torch.zeros(n, dtype=torch.bool, device=g.means.device))

    prune = (torch.sigmoid(g.logit_opacities) < cfg.min_opacity) | split
    prune |= max_scale > cfg.max_world_scale * scene_extent
    prune |= stats.max_radius > cfg.max_screen_fraction * image_width
    return ~prune, new


def reset_opacities(logit_opacities: torch.Tensor, value: float) -> torch.Tensor:
    """Clamp opacities down to `value` (logit space in and out)."""
    return torch.minimum(logit_opacities, torch.full_like(logit_opacities, math.log(value / (1 - value))))
