"""The threaded pipeline with fake stages: every frame in offline mode, outputs written as the
run goes, failures that end the run naming the stage, thread ownership, real-time drops."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.core.types import Mask
from rgs_edge.errors import StageError
from rgs_edge.io.trajectory import read_tum_trajectory
from rgs_edge.runtime.build import PipelineParts
from rgs_edge.runtime.supervisor import run_parts
from tests.runtime.fakes import FakeMapper, FakeSource, FakeTracker

FAST = ["profiling.plots=false", "profiling.sample_period_s=0.05", "mapper.enabled=false", "restoration.enabled=false"]
# The hand-off tests count every keyframe the fake tracker makes: the mapper's own selection off.
EVERY_KF = ["mapper.keyframes.min_translation_m=0", "mapper.keyframes.min_rotation_deg=0",
            "mapper.keyframes.max_interval_s=0"]


def cfg_with(*overrides: str):
    return load_config("cpu", [*FAST, *EVERY_KF, *overrides])


def rgs_threads() -> list[str]:
    """The pipeline's threads still alive (threads other test modules left behind, e.g. a
    tracker's daemon local-BA worker that a test never closed, are not this run's)."""
    return [t.name for t in threading.enumerate()
            if t.name.startswith("rgs-") and t.ident not in _BEFORE]


_BEFORE: set[int] = set()


@pytest.fixture(autouse=True)
def _threads_before():
    _BEFORE.clear()
    _BEFORE.update(t.ident for t in threading.enumerate())
    yield


def run_fake(tmp_path, n=30, track_s=0.0, overrides=(), **kw):
    src = FakeSource(n=n, **kw.pop("source_kw", {}))
    tracker_kw = kw.pop("tracker_kw", {})
    trackers = []

    def make(intr):
        trackers.append(FakeTracker(intr, track_s=track_s, **tracker_kw))
        return trackers[-1]

    parts = PipelineParts(src, make, source_spec="fake:test", **kw)
    summary = run_parts(cfg_with(*overrides), parts, tmp_path, progress=False)
    return summary, src, trackers


def test_offline_processes_every_frame_in_order_and_writes_outputs(tmp_path):
    s, src, (trk,) = run_fake(tmp_path, n=40)
    assert s.status == "finished" and s.frames_read == 40 and s.frames_processed == 40
    assert s.frames_dropped == 0 and trk.seen == list(range(40))
    ts, poses = read_tum_trajectory(tmp_path / "trajectory.txt")
    assert len(ts) == 40
    np.testing.assert_allclose([p.t_xyz[0] for p in poses], np.arange(40) * 0.01)
    kts, _ = read_tum_trajectory(tmp_path / "keyframes.txt")
    assert len(kts) == s.keyframes == 8  # frames 0, 5, ..., 35
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == "finished" and info["counts"]["frames_processed"] == 40
    assert info["counts"]["frames_tracked"] == 39 and info["counts"]["frames_initializing"] == 1
    assert info["config"]["runtime"]["mode"] == "offline"
    assert {"numpy", "cv2", "onnxruntime", "torch", "python"} <= set(info["versions"])
    rings = json.loads((tmp_path / "report.json").read_text())["rings"]
    assert rings and all(r["dropped"] == 0 and r["policy"] == "block" for r in rings)
    assert src.opened and src.closed and rgs_threads() == []


def test_stages_own_their_objects_in_their_threads(tmp_path):
    mapper = FakeMapper()
    _, src, (trk,) = run_fake(tmp_path, n=20, mapper=mapper)
    assert src.read_threads == {"rgs-source"}
    assert trk.threads == {"rgs-tracker"}
    assert mapper.threads == {"rgs-mapper"}


def test_final_trajectory_replaces_online_one(tmp_path):
    s, _, _ = run_fake(tmp_path, n=12, tracker_kw={"final": True})
    ts_final, final = read_tum_trajectory(tmp_path / "trajectory.txt")
    _, online = read_tum_trajectory(tmp_path / "trajectory_online.txt")
    assert len(final) == len(online) == 12
    np.testing.assert_allclose([p.t_xyz[0] for p in final], np.arange(12) * 0.01 + 2.0)  # refined
    np.testing.assert_allclose([p.t_xyz[0] for p in online], np.arange(12) * 0.01)
    _, kfs = read_tum_trajectory(tmp_path / "keyframes.txt")
    np.testing.assert_allclose([p.t_xyz[0] for p in kfs], [1.0, 1.05, 1.10])  # keyframe_poses()


def test_max_frames_stops_the_source(tmp_path):
    src = FakeSource(n=50)
    parts = PipelineParts(src, lambda intr: FakeTracker(intr))
    s = run_parts(cfg_with(), parts, tmp_path, max_frames=7, progress=False)
    assert s.status == "finished" and s.frames_read == 7 and s.frames_processed == 7


@pytest.mark.parametrize("stage", ["tracker", "source"])
def test_failing_stage_ends_run_naming_stage_and_writes_reports(tmp_path, stage):
    kw = {"source_kw" if stage == "source" else "tracker_kw": {"fail_at": 9}}
    with pytest.raises(StageError) as ei:
        run_fake(tmp_path, n=40, **kw)
    err = ei.value
    # a tracker failure names the frame; a failed read has no frame yet (its error names it)
    where = " at frame 9" if stage == "tracker" else ""
    assert err.stage == stage and err.frame_id == (9 if stage == "tracker" else None)
    assert str(err).startswith(f"stage '{stage}' failed{where}: ") and "frame 9" in str(err)
    assert "\n" not in str(err)
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == "failed" and f"stage '{stage}'" in info["error"]["message"]
    assert info["error"]["stage"] == stage and "Traceback" in info["error"]["traceback"]
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["run"]["status"] == "failed"
    json.loads((tmp_path / "trace.json").read_text())
    assert rgs_threads() == []


def test_failing_mapper_ends_run(tmp_path):
    with pytest.raises(StageError, match="stage 'mapper'"):
        run_fake(tmp_path, n=40, mapper=FakeMapper(fail_on_insert=1))
    assert rgs_threads() == []


def test_offline_mapper_gets_every_keyframe_in_order_and_is_interrupted(tmp_path):
    mapper = FakeMapper(insert_s=0.005, refine_s=0.05)
    s, _, _ = run_fake(tmp_path, n=30, mapper=mapper)
    assert mapper.inserted == list(range(6)) == list(range(s.keyframes))
    assert mapper.interrupts == 6  # one per keyframe offered
    assert mapper.saved == tmp_path / "map.ply"
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["counts"]["keyframes_mapped"] == 6 and info["counts"]["keyframes_offered"] == 6


def test_mapper_takes_keyframes_only_when_it_accepts_them(tmp_path):
    mapper = FakeMapper(min_refines=3, refine_s=0.002)
    s, _, _ = run_fake(tmp_path, n=30, mapper=mapper)
    assert mapper.inserted == list(range(s.keyframes))  # offline: every keyframe, in order
    assert all(n >= 3 for n in mapper.inserted_after_refines[1:])


def test_realtime_busy_mapper_keyframe_queue_is_capped_and_drops_counted(tmp_path):
    # a mapper that needs many slices per keyframe; every tracked frame is a keyframe
    mapper = FakeMapper(min_refines=20, refine_s=0.005)
    s, _, _ = run_fake(tmp_path, n=40, mapper=mapper, tracker_kw={"kf_every": 1}, track_s=0.002,
                       source_kw={"fps": 100.0}, overrides=("runtime.mode=realtime",
                                  "runtime.keyframe_queue_capacity=2"))
    info = json.loads((tmp_path / "run.json").read_text())
    rep = json.loads((tmp_path / "report.json").read_text())
    kf_ring = next(r for r in rep["rings"] if r["name"] == "keyframes")
    assert kf_ring["policy"] == "drop_oldest" and kf_ring["max_occupancy"] <= 2
    assert kf_ring["dropped"] > 0 and info["counts"]["drops_by_ring"]["keyframes"] == kf_ring["dropped"]
    assert info["counts"]["keyframes_offered"] == s.keyframes
    # every keyframe was mapped, dropped, or still queued when the run ended
    assert len(mapper.inserted) + kf_ring["dropped"] + kf_ring["discarded_on_abort"] + \
        kf_ring["occupancy"] == s.keyframes
    assert mapper.inserted == sorted(mapper.inserted)


class MaskEveryOther:
    """External-masks stand-in: a mask for even frames, none for odd ones."""

    def __init__(self):
        self.threads = set()
        self.counts = {}

    def get(self, frame):
        self.threads.add(threading.current_thread().name)
        if frame.frame_id % 2:
            return None
        dyn = np.zeros(frame.depth_m.shape, bool)
        dyn[:10, :10] = True
        return Mask(frame.frame_id, dyn, source="external")


def test_perception_stage_passes_masks_and_saves_them(tmp_path):
    from rgs_edge.io.masks import read_mask_png

    masks = MaskEveryOther()
    src = FakeSource(n=6)
    seen = []

    class Tracker(FakeTracker):
        def track(self, frame, mask):
            seen.append(None if mask is None else int(mask.dynamic.sum()))
            return super().track(frame, mask)

    parts = PipelineParts(src, lambda intr: Tracker(intr), masks=masks)
    run_parts(load_config("cpu", FAST), parts, tmp_path, progress=False, save_masks=True)
    assert seen == [100, None, 100, None, 100, None] and masks.threads == {"rgs-perception"}
    files = sorted((tmp_path / "masks").glob("*.png"))
    assert [f.stem for f in files] == src.frame_names
    assert read_mask_png(files[0]).sum() == 100 and read_mask_png(files[1]).sum() == 0


def test_stop_event_stops_gracefully_with_outputs_complete(tmp_path):
    stop = threading.Event()
    src = FakeSource(n=10_000)

    class Tracker(FakeTracker):
        def track(self, frame, mask):
            if frame.frame_id == 15:
                stop.set()
            return super().track(frame, mask)

    parts = PipelineParts(src, lambda intr: Tracker(intr, track_s=0.002))
    s = run_parts(cfg_with(), parts, tmp_path, progress=False, stop=stop)
    assert s.status == "stopped" and s.stop_reason == "stop requested"
    assert 15 < s.frames_processed < 10_000 and s.frames_processed == s.frames_read  # drained
    ts, _ = read_tum_trajectory(tmp_path / "trajectory.txt")
    assert len(ts) == s.frames_processed
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "stopped"
    assert rgs_threads() == []


def test_realtime_slow_stage_drops_stale_frames_and_bounds_latency(tmp_path):
    # 50 fps sequence, a 45 ms tracker: about every other frame must be dropped.
    period_ms, track_ms = 20.0, 45.0
    s, _, (trk,) = run_fake(tmp_path, n=60, track_s=track_ms / 1e3, source_kw={"fps": 1e3 / period_ms},
                            overrides=("runtime.mode=realtime",))
    rep = json.loads((tmp_path / "report.json").read_text())
    assert s.frames_dropped > 0 and s.frames_dropped + s.frames_processed == s.frames_read
    assert sum(rep["drops"].values()) == s.frames_dropped
    assert trk.seen == sorted(trk.seen)  # frames are skipped, never reordered
    e2e_p99 = rep["latency_ms"]["end_to_end"]["p99"]
    tracker_p99 = rep["latency_ms"]["stages"]["tracker"]["run"]["p99"]
    assert e2e_p99 <= 3 * period_ms + tracker_p99, (e2e_p99, tracker_p99)
    assert all(r["policy"] == "drop_oldest" for r in rep["rings"] if r["name"].startswith("source"))


class StalledMapper(FakeMapper):
    """Refuses keyframes after the first and never does any refinement work (a livelock)."""

    def accepts_keyframes(self) -> bool:
        return not self.inserted

    def refine(self, budget_s: float):
        from rgs_edge.core.types import MapStats

        self.refines += 1
        return MapStats(0, 0, 0.0, float("nan"), True)


def test_stalled_mapper_does_not_hang_the_run(tmp_path):
    mapper = StalledMapper()
    s, _, _ = run_fake(tmp_path, n=12, mapper=mapper, overrides=("runtime.mapper_stall_s=0.2",))
    info = json.loads((tmp_path / "run.json").read_text())
    assert s.status == "finished" and mapper.inserted == list(range(s.keyframes))
    assert info["counts"]["keyframes_forced"] == s.keyframes - 1
    assert mapper.refines < 1000  # backed off while stalled, never spun


def test_run_json_is_rewritten_during_the_run(tmp_path):
    seen = []

    class Tracker(FakeTracker):
        def track(self, frame, mask):
            if frame.frame_id == 40:
                seen.append(json.loads((tmp_path / "run.json").read_text()))
            return super().track(frame, mask)

    parts = PipelineParts(FakeSource(n=60), lambda intr: Tracker(intr, track_s=0.004))
    run_parts(cfg_with("runtime.run_json_period_s=0.02"), parts, tmp_path, progress=False)
    (mid,) = seen
    assert mid["status"] == "running" and 0 < mid["counts"]["frames_processed"] <= 40
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "finished"


def test_drain_timeout_discards_queued_frames_but_keeps_outputs_consistent(tmp_path):
    stop = threading.Event()

    class Tracker(FakeTracker):
        def track(self, frame, mask):
            stop.set()  # stop at once; the ring is full of frames that would take 16 x 50 ms
            return super().track(frame, mask)

    parts = PipelineParts(FakeSource(n=200), lambda intr: Tracker(intr, track_s=0.05))
    s = run_parts(cfg_with("runtime.ring_capacity=16", "runtime.stop_drain_s=0.2"), parts, tmp_path,
                  progress=False, stop=stop)
    rep = json.loads((tmp_path / "report.json").read_text())
    ring = next(r for r in rep["rings"] if r["name"] == "source>tracker")
    assert s.status == "stopped" and ring["discarded_on_abort"] > 0
    assert s.frames_processed + ring["discarded_on_abort"] <= s.frames_read
    assert len(read_tum_trajectory(tmp_path / "trajectory.txt")[0]) == s.frames_processed
    assert rgs_threads() == []


class LiveSource(FakeSource):
    """Frames stamped by the 'device' 30 ms before they are delivered; never paced."""

    def read(self, timeout_s=None):
        fr = super().read(timeout_s)
        import dataclasses

        return dataclasses.replace(fr, t_host_ns=fr.t_host_ns - 30_000_000)


def test_live_source_latency_counts_from_the_device_stamp(tmp_path):
    src = LiveSource(n=20, fps=1.0)  # 1 Hz sensor timestamps: pacing would take 20 s
    parts = PipelineParts(src, lambda intr: FakeTracker(intr), live=True)
    s = run_parts(cfg_with("runtime.mode=realtime"), parts, tmp_path, progress=False)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["latency_ms"]["end_to_end"]["min"] >= 30.0  # includes the 30 ms before delivery
    assert s.frames_read == 20 and rep["frames"]["frames_late"] == 0


def test_max_frame_age_drops_stale_frames_at_the_stage(tmp_path):
    # a 30 ms tracker behind a 4-deep ring: frames wait ~90 ms; older than 40 ms -> dropped
    s, _, (trk,) = run_fake(tmp_path, n=40, track_s=0.03, source_kw={"fps": 100.0},
                            overrides=("runtime.mode=realtime", "runtime.realtime_ring_capacity=4",
                                       "runtime.max_frame_age_ms=40"))
    rep = json.loads((tmp_path / "report.json").read_text())
    stale = rep["drops"].get("tracker:stale", 0)
    assert stale > 0 and s.frames_processed == len(trk.seen)
    assert s.frames_dropped == sum(rep["drops"].values())
    assert s.frames_processed + s.frames_dropped == s.frames_read


def test_stale_frames_are_never_dropped_two_in_a_row(tmp_path):
    # a 30 ms tracker fed every 10 ms: all but the newest queued frame are stale, so the tracker alternates between
    # dropping one and tracking the next (max_stale_in_row 1); with 3, runs of 3 drops
    def stale_runs(tmp, limit):
        s, _, (trk,) = run_fake(tmp, n=40, track_s=0.03, source_kw={"fps": 100.0},
                                overrides=("runtime.mode=realtime", "runtime.realtime_ring_capacity=8",
                                           "runtime.max_frame_age_ms=15", f"runtime.max_stale_in_row={limit}"))
        recs = [json.loads(line) for line in (tmp / "timings.jsonl").read_text().splitlines()]
        stale = {r["f"] for r in recs if r["k"] == "drop" and r["ring"] == "tracker:stale"}
        taken = sorted(stale | set(trk.seen))  # what the tracker dequeued, in order
        runs, run = [], 0
        for f in taken:
            run = run + 1 if f in stale else 0
            runs.append(run)
        return max(runs), len(stale)

    longest, n_stale = stale_runs(tmp_path / "one", 1)
    assert n_stale > 0 and longest == 1
    longest, n_stale = stale_runs(tmp_path / "three", 3)
    assert longest == 3


def test_supervisor_failure_stops_every_stage(tmp_path, monkeypatch):
    from rgs_edge.profiling import probes

    def broken(self):
        raise RuntimeError("probe broke")

    monkeypatch.setattr(probes.SystemProbe, "sample", broken)
    parts = PipelineParts(FakeSource(n=100_000), lambda intr: FakeTracker(intr, track_s=0.001))
    with pytest.raises(RuntimeError, match="probe broke"):
        run_parts(cfg_with(), parts, tmp_path, progress=False)
    assert rgs_threads() == []
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "stopped"


def test_stage_timings_carry_thread_cpu_and_named_parts(tmp_path):
    import time

    from rgs_edge.core.spans import span
    from rgs_edge.profiling.recorder import read_records

    class PartedTracker(FakeTracker):
        def track(self, frame, mask):
            with span("tracker.busy"):
                sum(i * i for i in range(20_000))  # CPU, not sleep: shows in thread CPU time
            with span("tracker.idle"):
                time.sleep(0.002)
            return super().track(frame, mask)

    src = FakeSource(n=12)
    parts = PipelineParts(src, lambda intr: PartedTracker(intr), source_spec="fake:test")
    run_parts(cfg_with(), parts, tmp_path, progress=False)
    recs = list(read_records(tmp_path / "timings.jsonl"))
    trk = [r for r in recs if r["k"] == "stage" and r["s"] == "tracker"]
    busy = [r for r in recs if r["k"] == "span" and r["s"] == "tracker.busy"]
    idle = [r for r in recs if r["k"] == "span" and r["s"] == "tracker.idle"]
    assert len(trk) == len(busy) == len(idle) == 12
    assert all(r["c"] > 0 for r in trk) and all(r["c"] > 0 for r in busy)
    assert sum(r["c"] for r in idle) < sum(r["e"] - r["b"] for r in idle)  # sleeping costs no CPU
    by_f = {r["f"]: r for r in trk}
    assert all(by_f[r["f"]]["b"] <= r["b"] <= r["e"] <= by_f[r["f"]]["e"] for r in busy)
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["latency_ms"]["stages"]["tracker"]["cpu"]["count"] == 12
    assert rep["latency_ms"]["spans"]["tracker.busy"]["items"] == 12
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert any(e.get("name") == "tracker.busy" for e in trace["traceEvents"])
    assert "thread CPU per item" in (tmp_path / "report.md").read_text()


class SourceWithoutCounts:
    """A frame stream that never says what it skipped: not a Source."""

    intrinsics = name = frame_names = None

    def open(self): ...

    def read(self, timeout_s=None): ...

    def close(self): ...


def test_parts_lacking_a_protocol_method_are_refused_when_made():
    with pytest.raises(TypeError, match=r"PipelineParts.source: SourceWithoutCounts .*missing counts"):
        PipelineParts(SourceWithoutCounts(), lambda intr: FakeTracker(intr))

    class Bare:
        def accepts_keyframes(self): ...

    with pytest.raises(TypeError, match=r"PipelineParts.mapper: Bare does not implement Mapper "
                                        r"\(missing finish, insert_keyframe, interrupt, refine, save, warmup\)"):
        PipelineParts(FakeSource(n=1), lambda intr: FakeTracker(intr), mapper=Bare())


def test_a_part_replaced_after_it_was_made_is_checked_when_the_run_starts(tmp_path):
    parts = PipelineParts(FakeSource(n=5), lambda intr: FakeTracker(intr), mapper=FakeMapper())
    parts.detector = object()
    with pytest.raises(TypeError, match=r"PipelineParts.detector: object .*missing close, counts, detect, warmup"):
        run_parts(cfg_with(), parts, tmp_path, progress=False)
    assert rgs_threads() == []


def test_a_tracker_lacking_a_protocol_method_fails_the_tracker_stage(tmp_path):
    class NoClose:
        def __init__(self, intr):
            self.inner = FakeTracker(intr)

        def track(self, frame, mask):
            return self.inner.track(frame, mask)

        def upkeep(self): ...

        def reset(self): ...

        def final_trajectory(self): ...

        def keyframe_poses(self): ...

        def counts(self): ...

    with pytest.raises(StageError, match="tracker.*NoClose does not implement Tracker \\(missing close\\)") as ei:
        run_parts(cfg_with(), PipelineParts(FakeSource(n=5), NoClose), tmp_path, progress=False)
    assert ei.value.stage == "tracker" and rgs_threads() == []


def test_the_tracker_stage_reports_into_the_pose_feedback_and_its_observers(tmp_path):
    from rgs_edge.perception.pose_feedback import PoseFeedback

    fb, seen = PoseFeedback(), []
    _, _, (trk,) = run_fake(tmp_path, n=12, pose_feedback=fb, track_observers=[lambda r: seen.append(r.frame_id)])
    got = fb.poses_for_mask(up_to=11, wait_s=0.0)
    assert not got.timed_out and sorted(got.poses) == list(range(12))
    np.testing.assert_allclose(got.poses[11][0, 3], 0.11)  # the tracker's own poses
    assert got.keyframe_requested  # FakeTracker asks for a keyframe every 5th frame
    assert seen == trk.seen == list(range(12))
    assert trk.upkeeps == trk.seen  # the map upkeep after each frame's result went on
    assert trk.closed  # the Tracker protocol's close, at the stage's end
