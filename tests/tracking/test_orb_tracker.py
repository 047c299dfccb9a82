"""OrbTracker end to end on the ray-cast box room (320x240 to keep CI fast)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgs_edge.core.types import Frame, Mask, TrackState
from rgs_edge.errors import ShapeError
from rgs_edge.tracking import OrbTracker, TrackerConfig
from rgs_edge.tracking.base import Tracker
from tests.tracking.scene import ate_rmse_m, render_sequence


@pytest.fixture(scope="module")
def static_seq():
    return render_sequence(60, 320, 240, seed=0)


@pytest.fixture(scope="module")
def people_seq():
    return render_sequence(60, 320, 240, seed=1, people=True)


def _run(seq, cfg=None, masks=True):
    tr = OrbTracker(cfg or TrackerConfig(), seq.intrinsics)
    results = [tr.track(f, m if masks else None) for f, m in zip(seq.frames, seq.masks)]
    traj = tr.final_trajectory()
    ate = ate_rmse_m([seq.gt_T_wc[i] for i, _, _ in traj], [p.T_wc for _, _, p in traj])
    return tr, results, ate


def test_static_scene_accuracy(static_seq):
    tr, res, ate = _run(static_seq)
    assert isinstance(tr, Tracker)
    assert all(r.state == TrackState.OK for r in res)
    assert ate < 0.015  # 320x240 (half the focal length of the 640x480 target)
    assert tr.counts()["pose_guard_rejections"] == 0  # nothing moves: the spike guard never fires
    assert len(tr.final_trajectory()) == 60
    kfs = tr.keyframe_poses()
    assert kfs[0][0] == 0 and 2 <= len(kfs) <= 30
    assert [r.kf_id for r in res if r.kf_id is not None] == list(range(len(kfs)))
    assert all(r.want_keyframe for r in res if r.kf_id is not None)
    # the rule's T_gap bounds the distance between keyframes
    ids = [k[0] for k in kfs]
    assert max(np.diff(ids)) <= TrackerConfig().keyframe.t_gap


def test_frame_poses_follow_keyframe_refinement(static_seq):
    tr, res, _ = _run(static_seq)
    final = {fid: p.T_wc for fid, _, p in tr.final_trajectory()}
    for fid, _, pose in tr.keyframe_poses():
        assert np.allclose(final[fid], pose.T_wc, atol=1e-9)


def test_people_with_masks_beats_without(people_seq):
    _, res_m, ate_m = _run(people_seq, masks=True)
    _, _, ate_n = _run(people_seq, masks=False)
    assert all(r.state != TrackState.LOST for r in res_m)
    assert ate_m < 0.02
    assert ate_m <= ate_n + 0.002  # masks never make it clearly worse


def test_keypoints_in_mask_never_used(people_seq):
    tr = OrbTracker(TrackerConfig(), people_seq.intrinsics)
    for f, m in zip(people_seq.frames[:10], people_seq.masks[:10]):
        tr.track(f, m)
    for kf in tr.kfs:
        dyn = people_seq.masks[kf.frame_id].dynamic
        u = np.rint(kf.feats.uv[:, 0]).astype(int)
        v = np.rint(kf.feats.uv[:, 1]).astype(int)
        assert not dyn[v, u].any()


def test_orbslam3_rule_selectable(static_seq):
    cfg = dataclasses.replace(TrackerConfig(), keyframe=dataclasses.replace(TrackerConfig().keyframe, rule="orbslam3"))
    tr, res, ate = _run(static_seq, cfg)
    # the rules decide differently on the same frames (the paper's makes one every <= T_gap
    # frames; ORB-SLAM3's follows its ref-keyframe ratio and its 30-frame cap)
    assert ate < 0.02 and all(r.state == TrackState.OK for r in res)
    ids = [k[0] for k in tr.keyframe_poses()]
    assert ids != [k[0] for k in _run(static_seq)[0].keyframe_poses()]
    assert max(np.diff(ids)) <= TrackerConfig().keyframe.orb_max_frames + 1


def test_depth_holes_do_not_stop_tracking():
    seq = render_sequence(40, 320, 240, seed=2, depth_holes=True)
    _, res, ate = _run(seq)
    assert all(r.state == TrackState.OK for r in res) and ate < 0.02


def test_lost_then_relocalised(static_seq):
    tr = OrbTracker(TrackerConfig(), static_seq.intrinsics)
    frames = static_seq.frames
    for f in frames[:30]:
        assert tr.track(f, None).state == TrackState.OK
    blank = Frame(30, 1.0, 0, np.zeros_like(frames[30].rgb), np.zeros_like(frames[30].depth_m), frames[30].intrinsics)
    assert tr.track(blank, None).state == TrackState.LOST
    # come back 5 frames earlier than we left (the camera returns to a known place)
    back = frames[25]
    again = Frame(31, 1.1, 0, back.rgb, back.depth_m, back.intrinsics)
    r = tr.track(again, None)
    assert r.state == TrackState.RELOCALIZED and tr.n_relocalisations == 1
    err = np.linalg.norm(r.pose.T_wc[:3, 3] - static_seq.gt_T_wc[25][:3, 3] + static_seq.gt_T_wc[0][:3, 3])
    assert err < 0.03
    assert tr.track(Frame(32, 1.2, 0, frames[26].rgb, frames[26].depth_m, frames[26].intrinsics), None).state == TrackState.OK


def test_initialising_without_depth_then_reset(static_seq):
    tr = OrbTracker(TrackerConfig(), static_seq.intrinsics)
    f = static_seq.frames[0]
    r = tr.track(Frame(0, 0.0, 0, f.rgb, np.zeros_like(f.depth_m), f.intrinsics), None)
    assert r.state == TrackState.INITIALIZING and r.pose is None
    assert tr.track(static_seq.frames[1], None).state == TrackState.OK
    tr.reset()
    assert tr.keyframe_poses() == [] and tr.final_trajectory() == []


def test_wrong_sizes_rejected(static_seq):
    tr = OrbTracker(TrackerConfig(), static_seq.intrinsics)
    with pytest.raises(ShapeError, match="mask"):
        tr.track(static_seq.frames[0], Mask(0, np.zeros((10, 10), bool)))


def test_keyframes_hand_out_static_keypoints_with_depth(people_seq):
    """Frames that become keyframes carry their static keypoints (the mapper seeds at them);
    other frames carry none."""
    tr = OrbTracker(TrackerConfig(), people_seq.intrinsics)
    n_kf = 0
    for f, m in zip(people_seq.frames[:30], people_seq.masks[:30]):
        r = tr.track(f, m)
        if r.kf_id is None:
            assert r.keypoints_px is None
            continue
        n_kf += 1
        kp = r.keypoints_px
        assert kp.ndim == 2 and kp.shape[1] == 2 and kp.shape[0] >= 50
        u, v = np.rint(kp[:, 0]).astype(int), np.rint(kp[:, 1]).astype(int)
        assert not m.dynamic[v, u].any()
        assert (f.depth_m[v, u] > 0).mean() > 0.95  # sampled depth may be bilinear at hole edges
    assert n_kf >= 2


def test_outliers_reported_with_residuals_and_more_on_unmasked_people(static_seq, people_seq):
    _, res_s, _ = _run(static_seq)
    _, res_p, _ = _run(people_seq, masks=False)
    tracked = [r for r in res_s[1:] if r.pose is not None]
    assert all(r.outliers_px is not None and r.outliers_px.shape[1] == 4 for r in tracked)
    assert all(r.outliers_px is None for r in res_s if r.pose is None)
    # Each outlier's residual exceeds what an inlier may have (the pose rejected it).
    big = np.concatenate([np.linalg.norm(r.outliers_px[:, 2:], axis=1) for r in tracked] + [np.zeros(0)])
    assert big.size == 0 or np.median(big) > 1.0
    n = lambda rs: np.mean([len(r.outliers_px) for r in rs[1:] if r.outliers_px is not None])
    assert n(res_p) > n(res_s)  # people moving through the map's points are rejected by the pose


def test_motion_prior_reaches_the_refinement_and_keeps_accuracy(static_seq, people_seq, monkeypatch):
    import rgs_edge.tracking.pose_opt as pose_opt

    seen = []
    refine = pose_opt.refine_pose

    def spy(*args, **kwargs):
        seen.append(args[5] if len(args) > 5 else kwargs.get("prior"))
        return refine(*args, **kwargs)

    monkeypatch.setattr(pose_opt, "refine_pose", spy)
    base = TrackerConfig()
    prior_on = dataclasses.replace(base.pose, motion_prior_m=0.02, motion_prior_deg=1.0)
    cfg = dataclasses.replace(base, pose=prior_on)
    tr, res, ate = _run(static_seq, cfg)
    assert all(r.state == TrackState.OK for r in res) and ate < 0.015
    assert tr.counts()["pose_guard_rejections"] == 0
    priors = [p for p in seen if p is not None]
    assert priors and all(np.allclose(p.info[:3], 1 / 0.02**2) for p in priors)
    assert seen.count(None) < len(seen) / 4  # only before a velocity exists, and relocalisation
    _, res_p, ate_p = _run(people_seq, cfg)
    assert all(r.state != TrackState.LOST for r in res_p) and ate_p < 0.02
    seen.clear()
    _run(static_seq)  # off by default: no prior anywhere
    assert seen and all(p is None for p in seen)
