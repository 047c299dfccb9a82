"""Keyframe culling: the pure redundancy rule, and the tracker removing redundant keyframes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgs_edge.core.types import TrackState
from rgs_edge.errors import ShapeError
from rgs_edge.tracking import OrbTracker, TrackerConfig
from rgs_edge.tracking.config import CullingConfig
from rgs_edge.tracking.kf_culling import PooledObservations, redundant_keyframes
from tests.tracking.scene import ate_rmse_m, render_sequence


def _obs(rows):
    a = np.array(rows, np.int64).reshape(-1, 4)
    return PooledObservations(a[:, 0], a[:, 1], a[:, 2], a[:, 3].astype(bool))


def _seen_by(kf, pids, octave=0, depth=1):
    return [(kf, p, octave, depth) for p in pids]


def test_keyframe_seen_by_three_others_is_redundant():
    pids = range(10)
    rows = _seen_by(5, pids) + _seen_by(1, pids) + _seen_by(2, pids) + _seen_by(3, pids[:6])
    # only 6 of 10 points have a third observer: not redundant
    assert redundant_keyframes(_obs(rows), np.array([5]), CullingConfig()) == []
    rows += _seen_by(3, range(6, 10))
    assert redundant_keyframes(_obs(rows), np.array([5]), CullingConfig()) == [(5, 1)]
    assert redundant_keyframes(_obs(rows), np.array([5]), CullingConfig(min_observers=4)) == []


def test_only_observers_at_the_same_or_a_finer_scale_count():
    pids = range(10)
    coarse = _seen_by(5, pids, octave=0) + sum((_seen_by(k, pids, octave=2) for k in (1, 2, 3)), [])
    assert redundant_keyframes(_obs(coarse), np.array([5]), CullingConfig()) == []
    near = _seen_by(5, pids, octave=0) + sum((_seen_by(k, pids, octave=1) for k in (1, 2, 3)), [])
    assert redundant_keyframes(_obs(near), np.array([5]), CullingConfig()) == [(5, 1)]
    assert redundant_keyframes(_obs(near), np.array([5]), CullingConfig(octave_tolerance=0)) == []


def test_points_without_depth_do_not_count_and_a_keyframe_without_any_is_kept():
    pids = range(10)
    rows = _seen_by(5, pids, depth=0) + sum((_seen_by(k, pids) for k in (1, 2, 3)), [])
    assert redundant_keyframes(_obs(rows), np.array([5]), CullingConfig()) == []
    # two unmatched points without depth do not stop a keyframe whose depth points are covered
    rows = (_seen_by(5, pids) + _seen_by(5, [20, 21], depth=0)
            + sum((_seen_by(k, pids) for k in (1, 2, 3)), []))
    assert redundant_keyframes(_obs(rows), np.array([5]), CullingConfig()) == [(5, 1)]


def test_decisions_are_sequential_a_culled_keyframe_stops_counting():
    pids = range(10)
    rows = sum((_seen_by(k, pids) for k in (1, 2, 3, 4)), [])
    # each of 1..4 is seen by the three others; after culling two, the rest have only two observers
    out = redundant_keyframes(_obs(rows), np.array([1, 2, 3, 4]), CullingConfig())
    assert [c for c, _ in out] == [1]
    assert out[0][1] in (2, 3, 4)


def test_parent_is_the_keyframe_sharing_most_points():
    rows = (_seen_by(5, range(10)) + _seen_by(1, range(4)) + _seen_by(2, range(10)) + _seen_by(3, range(10))
            + _seen_by(4, range(10)))
    assert redundant_keyframes(_obs(rows), np.array([5]), CullingConfig()) == [(5, 2)]


def test_observations_checked():
    with pytest.raises(ShapeError, match="culling observations pid"):
        PooledObservations(np.zeros(3, np.int64), np.zeros(2, np.int64), np.zeros(3, np.int64), np.ones(3, bool))


# -- the tracker on a slow static sequence replayed back and forth (views repeat) --------------
@pytest.fixture(scope="module")
def slow_seq():
    return render_sequence(60, 320, 240, seed=0, motion_scale=0.5)


def _pingpong(n, m):
    return [k if k < m else 2 * m - 2 - k for k in (i % (2 * m - 2) for i in range(n))]


def _cfg(culling: bool, **loop):
    cfg = TrackerConfig()
    return dataclasses.replace(cfg, local_ba=dataclasses.replace(cfg.local_ba, mode="inline"),
                               culling=dataclasses.replace(cfg.culling, enabled=culling),
                               loop=dataclasses.replace(cfg.loop, **loop))


def _run(seq, cfg, n=240):
    idx = _pingpong(n, len(seq.frames))
    tr = OrbTracker(cfg, seq.intrinsics)
    res = [tr.track(dataclasses.replace(seq.frames[k], frame_id=i, t_sensor_s=i / 30), seq.masks[k])
           for i, k in enumerate(idx)]
    traj = tr.final_trajectory()
    ate = ate_rmse_m([seq.gt_T_wc[idx[fid]] for fid, _, _ in traj], [p.T_wc for _, _, p in traj])
    return tr, res, traj, ate


@pytest.fixture(scope="module")
def runs(slow_seq):
    return {on: _run(slow_seq, _cfg(on)) for on in (False, True)}


def test_culling_removes_redundant_keyframes_and_keeps_ate(runs):
    tr_off, _, traj_off, ate_off = runs[False]
    tr_on, res_on, traj_on, ate_on = runs[True]
    c_on, c_off = tr_on.counts(), tr_off.counts()
    assert c_off["keyframes_culled"] == 0
    assert c_on["keyframes_culled"] >= 3
    assert c_on["keyframes"] + c_on["keyframes_culled"] == sum(r.kf_id is not None for r in res_on)
    assert c_on["keyframes"] < c_off["keyframes"]
    assert all(r.state == TrackState.OK for r in res_on)
    assert ate_on < 1.25 * ate_off + 0.001, (ate_on, ate_off)
    # every frame's pose is still written, in order
    assert [fid for fid, _, _ in traj_on] == list(range(240)) == [fid for fid, _, _ in traj_off]


def test_first_keyframe_never_culled(runs):
    tr, _, _, _ = runs[True]
    assert not tr.kfs[0].culled
    assert tr.keyframe_poses()[0][0] == 0
    assert len(tr.keyframe_poses()) == tr.counts()["keyframes"]
    culled = [kf for kf in tr.kfs if kf.culled]
    assert culled and all(kf.point_ids.size == 0 and len(kf.feats) == 0 for kf in culled)
    # nothing refers to a culled keyframe any more: frames, points, the local map
    dead = {kf.kf_id for kf in culled}
    assert not dead & set(tr._frames.keyframe_indices().tolist())
    assert not dead & set(tr.points.ref_kf[: tr.points.n].tolist())


def test_removing_a_keyframe_keeps_every_world_pose(slow_seq):
    cfg = _cfg(False)
    tr, _, traj, _ = _run(slow_seq, cfg, n=120)
    c = len(tr.kfs) // 2
    tr._remove_keyframe(c, c - 1)
    after = tr.final_trajectory()
    assert len(after) == len(traj)
    for (f0, _, p0), (f1, _, p1) in zip(traj, after):
        assert f0 == f1 and np.allclose(p0.T_wc, p1.T_wc, atol=1e-9)
    assert tr.kfs[c].culled and tr.counts()["keyframes_culled"] == 1


def test_loop_closure_still_works_with_culling(slow_seq):
    """The soak's loop: the sequence replayed back and forth, closed against old keyframes."""
    tr, res, traj, ate = _run(slow_seq, _cfg(True, min_kf_gap=4, every_n_kfs=1, min_correction_m=0.0), n=360)
    c = tr.counts()
    assert c["loop_closures"] >= 1, c
    assert c["keyframes_culled"] >= 1
    assert len(traj) == 360 and all(r.state == TrackState.OK for r in res)
    assert not any(tr.kfs[k].culled for k in tr._loop.pinned())  # loop edges keep their keyframes
    assert ate < 0.02


def test_loop_closure_on_the_local_mapping_thread(slow_seq, monkeypatch):
    """Thread mode: the verified loop's pose graph is solved on the worker, and the keyframes
    and frames tracked while it was solved follow the correction."""
    import threading

    import rgs_edge.tracking.local_mapping as lm

    solved_on = []
    solve = lm.solve_pose_graph

    def recording(job):
        solved_on.append(threading.current_thread().name)
        return solve(job)

    monkeypatch.setattr(lm, "solve_pose_graph", recording)
    cfg = _cfg(True, min_kf_gap=4, every_n_kfs=1, min_correction_m=0.0)
    cfg = dataclasses.replace(cfg, local_ba=dataclasses.replace(cfg.local_ba, mode="thread"))
    tr, res, traj, ate = _run(slow_seq, cfg, n=360)
    tr.close()
    c = tr.counts()
    assert c["loop_closures"] >= 1, c
    assert solved_on and set(solved_on) == {"rgs-local-ba"}
    assert len(traj) == 360 and all(r.state == TrackState.OK for r in res)
    assert not any(tr.kfs[k].culled for k in tr._loop.pinned())
    assert ate < 0.02
