"""Smooth depth surfaces: what a seed of a moving or detected object grows to.

A depth image splits into segments at depth jumps and creases (a box's face apart from the floor
it stands on, a person apart from the wall behind and the floor under their feet). The motion
check grows its thin leading strips to the faces they mark; the selfie segmenter's blobs grow to
the body surfaces they mostly cover. Pure functions.
"""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.perception.surface_kernels import surface_edges


def surface_segments(depth_m: np.ndarray, K: np.ndarray, rel_jump: float = 0.03,
                     normal_cos: float = 0.9) -> tuple[np.ndarray, int]:
    """Smooth surfaces of a depth image -> (labels (H,W) int32, 0 = edge/invalid; count).

    Pixels are separated by depth jumps (> rel_jump * z between neighbours) and by creases
    (neighbouring normals with cosine < normal_cos), so a box's face is one segment apart from
    the floor it stands on."""
    check_array("surface depth", depth_m, (None, None), np.float32)
    h, w = depth_m.shape
    d = depth_m
    # The back-projected points, one plane per coordinate (x = a(u) z, y = b(v) z), each
    # smoothed: normals from raw sensor depth are too noisy.
    a = (np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
    b = ((np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1]))[:, None]
    X, Y, Z = (cv2.GaussianBlur(A, (5, 5), 0) for A in (a * d, b * d, d))
    # Central differences (0 on the border), normals as the cross product of the two
    # tangents, and edges where neighbouring normals or depths disagree: one kernel pass.
    edge = surface_edges(X, Y, Z, np.ascontiguousarray(d), np.float32(rel_jump), np.float32(normal_cos))
    edge = cv2.dilate(edge, np.ones((3, 3), np.uint8))
    n_lab, lab = cv2.connectedComponents(np.uint8(1) - edge, connectivity=4)
    return lab.astype(np.int32), n_lab - 1


def grow_to_surfaces(seeds: np.ndarray, labels: np.ndarray, min_fraction: float,
                     max_area_fraction: float = 0.3, close: bool = True) -> np.ndarray:
    """Seeds (H,W) bool plus every surface segment in which >= min_fraction of pixels are seeds
    (a moving object's leading edge marks its whole face), segments larger than
    max_area_fraction of the image excepted (the floor, a wall). close: a 5x5 closing of the
    result (speckle left inside a taken face)."""
    n = int(labels.max()) + 1
    size = np.bincount(labels.ravel(), minlength=n)
    hit = np.bincount(labels[seeds], minlength=n)  # seeded pixels per segment
    take = (hit >= min_fraction * np.maximum(size, 1)) & (size <= max_area_fraction * labels.size) & (hit > 0)
    take[0] = False
    out = seeds | take[labels]
    if not close:
        return out
    # Close the speckle edges inside a taken face (noisy depth breaks pixels off it).
    return cv2.morphologyEx(out.view(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)


def snap_to_surfaces(mask: np.ndarray, depth_m: np.ndarray, K: np.ndarray, min_fraction: float,
                     max_area_fraction: float = 0.3) -> np.ndarray:
    """mask (H,W) bool plus every smooth surface of depth_m (H,W) float32 (intrinsics K (3,3) of
    this grid) that it covers for >= min_fraction: a segmenter's blob grown to the body it
    mostly covers, never to the floor or the wall it spills onto (they are larger, and mostly
    outside it)."""
    check_array("snap mask", mask, (None, None), np.bool_)
    if not mask.any():
        return mask.copy()
    seg, _ = surface_segments(depth_m, K)
    return grow_to_surfaces(mask, seg, min_fraction, max_area_fraction, close=False)
