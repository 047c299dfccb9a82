"""The tracker's per-frame pose store: world poses kept through re-anchoring, growth, last()."""

from __future__ import annotations

import numpy as np
import pytest

from rgs_edge.core.geometry import invert_T
from rgs_edge.tracking.frame_poses import FramePoses


def _rigid(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    T = np.eye(4)
    T[:3, :3] = q * np.sign(np.linalg.det(q))
    T[:3, 3] = rng.normal(size=3)
    return T


def test_reanchoring_keeps_every_world_pose_and_the_store_grows_past_its_first_block():
    rng = np.random.default_rng(3)
    kf_T_wc = np.stack([_rigid(rng) for _ in range(4)])
    fp = FramePoses()
    world = []
    for i in range(2500):  # past the first 1024-frame block twice
        k = i % 3
        T_wc = _rigid(rng)
        fp.append(i, 0.1 * i, k, invert_T(kf_T_wc[k]) @ T_wc)
        world.append(T_wc)
    assert len(fp) == 2500
    before = fp.world_poses(kf_T_wc)
    assert [f for f, _, _ in before] == list(range(2500)) and before[7][1] == pytest.approx(0.7)
    np.testing.assert_allclose(np.stack([T for _, _, T in before]), np.stack(world), atol=1e-9)
    # keyframe 1 goes: its frames re-anchored on keyframe 3 (T_3_1 = T_3w . T_w1)
    moved = fp.reanchor(1, 3, invert_T(kf_T_wc[3]) @ kf_T_wc[1])
    assert moved == len(range(1, 2500, 3)) and 1 not in set(fp.keyframe_indices().tolist())
    after = fp.world_poses(kf_T_wc)
    np.testing.assert_allclose(np.stack([T for _, _, T in after]), np.stack(world), atol=1e-9)
    # and they now follow keyframe 3's corrections, not keyframe 1's
    fixed = kf_T_wc.copy()
    fixed[3] = _rigid(rng)
    moved_T = fp.world_poses(fixed)[1][2]
    np.testing.assert_allclose(moved_T, fixed[3] @ invert_T(kf_T_wc[3]) @ world[1], atol=1e-9)
    k, T_ref_c = fp.last()
    assert k == 2499 % 3 and T_ref_c.shape == (4, 4) and T_ref_c[3].tolist() == [0, 0, 0, 1]


def test_empty_store():
    fp = FramePoses()
    assert len(fp) == 0 and fp.world_poses(np.zeros((0, 4, 4))) == []
    with pytest.raises(IndexError):
        fp.last()
