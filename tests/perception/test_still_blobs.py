"""Still class blobs (perception/still_blobs.py): a segmenter's false positive on a static object is
spared after a while; anything that walked stays masked."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgs_edge.core.types import Detection, Frame, Intrinsics, Mask, Pose
from rgs_edge.errors import ConfigError
from rgs_edge.perception.cadence import MaskScheduler
from rgs_edge.perception.config import PerceptionConfig, ScheduleConfig, StillConfig
from rgs_edge.perception.still_blobs import (StillBlobs, associate, blob_points_w, blob_scores, is_still,
                                             still_filled, voxel_keys, without_blobs)
from tests.perception.scene import H, K, W, WALL, Patch, pose, render

CFG = StillConfig(enabled=True)
INTR = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], W, H)


def _slab(x0: float, n: int = 400, seed: int = 0) -> np.ndarray:
    """Points (n,3) of a 0.4 x 0.8 m body-sized slab at 2 m, its left side at x0."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(x0, x0 + 0.4, n), rng.uniform(-0.4, 0.4, n), rng.uniform(2.0, 2.2, n)])


def test_voxel_overlap_tells_a_moved_body_from_a_resampled_one():
    anchor = voxel_keys(_slab(0.0, seed=0), 0.1)
    assert np.all(np.diff(anchor) > 0)  # sorted, unique
    assert still_filled(anchor, _slab(0.0, seed=1), 0.1) > 0.9  # the same place seen again
    assert still_filled(anchor, _slab(0.03, seed=1), 0.1) > 0.9  # pose noise: neighbours count
    assert still_filled(anchor, _slab(0.6, seed=1), 0.1) < 0.05  # walked away
    assert still_filled(anchor, np.zeros((0, 3)), 0.1) == 0.0
    around = voxel_keys(np.array([[0.05, 0.05, -0.05]]), 0.1, neighbours=True)
    assert around.size == 27 and np.isin(voxel_keys(np.array([[0.15, -0.05, -0.15]]), 0.1), around).all()
    assert not np.isin(voxel_keys(np.array([[0.25, 0.05, 0.05]]), 0.1), around).any()


def test_a_static_blob_that_flickers_over_its_parts_is_spared_after_min_s():
    tracks = []
    rng = np.random.default_rng(3)
    for k in range(40):  # 2.6 s of detections every 2nd frame at 30 Hz
        t = k / 15
        part = _slab(0.0, seed=k)
        part = part[part[:, 0] < rng.uniform(0.2, 0.4)]  # the segmenter covers a varying share
        tracks, slot = associate(tracks, [part], t, CFG)
        assert slot == [0] and not tracks[0].moved
    assert is_still(tracks[0], 39 / 15, CFG)
    assert not is_still(tracks[0], tracks[0].t_first_s + CFG.min_s - 0.1, CFG)


def test_a_blob_on_a_small_part_of_its_first_place_is_not_a_move():
    """The segmenter's blob on a static object shrinks to a small part of it now and then (the
    photo-textured box on a table, first seen with the table top): filling little of the first
    place, but lying in it, the blob has not moved."""
    def table(seed: int) -> np.ndarray:  # a 1.2 x 0.4 m top at 2 m, seen with the box on it
        rng = np.random.default_rng(seed)
        return np.column_stack([rng.uniform(0.0, 1.2, 3000), rng.uniform(0.0, 0.4, 3000), rng.uniform(2.0, 2.1, 3000)])

    tracks, _ = associate([], [table(0)], 0.0, CFG)
    rng = np.random.default_rng(5)
    for k in range(1, 40):
        x0 = rng.uniform(0.3, 0.7)  # within assoc_m of the last place
        part = table(k)
        part = part[(part[:, 0] >= x0) & (part[:, 0] < x0 + 0.2)]  # the box, or a piece of the top
        assert still_filled(tracks[0].anchor_keys, part, CFG.voxel_m) < CFG.min_overlap  # little of it
        tracks, slot = associate(tracks, [part], k / 15, CFG)
        assert slot == [0] and not tracks[0].moved, k
    assert is_still(tracks[0], 39 / 15, CFG)


def test_a_walking_person_is_never_spared_even_when_they_stop():
    tracks = []
    for k in range(60):
        t = k / 15
        x = min(1.0 * t, 1.2)  # walks at 1 m/s, stands still from 1.2 s on
        tracks, slot = associate(tracks, [_slab(x, seed=k)], t, CFG)
        assert slot == [0], k  # one track throughout (a step of 7 cm per detection)
        assert not is_still(tracks[0], t, CFG), k
    assert tracks[0].moved


def test_a_spared_blob_that_starts_to_move_is_masked_again():
    tracks = []
    for k in range(40):
        tracks, _ = associate(tracks, [_slab(0.0, seed=k)], k / 15, CFG)
    assert is_still(tracks[0], 39 / 15, CFG)
    for k in range(40, 50):
        tracks, _ = associate(tracks, [_slab(0.07 * (k - 39), seed=k)], k / 15, CFG)
    assert tracks[0].moved and not is_still(tracks[0], 49 / 15, CFG)


def test_a_blob_first_seen_as_a_sliver_gathers_its_place_before_deciding():
    sliver = _slab(0.0, seed=0)
    sliver = sliver[(sliver[:, 0] < 0.05) & (sliver[:, 1] > -0.2) & (sliver[:, 1] < 0.0)]
    tracks, _ = associate([], [sliver], 0.0, CFG)
    assert tracks[0].anchor_keys.size < CFG.min_voxels
    for k in range(1, 40):  # the whole object from then on: not a move
        tracks, _ = associate(tracks, [_slab(0.0, seed=k)], k / 15, CFG)
    assert not tracks[0].moved and tracks[0].anchor_keys.size >= CFG.min_voxels


def test_tracks_match_nearest_blob_and_are_forgotten():
    tracks, slot = associate([], [_slab(0.0), _slab(2.0)], 0.0, CFG)
    assert slot == [0, 1] and len(tracks) == 2
    tracks, slot = associate(tracks, [_slab(2.02, seed=1), _slab(0.01, seed=1)], 0.1, CFG)
    assert slot == [1, 0]
    tracks, slot = associate(tracks, [np.zeros((0, 3))], 0.1 + CFG.forget_s + 0.1, CFG)
    assert tracks == [] and slot == [None]  # unseen too long; a blob without depth starts nothing


def test_blob_points_are_the_blob_front_in_world_coordinates():
    box = Patch(1.5, -0.2, 0.2, -0.2, 0.2, (255, 0, 0))
    T_wc = pose(tx=0.3)
    _, depth, ids = render(T_wc, [WALL, box])
    dyn = ids == 1
    grown = dyn.copy()
    grown[:, 1:] |= dyn[:, :-1]
    grown[:, 2:] |= dyn[:, :-2]  # a margin onto the wall behind, as the dilation adds
    lab, boxes, pts = blob_points_w(grown, depth, K, T_wc, 2)
    assert lab.shape == (H // 2, W // 2) and len(pts) == 1 and boxes.shape == (2, 5)
    v, u = np.nonzero(grown[::2, ::2])
    box_px = (2 * u.min(), 2 * v.min(), 2 * (u.max() - u.min() + 1), 2 * (v.max() - v.min() + 1))
    assert tuple(boxes[1]) == box_px + (u.size,)
    assert np.allclose(pts[0][:, 2], 1.5, atol=1e-6)  # the wall (z = 3 m) is behind: not the front
    assert np.all(np.abs(pts[0][:, :2]) <= 0.2 + 1e-6)


def _detected(dyn: np.ndarray, score: float) -> Mask:
    v, u = np.nonzero(dyn)
    if v.size == 0:
        return Mask(0, dyn, (), "detector")
    return Mask(0, dyn, (Detection(0, "person", score, (u.min(), v.min(), u.max() + 1, v.max() + 1)),), "detector")


def test_without_blobs_drops_whole_blobs_by_their_grid_samples():
    dyn = np.zeros((H, W), bool)
    dyn[10:40, 10:40] = True
    dyn[60:90, 100:130] = True
    dyn[50, 60] = True  # a single pixel off the grid of step 4: no sample, kept
    lab, _, _ = blob_points_w(dyn, np.ones((H, W), np.float32), K, np.eye(4), 4)
    drop = np.zeros(lab.max() + 1, bool)
    drop[lab[15 // 4, 15 // 4]] = True
    out = without_blobs(dyn, lab, drop, 4)
    assert not out[10:40, 10:40].any() and out[60:90, 100:130].all() and out[50, 60]


def test_blob_scores_take_the_best_detection_meeting_each_blob():
    boxes = np.array([[0, 0, 160, 120], [10, 10, 20, 20], [100, 50, 10, 10]])
    dets = (Detection(0, "person", 0.4, (12.0, 12.0, 20.0, 20.0)),
            Detection(0, "person", 0.9, (25.0, 25.0, 40.0, 40.0)))
    assert blob_scores(boxes, dets)[1:].tolist() == [0.9, 1.0]  # the second blob: no detection, never unsure


@pytest.mark.parametrize("score, spared", [(0.4, True), (0.9, False)])
def test_spare_takes_a_still_blob_the_detector_is_unsure_of_out(score, spared):
    box = Patch(1.5, -0.2, 0.2, -0.2, 0.2, (255, 0, 0))
    still = StillBlobs(CFG)
    for k in range(40):
        T_wc = pose(tx=0.01 * k)  # the camera moves, the box does not
        _, depth, ids = render(T_wc, [WALL, box])
        dyn, n = still.spare(_detected(ids == 1, score), depth, K, T_wc, k / 15)
        if k / 15 < CFG.min_s:
            assert n == 0 and np.array_equal(dyn, ids == 1), k
    assert (n == 1 and not dyn.any()) if spared else (n == 0 and np.array_equal(dyn, ids == 1))


def test_a_blob_the_motion_check_sees_move_is_never_spared():
    box = Patch(1.5, -0.2, 0.2, -0.2, 0.2, (255, 0, 0))
    still = StillBlobs(CFG)
    for k in range(40):
        T_wc = pose(tx=0.01 * k)
        _, depth, ids = render(T_wc, [WALL, box])
        edge = (ids == 1) & (np.cumsum(ids == 1, axis=1) <= 3)  # the leading strip a push flags
        dyn, n = still.spare(_detected(ids == 1, 0.4), depth, K, T_wc, k / 15, motion=edge if k == 5 else None)
    assert n == 0 and np.array_equal(dyn, ids == 1) and still.tracks[0].moved


def _frames(n, box_x):
    frames, truth, poses = [], {}, {}
    for i in range(n):
        T = pose(tx=0.01 * i)
        rgb, depth, ids = render(T, [WALL, Patch(1.5, box_x(i), box_x(i) + 0.4, -0.2, 0.2, (255, 0, 0))])
        frames.append(Frame(i, i / 30, 0, rgb, depth, INTR))
        truth[i], poses[i] = ids == 1, T
    return frames, truth, poses


class _TruthDetector:
    """The rendered box as a detection the segmenter is unsure of (score 0.4)."""

    def __init__(self, truth):
        self.truth = truth

    def warmup(self) -> None:
        pass

    def detect(self, frame: Frame) -> Mask:
        return dataclasses.replace(_detected(self.truth[frame.frame_id], 0.4), frame_id=frame.frame_id)


def _masks(frames, truth, poses, still: bool):
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=2, pose_lag_frames=0), combine="class",
                           still=StillConfig(enabled=still))
    sched = MaskScheduler(cfg, _TruthDetector(truth))
    masks = []
    for f in frames:
        masks.append(sched.mask_for(f))
        sched.feedback.note_tracked(f.frame_id, Pose(poses[f.frame_id]), False)
    return masks, sched.counts


@pytest.mark.parametrize("walking", [False, True])
def test_scheduler_spares_a_still_false_positive_and_counts_it(walking):
    frames, truth, poses = _frames(90, (lambda i: -0.4 + 0.03 * i) if walking else (lambda i: -0.2))
    plain, _ = _masks(frames, truth, poses, still=False)
    spared, counts = _masks(frames, truth, poses, still=True)
    same = [np.array_equal(a.dynamic, b.dynamic) for a, b in zip(plain, spared)]
    assert all(same[:60])  # nothing is spared before min_s (2 s at 30 Hz)
    if walking:
        assert counts["still_blobs_spared"] == 0 and all(same)
    else:
        assert counts["still_blobs_spared"] > 0
        late = [m for m in spared if m.frame_id >= 75]
        assert all(not (m.dynamic & truth[m.frame_id]).any() for m in late)
        assert all(m.dynamic[truth[m.frame_id]].all() for m in plain[75:] if m.source == "detector")


def test_still_config_rejects_an_association_radius_below_a_voxel():
    with pytest.raises(ConfigError, match="perception.still.assoc_m"):
        StillConfig(assoc_m=0.05, voxel_m=0.1).validate()
