"""Adam over the Gaussian parameters, one group (and learning rate) per parameter, with the
bookkeeping density control needs: keep a subset and append new Gaussians while carrying the
Adam moments of the survivors (new ones start with zero moments, as in 3DGS)."""

from __future__ import annotations

import torch

from rgs_edge.mapping.config import LearningRates
from rgs_edge.mapping.gaussians import PARAM_NAMES, Gaussians

_LR_OF = {"means": "means", "log_scales": "log_scales", "quats_wxyz": "quats",
          "logit_opacities": "logit_opacities", "sh_dc": "sh_dc", "sh_rest": "sh_rest"}


class GaussianOptimizer:
    """Owns the leaf tensors of the map. Single-threaded (the mapper stage thread)."""

    def __init__(self, g: Gaussians, lr: LearningRates):
        self.params = {k: v.detach().clone().requires_grad_(True) for k, v in g.tensors().items()}
        self.opt = torch.optim.Adam(
            [{"params": [self.params[k]], "lr": getattr(lr, _LR_OF[k]), "name": k} for k in PARAM_NAMES],
            eps=1e-15,
            fused=True,  # one kernel for all of a tensor's update instead of a chain of elementwise ops
        )

    def __len__(self) -> int:
        return int(self.params["means"].shape[0])

    def gaussians(self) -> Gaussians:
        """The current leaves as a Gaussians (differentiable; do not keep across edits)."""
        return Gaussians(**self.params)

    def zero_grad(self) -> None:
        self.opt.zero_grad(set_to_none=True)

    def step(self) -> None:
        self.opt.step()

    def edit(self, keep: torch.Tensor | None = None, new: Gaussians | None = None) -> None:
        """Keep Gaussians where `keep` (N,) bool is True (all if None), then append `new`."""
        n = len(self)
        if keep is None:
            keep = torch.ones(n, dtype=torch.bool, device=self.params["means"].device)
        for group in self.opt.param_groups:
            name = group["name"]
            old = group["params"][0]
            state = self.opt.state.pop(old, None)
            add = getattr(new, name).detach().to(old) if new is not None else old[:0].detach()
            p = torch.cat([old.detach()[keep], add], 0).requires_grad_(True)
            if state:
                for key in ("exp_avg", "exp_avg_sq"):
                    state[key] = torch.cat([state[key][keep], torch.zeros_like(add)], 0)
                self.opt.state[p] = state
            group["params"][0] = p
            self.params[name] = p

    def set_values(self, name: str, values: torch.Tensor, reset_moments: bool = True) -> None:
        """Overwrite one parameter's values in place (e.g. the opacity reset)."""
        p = self.params[name]
        with torch.no_grad():
            p.copy_(values)
        st = self.opt.state.get(p)
        if reset_moments and st:
            st["exp_avg"].zero_()
            st["exp_avg_sq"].zero_()
