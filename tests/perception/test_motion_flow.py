"""Flow-based motion check: a patch sliding sideways at constant depth (no depth residual)."""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.geometry import invert_T
from rgs_edge.perception.motion import depth_residual, motion_mask, moving_pixels
from rgs_edge.perception.motion_flow import (DisSettings, flow_moving, flow_residual_px,
                                             forward_backward_error, predicted_flow)
from tests.perception.scene import K, WALL, Patch, pose, render

# A wall-parallel box face 1 m in front of the textured wall, slid 6 cm sideways (~4 px here).
BOX_A = Patch(2.0, -0.3, 0.3, -0.25, 0.25, (0, 255, 0))
BOX_B = Patch(2.0, -0.24, 0.36, -0.25, 0.25, (0, 255, 0))


def _scene():
    T_ref, T_cur = pose(), pose(tx=0.04, rot=(0, 0.01, 0))
    rgb_r, d_r, _ = render(T_ref, [WALL, BOX_A])
    rgb_c, d_c, id_c = render(T_cur, [WALL, BOX_B])
    gray = lambda x: cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
    return gray(rgb_c), gray(rgb_r), d_c, d_r, id_c, invert_T(T_ref) @ T_cur


def test_predicted_flow_matches_static_scene_flow():
    g_c, g_r, d_c, _, id_c, T_ref_cur = _scene()
    res = flow_residual_px(g_c, g_r, d_c, T_ref_cur, K, 1e-3)
    wall = cv2.erode((id_c == 0).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)  # off edges
    wall &= np.isfinite(res)
    assert wall.sum() > 1000
    assert np.median(res[wall]) < 0.3  # the camera-predicted flow explains the wall
    pred = predicted_flow(d_c, T_ref_cur, K)
    assert np.nanmedian(np.abs(pred[..., 0][wall])) > 2.0  # and the camera did move it


def test_sliding_patch_flagged_background_not():
    g_c, g_r, d_c, d_r, id_c, T_ref_cur = _scene()
    box, wall = id_c == 1, id_c == 0
    # The depth test alone misses most of the sliding face (its depth did not change).
    depth_only = moving_pixels(depth_residual(d_c, d_r, T_ref_cur, K), d_c, 0.06)
    assert (depth_only & box).sum() < 0.3 * box.sum()
    mov = motion_mask(d_c, d_r, T_ref_cur, K, 0.06, 40, 1, 0.1, gray_cur=g_c, gray_ref=g_r,
                      flow_px=1.0)
    assert (mov & box).sum() > 0.7 * box.sum()  # a few px of edge bands are lost at 160x120
    assert (mov & wall).sum() < 0.03 * wall.sum()
    # Without the flow test the same call falls back to the depth test.
    off = motion_mask(d_c, d_r, T_ref_cur, K, 0.06, 40, 1, 0.1, gray_cur=g_c, gray_ref=g_r, flow_px=0.0)
    assert (off & box).sum() < 0.5 * box.sum()


def test_static_scene_moving_camera_not_flagged_downscaled():
    T_ref, T_cur = pose(), pose(tx=0.05, ty=0.02, rot=(0.01, 0.02, 0))
    rgb_r, d_r, _ = render(T_ref, [WALL, BOX_A])
    rgb_c, d_c, _ = render(T_cur, [WALL, BOX_A])
    g = lambda x: cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
    mov = motion_mask(d_c, d_r, invert_T(T_ref) @ T_cur, K, 0.06, 40, 2, 0.1, gray_cur=g(rgb_c),
                      gray_ref=g(rgb_r), flow_px=1.0)
    assert mov.mean() < 0.02


def test_flow_vote_needs_verdicts_and_majority():
    r = np.full((40, 40), np.nan, np.float32)
    r[10:20, 10:20] = 5.0  # a dense moving block
    r[30, 30] = 5.0  # a lone outlier among undecided pixels
    r[25:40, 0:15] = 0.0
    r[32, 5] = 5.0  # a lone outlier among static verdicts
    m = flow_moving(r, 1.0, 5)
    assert m[12:18, 12:18].all()
    assert not m[32, 5] and not m[30, 30]
    assert not m[0:5, 30:40].any()  # no verdicts: nothing


def test_object_filling_most_of_the_view_does_not_shift_the_background():
    """A face covering ~60 % of the image slides 12 cm (~8 px): the debias median must follow
    the static wall, not the object, or the whole wall would be flagged as moving."""
    big_a = Patch(2.0, -1.1, 0.7, -0.8, 0.8, (0, 255, 0))
    big_b = Patch(2.0, -0.98, 0.82, -0.8, 0.8, (0, 255, 0))
    T_ref, T_cur = pose(), pose(tx=0.02)
    rgb_r, _, _ = render(T_ref, [WALL, big_a])
    rgb_c, d_c, id_c = render(T_cur, [WALL, big_b])
    gray = lambda x: cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
    assert (id_c == 1).mean() > 0.5
    res = flow_residual_px(gray(rgb_c), gray(rgb_r), d_c, invert_T(T_ref) @ T_cur, K, 1e-3)
    wall = cv2.erode((id_c == 0).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & np.isfinite(res)
    face = cv2.erode((id_c == 1).astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & np.isfinite(res)
    assert wall.sum() > 500 and face.sum() > 200
    assert np.median(res[wall]) < 0.5 and np.median(res[face]) > 2.0


def test_forward_backward_error_zero_for_consistent_flows_large_for_inconsistent():
    h, w = 40, 50
    f = np.zeros((h, w, 2), np.float32)
    f[..., 0] = 3.0  # every pixel 3 px right
    b = np.zeros_like(f)
    b[..., 0] = -3.0  # and back
    fb = forward_backward_error(f, b)
    assert np.nanmax(fb[:, : w - 4]) < 1e-4
    assert np.isnan(fb[:, -1]).all()  # x + 3 leaves the image
    bad = b.copy()
    bad[10:20, 20:30, 1] = 4.0  # the way back misses by 4 px in y there
    fb_bad = forward_backward_error(f, bad)
    assert np.nanmin(fb_bad[12:18, 18:26]) > 3.9
    assert np.nanmax(fb_bad[30:, : w - 4]) < 1e-4


def test_fb_check_keeps_the_sliding_patch_and_leaves_the_static_wall_clean():
    g_c, g_r, d_c, d_r, id_c, T_ref_cur = _scene()
    box, wall = id_c == 1, id_c == 0
    res = flow_residual_px(g_c, g_r, d_c, T_ref_cur, K, 1e-3, fb_max_px=0.5)
    plain = flow_residual_px(g_c, g_r, d_c, T_ref_cur, K, 1e-3)
    # The round trip only removes verdicts, never adds one.
    assert not (np.isfinite(res) & ~np.isfinite(plain)).any()
    assert np.isfinite(res[box]).sum() > 0.3 * np.isfinite(plain[box]).sum()
    mov = motion_mask(d_c, d_r, T_ref_cur, K, 0.06, 40, 1, 0.1, gray_cur=g_c, gray_ref=g_r,
                      flow_px=1.0, flow_fb_px=0.5)
    assert (mov & box).sum() > 0.7 * box.sum()
    assert (mov & wall).sum() < 0.03 * wall.sum()


def test_fb_check_drops_verdicts_of_a_wrong_match():
    # Reference is the current image with one block replaced by fresh noise: no true match
    # exists there (as in a disocclusion), so any flow found fails the round trip.
    rng = np.random.default_rng(3)
    g_c = cv2.GaussianBlur(rng.integers(0, 255, (120, 160), dtype=np.uint8), (3, 3), 0)
    g_r = g_c.copy()
    g_r[40:80, 60:100] = cv2.GaussianBlur(rng.integers(0, 255, (40, 40), dtype=np.uint8), (3, 3), 0)
    d = np.full((120, 160), 2.0, np.float32)
    plain = flow_residual_px(g_c, g_r, d, np.eye(4), K, 1e-3, debias=False)
    fb = flow_residual_px(g_c, g_r, d, np.eye(4), K, 1e-3, debias=False, fb_max_px=0.5)
    inner = (slice(45, 75), slice(65, 95))
    assert np.isfinite(fb[inner]).mean() < 0.5 * np.isfinite(plain[inner]).mean()


def test_fb_tolerance_grown_by_the_own_motion_keeps_an_approaching_box_not_a_wrong_match():
    # The box slides 6 cm and comes 30 cm nearer (its image grows by 18 %): DIS's patches
    # translate, so its flow comes back less exactly than the wall's, and a fixed 0.5 px
    # round trip drops a third of the box's verdicts.
    g = lambda x: cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)
    T_ref, T_cur = pose(), pose(tx=0.04, rot=(0, 0.01, 0))
    rgb_r, _, _ = render(T_ref, [WALL, BOX_A])
    rgb_c, d_c, id_c = render(T_cur, [WALL, Patch(1.7, -0.24, 0.36, -0.25, 0.25, (0, 255, 0))])
    box, wall = id_c == 1, id_c == 0
    T_ref_cur = invert_T(T_ref) @ T_cur
    res = {rel: flow_residual_px(g(rgb_c), g(rgb_r), d_c, T_ref_cur, K, 1e-3, fb_max_px=0.5, fb_rel=rel)
           for rel in (0.0, 0.05)}
    plain = flow_residual_px(g(rgb_c), g(rgb_r), d_c, T_ref_cur, K, 1e-3)
    fixed, grown = (np.isfinite(res[r]) for r in (0.0, 0.05))
    assert not (fixed & ~grown).any()  # a wider tolerance only adds verdicts
    assert np.isfinite(plain[box]).sum() > 1.3 * fixed[box].sum()  # the fixed round trip lost them
    assert grown[box].sum() > 1.2 * fixed[box].sum()
    assert (res[0.05][box] > 1.0).sum() == grown[box].sum()  # and the box moves in all of them
    assert (res[0.05][wall] > 1.0).sum() < 0.02 * wall.sum()
    # A block with no true match (fresh noise in the reference) still fails the round trip:
    # its wrong matches miss by far more than 5 % of the motion they claim.
    rng = np.random.default_rng(3)
    n_c = cv2.GaussianBlur(rng.integers(0, 255, (120, 160), dtype=np.uint8), (3, 3), 0)
    n_r = n_c.copy()
    n_r[40:80, 60:100] = cv2.GaussianBlur(rng.integers(0, 255, (40, 40), dtype=np.uint8), (3, 3), 0)
    d = np.full((120, 160), 2.0, np.float32)
    inner = (slice(45, 75), slice(65, 95))
    noise = flow_residual_px(n_c, n_r, d, np.eye(4), K, 1e-3, debias=False, fb_max_px=0.5, fb_rel=0.05)
    assert np.isfinite(noise[inner]).mean() < 0.1


def test_dis_settings_change_only_what_they_name():
    medium, fast = DisSettings().create(), DisSettings("fast").create()
    assert (medium.getPatchStride(), medium.getVariationalRefinementIterations()) == (3, 5)
    assert (fast.getPatchStride(), fast.getFinestScale()) == (4, 2)
    lite = DisSettings("medium", patch_stride=4, refine_iterations=2).create()
    assert (lite.getPatchStride(), lite.getVariationalRefinementIterations()) == (4, 2)
    assert (lite.getFinestScale(), lite.getGradientDescentIterations()) == \
        (medium.getFinestScale(), medium.getGradientDescentIterations())
    # and the flow test runs with them
    g_c, g_r, d_c, _, id_c, T_ref_cur = _scene()
    res = flow_residual_px(g_c, g_r, d_c, T_ref_cur, K, 1e-3, dis=DisSettings("medium", 4, 2))
    assert np.nanmedian(res[id_c == 1]) > 2.0 and np.nanmedian(res[id_c == 0]) < 0.5


def test_periodic_wall_matched_from_the_predicted_flow():
    """A brick-like wall with a 12 px period, the camera moved so that the wall shifts 7 px (over
    half a period): DIS from zero flow takes the match one period off in both directions (the
    forward-backward check passes it) and the static wall "moves" ~12 px; started from the
    flow the pose predicts it finds the true match."""
    h, w, fx, z = 120, 160, 500.0, 2.0
    yy, xx = np.mgrid[0:h, 0:w]
    tex = 127 + 60 * np.sin(2 * np.pi * xx / 12) + 40 * np.sin(2 * np.pi * yy / 9)
    g_c = cv2.GaussianBlur(tex.astype(np.uint8), (3, 3), 0)
    g_r = np.roll(g_c, 7, axis=1)  # ref(x + 7) = cur(x)
    Kw = np.array([[fx, 0, w / 2], [0, fx, h / 2], [0, 0, 1]])
    depth = np.full((h, w), z, np.float32)
    T_ref_cur = np.eye(4)
    T_ref_cur[0, 3] = 7 * z / fx  # a cur point lands 7 px to the right in ref
    inner = np.zeros((h, w), bool)
    inner[20:-20, 20:-30] = True  # off the border and the rolled-in columns
    kw = dict(fb_max_px=0.5)
    from_zero = flow_residual_px(g_c, g_r, depth, T_ref_cur, Kw, 1e-4, from_prediction=False, **kw)
    from_pred = flow_residual_px(g_c, g_r, depth, T_ref_cur, Kw, 1e-4, from_prediction=True, **kw)
    assert np.isfinite(from_pred[inner]).mean() > 0.8
    assert np.nanmedian(from_pred[inner]) < 0.5
    # from zero, the pixels decided say the wall moved by about a period
    decided = np.isfinite(from_zero[inner])
    assert decided.mean() > 0.5 and np.median(from_zero[inner][decided]) > 6.0
