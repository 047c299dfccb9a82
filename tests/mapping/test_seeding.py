"""Seeding: Gaussians at the tracked keypoints and on the depth grid, never on dynamic or
already-explained pixels, sized by the spacing of their neighbours."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rgs_edge.core.geometry import make_T, so3_exp
from rgs_edge.core.types import Frame, Intrinsics, Keyframe, Mask, Pose
from rgs_edge.errors import ShapeError
from rgs_edge.mapping.config import BudgetConfig, MapperConfig, SeedConfig
from rgs_edge.mapping.mapper import GaussianMapper
from rgs_edge.mapping.seeding import (keypoints_to_mapping, neighbour_scales, seed_gaussians,
                                      select_seed_pixels)

FX, CX, CY, W, H = 40.0, 15.5, 11.5, 32, 24  # mapping resolution
T_WC = make_T(so3_exp(np.array([0.1, -0.2, 0.05])), np.array([0.3, -0.1, 0.5]))


def _gen() -> torch.Generator:
    return torch.Generator().manual_seed(0)


def _seed(allowed, depth, kp_uv=None, kp_z=None, cfg=SeedConfig(), max_new=10_000):
    rgb = torch.full((H, W, 3), 0.5)
    return seed_gaussians(rgb, torch.from_numpy(depth), torch.from_numpy(allowed), T_WC, FX, FX, CX, CY,
                          cfg, 0, max_new, _gen(), kp_uv, kp_z)


def _project(p_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points -> (uv (N,2) at the mapping resolution, depth (N,)): the forward camera model."""
    T_cw = np.linalg.inv(T_WC)
    p_c = p_w @ T_cw[:3, :3].T + T_cw[:3, 3]
    return np.stack([FX * p_c[:, 0] / p_c[:, 2] + CX, FX * p_c[:, 1] / p_c[:, 2] + CY], 1), p_c[:, 2]


def test_keypoints_to_mapping_scales_centres_and_samples_full_res_depth():
    depth = np.zeros((48, 64), np.float32)
    depth[10, 20] = 1.5
    depth[30, 40] = 2.5
    kp = np.array([[20.2, 9.7], [40.0, 30.0], [5.0, 5.0], [70.0, 3.0], [-1.0, 2.0]])  # 3rd: no depth
    uv, z = keypoints_to_mapping(kp, depth, 0.5)
    np.testing.assert_allclose(uv, (kp[:2] + 0.5) * 0.5 - 0.5)  # pixel-centre convention
    np.testing.assert_allclose(z, [1.5, 2.5])
    with pytest.raises(ShapeError, match="keypoints_px"):
        keypoints_to_mapping(np.zeros((3, 3)), depth, 0.5)


def test_keypoints_seed_gaussians_at_their_back_projected_positions():
    depth = np.full((H, W), 2.0, np.float32)
    allowed = np.ones((H, W), bool)
    kp_uv = np.array([[3.3, 4.6], [20.75, 10.1], [28.0, 19.4]])
    kp_z = np.array([1.2, 2.1, 3.3])
    g, px = _seed(allowed, depth, kp_uv, kp_z)
    assert px.from_keypoint[:3].all() and not px.from_keypoint[3:].any()
    uv, z = _project(g.means[:3].double().numpy())
    np.testing.assert_allclose(uv, kp_uv, atol=1e-4)
    np.testing.assert_allclose(z, kp_z, atol=1e-5)
    # The grid fills the cells without a keypoint, at the measured depth: every pixel centre of
    # the stride-2 grid but the 3 cells holding a keypoint.
    assert len(g) == 3 + (W // 2) * (H // 2) - 3
    np.testing.assert_allclose(_project(g.means[3:].double().numpy())[1], 2.0, atol=1e-5)


def test_one_seed_per_pixel_and_keypoints_first_under_the_cap():
    depth = np.full((H, W), 2.0, np.float32)
    kp_uv = np.array([[10.1, 10.2], [9.9, 9.8], [12.0, 3.0]])  # first two: the same pixel
    px = select_seed_pixels(np.ones((H, W), bool), depth, kp_uv, np.full(3, 2.0), SeedConfig(), 2, _gen())
    assert px.from_keypoint.tolist() == [True, True]
    np.testing.assert_allclose(px.uv, kp_uv[[0, 2]])


def test_dynamic_and_explained_pixels_are_never_seeded():
    depth = np.full((H, W), 2.0, np.float32)
    allowed = np.ones((H, W), bool)
    allowed[5:15, 8:20] = False  # dynamic or already explained by the map
    rng = np.random.default_rng(0)
    kp_uv = rng.uniform([0, 0], [W - 1, H - 1], size=(200, 2))
    _, px = _seed(allowed, depth, kp_uv, np.full(200, 2.0))
    iu, iv = np.floor(px.uv[:, 0] + 0.5).astype(int), np.floor(px.uv[:, 1] + 0.5).astype(int)
    assert len(px) > 50 and allowed[iv, iu].all()
    assert px.from_keypoint.sum() > 20  # keypoints outside the box were seeded


def test_neighbour_spacing_scales_are_larger_where_seeds_are_sparse():
    cfg = SeedConfig(knn=3, scale_factor=1.0, min_scale_px=0.1, max_scale_px=100.0)
    # Two patches on the plane z = 2: one with 1 cm spacing, one with 4 cm.
    dense = np.stack(np.meshgrid(np.arange(10) * 0.01, np.arange(10) * 0.01), -1).reshape(-1, 2)
    sparse = 1.0 + np.stack(np.meshgrid(np.arange(10) * 0.04, np.arange(10) * 0.04), -1).reshape(-1, 2)
    pts = np.concatenate([np.c_[dense, np.full(100, 2.0)], np.c_[sparse, np.full(100, 2.0)]])
    s = neighbour_scales(pts, np.full(200, 2.0), FX, cfg)
    assert np.median(s[100:]) == pytest.approx(4 * np.median(s[:100]), rel=0.05)
    assert np.median(s[:100]) == pytest.approx(0.01, rel=0.05)
    # The depth footprint clamps: a lone seed (nothing near) gets max_scale_px pixels at its depth.
    lone = neighbour_scales(np.array([[0.0, 0.0, 2.0], [5.0, 0.0, 2.0]]), np.full(2, 2.0), FX,
                            SeedConfig(scale_factor=0.7, max_scale_px=8.0))
    np.testing.assert_allclose(lone, 0.7 * 8.0 * 2.0 / FX)


def test_seeds_among_dense_keypoints_are_smaller_than_grid_seeds():
    depth = np.full((H, W), 2.0, np.float32)
    ys, xs = np.mgrid[2:10:0.5, 2:10:0.5]
    kp_uv = np.stack([xs.ravel(), ys.ravel()], 1) + 0.01  # 2 per mapping pixel column/row
    g, px = _seed(np.ones((H, W), bool), depth, kp_uv, np.full(len(kp_uv), 2.0))
    s = g.log_scales[:, 0].exp().numpy()
    assert np.median(s[px.from_keypoint]) < 0.8 * np.median(s[~px.from_keypoint])


def test_without_keypoints_the_grid_alone_is_seeded():
    depth = np.full((H, W), 2.0, np.float32)
    depth[:, :4] = 0.0  # invalid depth: no seeds there
    g, px = _seed(np.ones((H, W), bool), depth)
    assert not px.from_keypoint.any() and len(g) == (W // 2 - 2) * (H // 2)
    g2, _ = _seed(np.ones((H, W), bool), depth, cfg=SeedConfig(use_keypoints=False),
                  kp_uv=np.array([[10.0, 10.0]]), kp_z=np.array([2.0]))
    assert len(g2) == len(g)  # use_keypoints=False ignores them


def _plane_keyframe(kf_id: int, dyn_box=None, keypoints=None) -> Keyframe:
    intr = Intrinsics(2 * FX, 2 * FX, 2 * CX + 0.5, 2 * CY + 0.5, 2 * W, 2 * H)  # scaled(0.5) = mapping
    rgb = np.zeros((2 * H, 2 * W, 3), np.uint8)
    rgb[..., 0] = np.linspace(40, 220, 2 * W).astype(np.uint8)
    rgb[..., 1] = 128
    depth = np.full((2 * H, 2 * W), 2.0, np.float32)
    dyn = np.zeros((2 * H, 2 * W), bool)
    if dyn_box is not None:
        x0, y0, x1, y1 = dyn_box
        dyn[y0:y1, x0:x1] = True
        depth[y0:y1, x0:x1] = 1.0
    frame = Frame(kf_id, kf_id / 30.0, 0, rgb, depth, intr, name=f"{kf_id / 30.0:.6f}")
    return Keyframe(kf_id, frame, Pose(T_WC), Mask(kf_id, dyn, (), "external"), keypoints_px=keypoints)


def _mapper() -> GaussianMapper:
    return GaussianMapper(MapperConfig(resolution_scale=0.5, budget=BudgetConfig(time_s=60.0, iterations=5,
                                                                                 min_iterations=1)))


def test_mapper_seeds_keypoints_outside_dynamic_pixels_only_where_unexplained():
    rng = np.random.default_rng(1)
    kp = rng.uniform([0, 0], [2 * W - 1, 2 * H - 1], size=(150, 2))
    box = (20, 10, 44, 34)  # full-res dynamic box (the 'person' at 1 m)
    m = _mapper()
    m.insert_keyframe(_plane_keyframe(0, box, kp))
    assert m.seeded_keypoints > 50
    uv, z = _project(m.gaussians().means.double().numpy())
    np.testing.assert_allclose(z, 2.0, atol=1e-4)  # nothing at the person's depth
    # No seed inside the dynamic box (at the mapping resolution: x 10..22, y 5..17).
    inside = (uv[:, 0] > 10) & (uv[:, 0] < 21.5) & (uv[:, 1] > 5) & (uv[:, 1] < 16.5)
    assert not inside.any()
    # The same view again (nothing dynamic now): only the formerly dynamic pixels need seeds.
    n0 = len(m.opt)
    m.insert_keyframe(_plane_keyframe(1, None, kp))
    new_uv, _ = _project(m.gaussians().means[n0:].double().numpy())
    assert 0 < len(new_uv) < 0.5 * n0
    assert ((new_uv[:, 0] > 8) & (new_uv[:, 0] < 23.5) & (new_uv[:, 1] > 3) & (new_uv[:, 1] < 18.5)).all()


def test_seed_colour_is_the_mean_of_its_cell():
    """A checkerboard finer than the seed grid seeds its mean colour, not the pixel under the seed."""
    from rgs_edge.mapping.seeding import cell_mean_rgb

    h, w = 20, 24
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    board = ((xx + yy) % 2).float()[..., None].expand(h, w, 3).contiguous()
    m = cell_mean_rgb(board, 4)
    inner = m[2:-2, 2:-2]
    assert torch.allclose(inner, torch.full_like(inner, 0.5), atol=0.05)
    assert torch.equal(cell_mean_rgb(board, 1), board)
    # the border averages inside pixels only: a constant image stays constant
    flat = torch.full((h, w, 3), 0.3)
    assert torch.allclose(cell_mean_rgb(flat, 4), flat)
