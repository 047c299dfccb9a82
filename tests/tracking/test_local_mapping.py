"""The local BA thread: results equal the inline solve, errors reach the tracker thread."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rgs_edge.core.types import TrackState
from rgs_edge.errors import StageError
from rgs_edge.tracking import OrbTracker, TrackerConfig
from rgs_edge.tracking import local_mapping
from rgs_edge.tracking.local_ba import BAProblem, LocalBAJob, solve_local_ba
from rgs_edge.tracking.local_mapping import LocalBAWorker
from tests.tracking.scene import ate_rmse_m, render_sequence

K = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


def _job(seed: int = 0) -> LocalBAJob:
    rng = np.random.default_rng(seed)
    T = np.stack([np.eye(4)] * 2)
    T[1, 0, 3] = -0.1
    p = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(2, 4, 50)])
    cam, pt = np.repeat([0, 1], 50), np.tile(np.arange(50), 2)
    p_c = p[pt] + T[cam, :3, 3]
    uv = p_c[:, :2] / p_c[:, 2:] * 525.0 + [319.5, 239.5] + rng.normal(0, 0.5, (100, 2))
    prob = BAProblem(T, np.array([False, True]), p + rng.normal(0, 0.01, p.shape), cam, pt, uv, p_c[:, 2],
                     np.ones(100))
    return LocalBAJob(prob, np.array([0, 1]), np.arange(50), np.arange(100), pt, np.full(100, 7.815), 131.0, 5)


def test_worker_result_equals_inline_solve():
    job = _job()
    w = LocalBAWorker(K)
    try:
        assert w.poll() is None and w.wait() is None  # nothing in flight
        w.submit(job, tag=7)
        assert w.busy
        with pytest.raises(StageError, match="in flight"):
            w.submit(job)
        got_job, res, tag = w.wait(timeout_s=30)
        assert got_job is job and tag == 7 and not w.busy
        ref = solve_local_ba(job, K)
        assert np.array_equal(res.T_cw, ref.T_cw) and np.array_equal(res.p_w, ref.p_w)
    finally:
        w.close()
    with pytest.raises(StageError, match="close"):
        w.submit(job)


def test_worker_error_is_reraised_on_the_caller(monkeypatch):
    def boom(job, K):
        raise FloatingPointError("singular window")

    monkeypatch.setattr(local_mapping, "solve_local_ba", boom)
    w = LocalBAWorker(K)
    try:
        w.submit(_job())
        with pytest.raises(StageError, match="singular window"):
            w.wait(timeout_s=30)
        assert not w.busy  # the worker survives and takes the next job
        monkeypatch.setattr(local_mapping, "solve_local_ba", solve_local_ba)
        w.submit(_job(1))
        assert w.wait(timeout_s=30) is not None
    finally:
        w.close()


@pytest.fixture(scope="module")
def seq():
    return render_sequence(60, 320, 240, seed=0)


def _cfg(mode: str) -> TrackerConfig:
    c = TrackerConfig()
    return dataclasses.replace(c, local_ba=dataclasses.replace(c.local_ba, mode=mode))


def _run(seq, cfg):
    tr = OrbTracker(cfg, seq.intrinsics)
    res = [tr.track(f, m) for f, m in zip(seq.frames, seq.masks)]
    traj = tr.final_trajectory()
    tr.close()
    return tr, res, traj


def test_thread_mode_tracks_as_well_as_inline(seq):
    tr, res, traj = _run(seq, _cfg("thread"))
    assert all(r.state == TrackState.OK for r in res) and len(traj) == 60
    assert tr.n_ba_applied >= 1 and not tr._ba_worker.busy  # final_trajectory flushed the last job
    ate_t = ate_rmse_m([seq.gt_T_wc[i] for i, _, _ in traj], [p.T_wc for _, _, p in traj])
    _, _, traj_i = _run(seq, _cfg("inline"))
    ate_i = ate_rmse_m([seq.gt_T_wc[i] for i, _, _ in traj_i], [p.T_wc for _, _, p in traj_i])
    assert ate_t < 0.015 and ate_t <= ate_i + 0.003


def test_inline_mode_is_deterministic(seq):
    short = dataclasses.replace(seq, frames=seq.frames[:30], masks=seq.masks[:30])
    a = _run(short, _cfg("inline"))[2]
    b = _run(short, _cfg("inline"))[2]
    assert all(np.array_equal(p.T_wc, q.T_wc) for (_, _, p), (_, _, q) in zip(a, b))


def test_ba_thread_error_surfaces_in_track(seq, monkeypatch):
    def boom(job, K):
        raise FloatingPointError("BA diverged")

    monkeypatch.setattr(local_mapping, "solve_local_ba", boom)
    tr = OrbTracker(_cfg("thread"), seq.intrinsics)
    try:
        with pytest.raises(StageError, match="BA diverged"):
            for f in seq.frames:
                tr.track(f, None)
            tr.final_trajectory()
    finally:
        tr.close()


def test_thread_mode_scores_loop_candidates_on_the_worker(seq):
    c = _cfg("thread")
    c = dataclasses.replace(c, loop=dataclasses.replace(c.loop, min_kf_gap=1, every_n_kfs=1))
    tr, res, traj = _run(seq, c)
    assert all(r.state == TrackState.OK for r in res)
    # every keyframe after the first is due a check (one not started when a newer one comes is
    # replaced by it: how many run depends on thread timing)
    assert 1 <= tr.n_loop_checks <= len(tr.kfs) - 1
    assert tr._ba_worker.n_solved == tr.n_loop_checks + tr.n_ba_applied + tr.n_ba_dropped
    ate = ate_rmse_m([seq.gt_T_wc[i] for i, _, _ in traj], [p.T_wc for _, _, p in traj])
    assert ate < 0.015


def test_worker_lowers_its_own_priority_only():
    import os

    me = os.getpriority(os.PRIO_PROCESS, 0)
    seen = {}

    def probe(job, K):
        import threading

        seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
        return solve_local_ba(job, K)

    w = LocalBAWorker(K, nice=3)
    try:
        original = local_mapping.solve_local_ba
        local_mapping.solve_local_ba = probe
        try:
            w.submit(_job())
            assert w.wait(timeout_s=30) is not None
        finally:
            local_mapping.solve_local_ba = original
    finally:
        w.close()
    assert seen["nice"] == min(me + 3, 19) and os.getpriority(os.PRIO_PROCESS, 0) == me


def test_close_mid_run_then_read_does_not_hang(seq):
    tr = OrbTracker(_cfg("thread"), seq.intrinsics)
    for f in seq.frames[:25]:
        tr.track(f, None)
    tr.close()
    tr.close()  # idempotent
    assert len(tr.final_trajectory()) == 25 and len(tr.keyframe_poses()) == len(tr.kfs)


@pytest.mark.parametrize("where", ["pose", "point", "observation"])
def test_non_finite_ba_input_never_reaches_the_solver(where, monkeypatch):
    from rgs_edge.tracking import local_ba

    job = _job()
    if where == "pose":
        job.prob.T_cw0[1, 0, 3] = np.nan
    elif where == "point":
        job.prob.p_w0[3, 2] = np.inf
    else:
        job.prob.uv[5, 0] = np.nan
    called = []
    monkeypatch.setattr(local_ba, "solve_ba", lambda *a: called.append(1))
    assert local_ba.job_problem(job) is not None
    assert local_ba.solve_local_ba(job, K) is None and not called
    assert local_ba.result_problem(None) is not None


def test_non_finite_ba_result_is_not_applied(monkeypatch):
    """A solve that diverges to NaN is skipped and counted; the tracker goes on, map unchanged."""
    from rgs_edge.tracking import local_ba

    def nan_solve(prob, K_, bf, delta, iterations, converged_rel=0.0):
        return np.full_like(prob.T_cw0, np.nan), prob.p_w0 * np.nan, np.zeros(prob.cam.size)

    monkeypatch.setattr(local_ba, "solve_ba", nan_solve)
    frames = render_sequence(25, seed=4).frames
    cfg = dataclasses.replace(TrackerConfig(), local_ba=dataclasses.replace(TrackerConfig().local_ba, mode="inline"))
    tr = OrbTracker(cfg, frames[0].intrinsics)
    res = [tr.track(f, None) for f in frames]
    assert tr.n_ba_rejected >= 1 and tr.n_ba_applied == 0
    assert all(np.isfinite(kf.T_cw).all() for kf in tr.kfs)
    assert np.isfinite(tr.points.p_w[: tr.points.n]).all()
    assert sum(r.state == TrackState.OK for r in res) == len(frames)
    assert tr.counts()["ba_rejected"] == tr.n_ba_rejected


def test_thread_mode_returns_a_keyframe_pose_before_its_insertion_with_the_same_results(seq):
    # BA off on the worker: the results are then independent of thread timing, so calling
    # upkeep() after each track() (the tracker stage) or leaving it to the next track() must give
    # the same poses; what moves is only when the keyframe's map work runs.
    c = _cfg("thread")
    c = dataclasses.replace(c, local_ba=dataclasses.replace(c.local_ba, enabled=False),
                            loop=dataclasses.replace(c.loop, enabled=False))
    short = dataclasses.replace(seq, frames=seq.frames[:40], masks=seq.masks[:40])
    a_tr, a_res, a_traj = _run(short, c)
    tr = OrbTracker(c, seq.intrinsics)
    b_res, due = [], []
    for f, m in zip(short.frames, short.masks):
        n_kfs = len(tr.kfs)
        r = tr.track(f, m)
        b_res.append(r)
        if r.kf_id is not None and len(tr.kfs) == n_kfs:  # decided, not inserted yet
            due.append(r.kf_id)
            tr.upkeep()
            assert len(tr.kfs) == n_kfs + 1 and tr.kfs[-1].kf_id == r.kf_id and tr.kfs[-1].frame_id == r.frame_id
        tr.upkeep()  # nothing left: a second call does nothing
    b_traj = tr.final_trajectory()
    tr.close()
    assert len(due) >= 2 and due == [r.kf_id for r in b_res[1:] if r.kf_id is not None]
    assert [r.kf_id for r in a_res] == [r.kf_id for r in b_res]
    assert all(np.array_equal(p.T_wc, q.T_wc) for p, q in ((r.pose, s.pose) for r, s in zip(a_res, b_res)))
    assert len(a_traj) == len(b_traj) == 40
    assert all(np.array_equal(p.T_wc, q.T_wc) for (_, _, p), (_, _, q) in zip(a_traj, b_traj))


def test_inline_mode_inserts_the_keyframe_in_track(seq):
    tr = OrbTracker(_cfg("inline"), seq.intrinsics)
    try:
        for f, m in zip(seq.frames[:30], seq.masks[:30]):
            n_kfs = len(tr.kfs)
            r = tr.track(f, m)
            assert len(tr.kfs) == n_kfs + (r.kf_id is not None)  # its BA refines the pose returned
    finally:
        tr.close()
