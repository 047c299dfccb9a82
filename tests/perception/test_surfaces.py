from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from rgs_edge.perception.config import DetectConfig, SelfieConfig
from rgs_edge.perception.selfie import selfie_postprocess, selfie_preprocess
from rgs_edge.perception.surfaces import snap_to_surfaces
from tests.perception.scene import K, WALL, Patch, pose, render

BOX = Patch(1.5, -0.3, 0.1, -0.25, 0.25, (255, 0, 0))  # a body-sized face 1.5 m in front of the wall


def _box_scene():
    _, depth, ids = render(pose(), [WALL, BOX])
    return depth, ids == 1


def test_a_blob_covering_most_of_a_surface_grows_to_all_of_it_and_not_to_the_wall():
    depth, box = _box_scene()
    cols = np.nonzero(box.any(axis=0))[0]
    seed = box.copy()
    seed[:, cols[0] + int(0.4 * len(cols)):] = False  # the segmenter's blob: the box's left 40 %
    seed[box.any(axis=1).nonzero()[0][0]:, cols[-1] + 1:cols[-1] + 4] = True  # and a spill onto the wall
    snapped = snap_to_surfaces(seed, depth, K, 0.3)
    # The whole face but its outline (the segments stop a few pixels short of a depth step, where
    # the smoothed normals bend: the mask's dilation covers that).
    assert not (_interior(box, 6) & ~snapped).any()
    wall = ~box
    assert np.count_nonzero(snapped & wall) == np.count_nonzero(seed & wall)  # the spill stays a spill


def _interior(m: np.ndarray, px: int = 2) -> np.ndarray:
    return cv2.erode(m.view(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).view(bool)


def test_a_blob_covering_little_of_a_surface_does_not_take_it():
    depth, box = _box_scene()
    seed = box.copy()
    rows = np.nonzero(box.any(axis=1))[0]
    seed[rows[0] + len(rows) // 5:] = False  # a fifth of the face
    np.testing.assert_array_equal(snap_to_surfaces(seed, depth, K, 0.5), seed)
    empty = np.zeros_like(box)
    np.testing.assert_array_equal(snap_to_surfaces(empty, depth, K, 0.5), empty)


def _upscaled(depth: np.ndarray, s: int = 4) -> np.ndarray:
    return np.repeat(np.repeat(depth, s, axis=0), s, axis=1)


def test_selfie_blob_snaps_to_the_body_it_mostly_covers():
    # A 640x480 frame of the box scene (upsampled 4x) and a probability blob on 70 % of the box.
    depth_s, box_s = _box_scene()
    depth, box = _upscaled(depth_s), _upscaled(box_s.astype(np.uint8)).astype(bool)
    K4 = K * np.array([[4], [4], [1]])
    K4[0, 2], K4[1, 2] = K[0, 2] * 4 + 1.5, K[1, 2] * 4 + 1.5
    _, lb = selfie_preprocess(np.zeros((480, 640, 3), np.uint8), 256, 144, "stretch")
    cols = np.nonzero(box.any(axis=0))[0]
    blob = box.copy()
    blob[:, cols[0] + int(0.7 * len(cols)):] = False
    prob = np.zeros((144, 256), np.float32)
    ys, xs = np.nonzero(blob)
    prob[ys * 144 // 480, xs * 256 // 640] = 1.0
    base = DetectConfig(dilate_px=8, flush_min_fraction=0.0, selfie=SelfieConfig(threshold=0.5, min_area_px=0))
    snap = dataclasses.replace(base, selfie=dataclasses.replace(base.selfie, snap_fraction=0.5))
    plain, _, _ = selfie_postprocess(prob, lb, depth, base)
    snapped, dets, _ = selfie_postprocess(prob, lb, depth, snap, K4)
    recall = lambda m: np.count_nonzero(m & box) / np.count_nonzero(box)
    assert recall(plain) < 0.85 and recall(snapped) > 0.98
    assert np.count_nonzero(snapped & ~box) <= np.count_nonzero(plain & ~box) + 0.01 * box.size
    assert len(dets) == 1 and dets[0].box_xyxy[2] >= cols[-1] - 4  # the box grows with the mask
    with pytest.raises(ValueError, match="intrinsics"):
        selfie_postprocess(prob, lb, depth, snap)


def _numpy_surface_edges(X, Y, Z, d, rel_jump, normal_cos):
    """The surface edges written plainly in numpy (float32 throughout): what the kernel computes."""
    def grad(A, axis):
        g = np.zeros_like(A)
        if axis == 1:
            g[:, 1:-1] = A[:, 2:] - A[:, :-2]
        else:
            g[1:-1] = A[2:] - A[:-2]
        return g
    dx, dy = [grad(A, 1) for A in (X, Y, Z)], [grad(A, 0) for A in (X, Y, Z)]
    n = [dx[1] * dy[2] - dx[2] * dy[1], dx[2] * dy[0] - dx[0] * dy[2], dx[0] * dy[1] - dx[1] * dy[0]]
    inv = np.float32(1.0) / (np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]) + np.float32(1e-9))
    n = [c * inv for c in n]
    tol = np.float32(rel_jump) * np.maximum(d, np.float32(0.1))
    edge = d <= 0
    edge[:, 1:] |= np.abs(d[:, 1:] - d[:, :-1]) > tol[:, 1:]
    edge[1:] |= np.abs(d[1:] - d[:-1]) > tol[1:]
    edge[:, 1:] |= n[0][:, 1:] * n[0][:, :-1] + n[1][:, 1:] * n[1][:, :-1] + n[2][:, 1:] * n[2][:, :-1] \
        < np.float32(normal_cos)
    edge[1:] |= n[0][1:] * n[0][:-1] + n[1][1:] * n[1][:-1] + n[2][1:] * n[2][:-1] < np.float32(normal_cos)
    return edge


@pytest.mark.parametrize("case", ["scene", "wavy", "holes_and_nan", "tiny"])
def test_surface_edges_kernel_matches_the_numpy_formulation_bit_for_bit(case):
    from rgs_edge.perception.surface_kernels import surface_edges

    rng = np.random.default_rng(7)
    if case == "scene":
        d, _ = _box_scene()
    elif case == "tiny":
        d = rng.uniform(0.5, 4.0, (3, 2)).astype(np.float32)
    else:  # a wavy surface with a step and sensor noise: creases, jumps and smooth parts
        yy, xx = np.mgrid[0:47, 0:61].astype(np.float32)
        d = (2 + 0.5 * np.sin(xx / 5) * np.cos(yy / 4) + 0.8 * (xx > 30)).astype(np.float32)
        d += rng.normal(0, 5e-4, d.shape).astype(np.float32)
        if case == "holes_and_nan":
            d[rng.random(d.shape) < 0.1] = 0
            d[rng.random(d.shape) < 0.03] = np.nan
    h, w = d.shape
    a = (np.arange(w, dtype=np.float32) - np.float32(w / 2))[None] / np.float32(50)
    b = (np.arange(h, dtype=np.float32) - np.float32(h / 2))[:, None] / np.float32(50)
    X, Y, Z = (cv2.GaussianBlur(A.astype(np.float32), (5, 5), 0) for A in (a * d, b * d, d))
    got = surface_edges(X, Y, Z, d, np.float32(0.03), np.float32(0.9))
    want = _numpy_surface_edges(X, Y, Z, d, 0.03, 0.9)
    assert got.dtype == np.uint8 and got.shape == d.shape
    if case != "tiny":  # edges and surfaces both present: the comparison says something
        assert 0.05 < want.mean() < 0.95
    np.testing.assert_array_equal(got.view(bool), want)
