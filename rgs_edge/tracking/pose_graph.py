"""SE(3) pose-graph optimisation with scipy's sparse least squares.

Why scipy and not GTSAM / g2o bindings: no extra native dependency to build for the Jetson
(aarch64 wheels of both are patchy), and a keyframe graph of a few hundred nodes solves in well
under a second with a sparse Jacobian pattern and finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from rgs_edge.core.geometry import invert_T, invert_T_batch, se3_exp_batch, se3_log, se3_log_batch


@dataclass(frozen=True, slots=True)
class Edge:
    """Relative-pose constraint: T_i_j (4,4) maps frame j into frame i; weight scales the residual."""

    i: int
    j: int
    T_i_j: np.ndarray
    weight: float = 1.0


def edge_residual(T_wc_i: np.ndarray, T_wc_j: np.ndarray, e: Edge) -> np.ndarray:
    """(6,) twist of the disagreement between the measured and the current relative pose."""
    return e.weight * se3_log(invert_T(e.T_i_j) @ invert_T(T_wc_i) @ T_wc_j)


def optimize_pose_graph(T_wc0: np.ndarray, edges: list[Edge], fixed: int = 0, max_nfev: int = 30) -> np.ndarray:
    """T_wc0 (N,4,4) initial poses; node `fixed` is held. Returns optimised (N,4,4).

    Parameters are left twists on each node's initial T_wc (T_wc = exp(xi) T_wc0).
    """
    n = T_wc0.shape[0]
    free = [k for k in range(n) if k != fixed]
    col = {k: 6 * c for c, k in enumerate(free)}
    free_idx = np.array(free, np.int64)
    i_idx = np.array([e.i for e in edges], np.int64)
    j_idx = np.array([e.j for e in edges], np.int64)
    T_j_i = invert_T_batch(np.stack([e.T_i_j for e in edges]))  # the measurements, inverted once
    weight = np.array([e.weight for e in edges], np.float64)[:, None]

    # edge_residual for every edge and node at once (the same maths, batched): the solver's
    # finite-difference Jacobian evaluates this some hundred times, and a loop closure's graph
    # of ~100 keyframes took ~0.8 s of the tracker thread one edge and node at a time
    def poses(x):
        T = T_wc0.copy()
        T[free_idx] = se3_exp_batch(x.reshape(-1, 6)) @ T_wc0[free_idx]
        return T

    def fun(x):
        T = poses(x)
        return (weight * se3_log_batch(T_j_i @ invert_T_batch(T[i_idx]) @ T[j_idx])).ravel()

    sparsity = lil_matrix((6 * len(edges), 6 * len(free)), dtype=np.int8)
    for r, e in enumerate(edges):
        for k in (e.i, e.j):
            if k in col:
                sparsity[6 * r:6 * r + 6, col[k]:col[k] + 6] = 1
    sol = least_squares(fun, np.zeros(6 * len(free)), jac_sparsity=sparsity, method="trf", max_nfev=max_nfev,
                        x_scale=1.0)
    return poses(sol.x)
