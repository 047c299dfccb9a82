from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import pytest

from rgs_edge.core.types import Frame, Intrinsics, Mask, Pose
from rgs_edge.errors import ModelError
from rgs_edge.perception.cadence import MaskScheduler, detection_due
from rgs_edge.perception.config import (
    DetectConfig, MotionConfig, PerceptionConfig, PropagateConfig, ScheduleConfig, TrimConfig)
from rgs_edge.perception.pose_feedback import predict_T_wc
from rgs_edge.perception.masks import blobs_as_detections, dilate, mask_iou
from tests.perception.scene import H, K, W, WALL, Patch, pose, render

INTR = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], W, H)
PERSON = Patch(1.5, -0.5, -0.1, -0.3, 0.4, (255, 0, 0))


class OracleDetector:
    """Test double for a model: returns the rendered truth of patch 1 (the 'person')."""

    def __init__(self, truth: dict[int, np.ndarray], fail_on: set[int] = frozenset(), delay_s: float = 0.0):
        self.truth = truth
        self.fail_on = fail_on
        self.delay_s = delay_s
        self.calls: list[int] = []

    def warmup(self) -> None:
        pass

    def detect(self, frame: Frame) -> Mask:
        self.calls.append(frame.frame_id)
        if self.delay_s:
            time.sleep(self.delay_s)
        if frame.frame_id in self.fail_on:
            raise ModelError(f"model 'oracle': output 'y' has 12 non-finite values (frame {frame.frame_id})")
        return Mask(frame.frame_id, self.truth[frame.frame_id], (), "detector")


def _sequence(n: int, cur_patches=lambda i: [WALL, PERSON]):
    frames, truth, poses = [], {}, {}
    for i in range(n):
        T = pose(tx=0.02 * i, rot=(0, 0.004 * i, 0))
        rgb, depth, ids = render(T, cur_patches(i))
        frames.append(Frame(i, i / 30, 0, rgb, depth, INTR))
        truth[i] = ids == 1
        poses[i] = T
    return frames, truth, poses


def _run(sched, frames, poses):
    out = []
    for f in frames:
        out.append(sched.mask_for(f))
        sched.feedback.note_tracked(f.frame_id, Pose(poses[f.frame_id]), False)  # as the tracker would, after
    return out


def test_every_n_detects_and_propagates_between():
    frames, truth, poses = _sequence(10)
    det = OracleDetector(truth)
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=5, pose_lag_frames=0),
                                           propagate=PropagateConfig(grow_px_per_frame=0.0)), det)
    masks = _run(sched, frames, poses)
    assert det.calls == [0, 5]
    assert [m.source for m in masks] == ["detector"] + ["propagated"] * 4 + ["detector"] + ["propagated"] * 4
    for m in masks:
        assert mask_iou(m.dynamic, truth[m.frame_id]) > 0.85, m.frame_id
    # Propagation beats reusing the stale mask.
    stale = mask_iou(truth[0], truth[4])
    assert mask_iou(masks[4].dynamic, truth[4]) > stale
    assert sched.counts["detector"] == 2 and sched.counts["propagated"] == 8


def test_keyframe_cadence_follows_tracker_requests():
    frames, truth, poses = _sequence(8)
    det = OracleDetector(truth)
    sched = MaskScheduler(PerceptionConfig(cadence="keyframe", schedule=ScheduleConfig(max_mask_age_frames=100)), det)
    for f in frames:
        sched.mask_for(f)
        sched.feedback.note_tracked(f.frame_id, Pose(poses[f.frame_id]), want_keyframe=f.frame_id == 3)
    assert det.calls == [0, 4]  # the frame after the tracker asked for a keyframe


def test_model_error_fallback_logged_once(caplog):
    frames, truth, poses = _sequence(12)
    det = OracleDetector(truth, fail_on={5, 6})
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=5), on_model_error="fallback"), det)
    with caplog.at_level(logging.ERROR, logger="rgs_edge.perception.cadence"):
        masks = _run(sched, frames, poses)
    assert sched.counts["model_errors"] == 2
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "non-finite" in errors[0].getMessage() and "frame 5" in errors[0].getMessage()
    assert masks[5].source == masks[6].source == "propagated"
    # Grown by its age (6 px on this small image): conservative, covers the person.
    assert (masks[6].dynamic & truth[6]).sum() > 0.95 * truth[6].sum()
    # The detector is retried on the next frames (it is still due), the run goes on.
    assert det.calls[:4] == [0, 5, 6, 7] and masks[7].source == "detector"


def test_model_error_stop_raises():
    frames, truth, poses = _sequence(3)
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=1), on_model_error="stop"),
                          OracleDetector(truth, fail_on={1}))
    sched.mask_for(frames[0])
    with pytest.raises(ModelError, match="non-finite"):
        sched.mask_for(frames[1])


def test_async_never_blocks_on_detector():
    frames, truth, poses = _sequence(6)
    det = OracleDetector(truth, delay_s=0.05)
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=2, detect_async=True)), det)
    masks = _run(sched, frames, poses)
    assert len(masks) == 6 and all(m.dynamic.shape == (H, W) for m in masks)
    assert masks[0].source == "none"  # the first detection was not finished yet: nothing to carry
    time.sleep(0.2)
    m = sched.mask_for(Frame(6, 0.2, 0, frames[5].rgb, frames[5].depth_m, INTR))
    assert m.dynamic.any()
    sched.close()
    assert det.calls[0] == 0


def test_motion_or_class_adds_pushed_box():
    box = lambda i: Patch(2.0, 0.2 + 0.06 * i, 0.6 + 0.06 * i, -0.1, 0.3, (0, 255, 0))
    frames, truth, poses = _sequence(10, lambda i: [WALL, PERSON, box(i)])
    ids_box = {i: render(poses[i], [WALL, PERSON, box(i)])[2] == 2 for i in range(10)}
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=5), combine="class_or_motion",
                                           motion=MotionConfig(min_region_px=30, downscale=1)),
                          OracleDetector(truth))
    masks = _run(sched, frames, poses)
    last = masks[-1].dynamic
    assert (last & ids_box[9]).sum() > 0.3 * ids_box[9].sum()  # box found (moved part) without a class
    assert (last & truth[9]).sum() > 0.85 * truth[9].sum()  # person still masked
    only_motion = MaskScheduler(PerceptionConfig(combine="motion", motion=MotionConfig(min_region_px=30)), None)
    mm = _run(only_motion, frames, poses)
    assert not (mm[-1].dynamic & truth[9]).any()  # the person stood still: spared


def test_detection_due_and_pose_prediction():
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=3))
    assert detection_due(0, None, cfg, False)
    assert not detection_due(2, 0, cfg, False) and detection_due(3, 0, cfg, False)
    kcfg = PerceptionConfig(cadence="keyframe", schedule=ScheduleConfig(max_mask_age_frames=10))
    assert detection_due(4, 3, kcfg, True) and not detection_due(4, 3, kcfg, False)
    assert detection_due(13, 3, kcfg, False)
    poses = {0: pose(tx=0.0), 1: pose(tx=0.1)}
    np.testing.assert_allclose(predict_T_wc(poses, 3)[:3, 3], [0.3, 0, 0], atol=1e-12)
    assert predict_T_wc({}, 3) is None


class ForgetfulDetector(OracleDetector):
    """Misses the person entirely on the given frames (a segmenter's bad frame)."""

    def __init__(self, truth, miss_on: set[int]):
        super().__init__(truth)
        self.miss_on = miss_on

    def detect(self, frame: Frame) -> Mask:
        m = super().detect(frame)
        if frame.frame_id in self.miss_on:
            return Mask(frame.frame_id, np.zeros_like(m.dynamic), (), "detector")
        return m


def test_detect_memory_keeps_a_person_the_detector_missed_for_one_period_only():
    frames, truth, poses = _sequence(16)
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=5), propagate=PropagateConfig(grow_px_per_frame=0.0),
                           detect=DetectConfig(memory=False))
    plain = _run(MaskScheduler(cfg, ForgetfulDetector(truth, {5})), frames, poses)
    mem_det = ForgetfulDetector(truth, {5})
    mem = _run(MaskScheduler(dataclasses.replace(cfg, detect=DetectConfig(memory=True)), mem_det), frames, poses)
    assert mem_det.calls == [0, 5, 10, 15]
    assert not plain[5].dynamic.any() and not plain[9].dynamic.any()  # lost until the next detection
    for i in (5, 7, 9):  # frame 0's detection carried over the missed one
        assert (mem[i].dynamic & truth[i]).sum() > 0.9 * truth[i].sum(), i
        assert mem[i].source in ("detector", "propagated")
    # Not chained: frame 10 joins its detection with the raw (empty) detection of frame 5 only.
    assert mask_iou(mem[10].dynamic, truth[10]) > 0.85
    gone = ForgetfulDetector(truth, {5, 10})
    mem2 = _run(MaskScheduler(dataclasses.replace(cfg, detect=DetectConfig(memory=True)), gone), frames, poses)
    assert mem2[9].dynamic.any() and not mem2[10].dynamic.any() and not mem2[14].dynamic.any()
    # A detection with nothing before it is unchanged.
    assert np.array_equal(mem[0].dynamic, plain[0].dynamic)


class ScoringDetector(ForgetfulDetector):
    """ForgetfulDetector whose masks carry one Detection per blob, scored `score`."""

    def __init__(self, truth, miss_on: set[int], score: float):
        super().__init__(truth, miss_on)
        self.score = score

    def detect(self, frame: Frame) -> Mask:
        m = super().detect(frame)
        dets = blobs_as_detections(m.dynamic, np.full(m.dynamic.shape, self.score, np.float32), "person")
        return Mask(m.frame_id, m.dynamic, dets, m.source)


def test_memory_max_s_keeps_a_lost_person_while_they_stand_out_for_max_s_only():
    frames, truth, poses = _sequence(21)
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=5), propagate=PropagateConfig(grow_px_per_frame=0.0),
                           detect=DetectConfig(memory=True, memory_max_s=1.0))
    lost = {5, 10, 15, 20}  # seen on frame 0 only, standing in front of the wall all along
    kept = _run(MaskScheduler(cfg, ScoringDetector(truth, lost, 0.9)), frames, poses)
    one_period = _run(MaskScheduler(dataclasses.replace(cfg, detect=DetectConfig(memory=True)),
                                    ScoringDetector(truth, lost, 0.9)), frames, poses)
    unsure = _run(MaskScheduler(cfg, ScoringDetector(truth, lost, 0.6)), frames, poses)  # below memory_min_score
    assert not one_period[10].dynamic.any() and not one_period[14].dynamic.any()
    assert unsure[9].dynamic.any() and not unsure[10].dynamic.any()
    for i in (10, 12, 15, 19, 20):  # chained from detection to detection, carried between them
        assert (kept[i].dynamic & truth[i]).sum() > 0.8 * truth[i].sum(), i
        assert mask_iou(kept[i].dynamic, truth[i]) > 0.6, i
    # ... for memory_max_s since it was last detected (frame 0, t = 0): at 0.25 s it is gone by
    # the detection of frame 10 (t = 0.33 s)
    short = dataclasses.replace(cfg, detect=DetectConfig(memory=True, memory_max_s=0.25))
    brief = _run(MaskScheduler(short, ScoringDetector(truth, lost, 0.9)), frames, poses)
    assert brief[9].dynamic.any() and not brief[10].dynamic.any()


def test_memory_max_s_keeps_nothing_flush_with_its_surroundings():
    """A detection of a patch of the wall itself (a false positive, or where a person stood)
    lasts one period, as without memory_max_s."""
    frames, truth, poses = _sequence(16)
    wall_patch = {i: np.zeros_like(t) for i, t in truth.items()}
    for t in wall_patch.values():
        t[5:35, 5:35] = True  # top left: the wall, away from the person
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=5), propagate=PropagateConfig(grow_px_per_frame=0.0),
                           detect=DetectConfig(memory=True, memory_max_s=1.0), trim=TrimConfig(behind_m=0.0))
    sched = MaskScheduler(cfg, ScoringDetector(wall_patch, {5, 10, 15}, 0.9))
    out = _run(sched, frames, poses)
    assert out[5].dynamic.any() and not out[10].dynamic.any() and not out[14].dynamic.any()
    assert sched.counts["kept_regions"] == 0


def test_pose_lag_makes_masks_independent_of_tracker_timing():
    import queue
    import random
    import threading

    frames, truth, poses = _sequence(14)
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=4, pose_lag_frames=2, pose_wait_s=5.0),
                           detect=DetectConfig(memory=False))

    def pipelined(delays: list[float]) -> list[np.ndarray]:
        """Perception in this thread, a 'tracker' thread noting poses late (as in the pipeline)."""
        sched = MaskScheduler(cfg, OracleDetector(truth))
        q: queue.Queue = queue.Queue()

        def tracker():
            for i in range(len(frames)):
                fid = q.get()
                time.sleep(delays[i])
                sched.feedback.note_tracked(fid, Pose(poses[fid]), False)

        th = threading.Thread(target=tracker)
        th.start()
        out = []
        for f in frames:
            out.append(sched.mask_for(f).dynamic)
            q.put(f.frame_id)
        th.join()
        assert sched.counts["pose_wait_timeouts"] == 0
        return out

    rng = random.Random(3)
    a = pipelined([0.0] * len(frames))
    b = pipelined([rng.uniform(0, 0.02) for _ in frames])
    for i, (x, y) in enumerate(zip(a, b)):
        assert np.array_equal(x, y), i
    # ...and the masks are still good: propagated with the poses up to frame i - 2.
    assert all(mask_iou(m, truth[i]) > 0.7 for i, m in enumerate(a))


def test_pose_wait_is_bounded_when_the_tracker_never_reports():
    frames, truth, poses = _sequence(4)
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=1, pose_lag_frames=1, pose_wait_s=0.05)),
                          OracleDetector(truth))
    sched.mask_for(frames[0])
    m = sched.mask_for(frames[1])  # frame 0 never reported: waits 50 ms, then goes on
    assert m.dynamic.any() and sched.counts["pose_wait_timeouts"] == 1


def test_motion_from_a_wrong_pose_is_rejected_not_masked():
    """Poses reported 30 cm off in depth make the wall 'move' in the motion check: those regions
    are rejected (counted), the class mask is kept, and the static world is not masked."""
    frames, truth, poses = _sequence(8)
    wrong = {i: pose(tx=0.02 * i, tz=(0.3 if i >= 4 else 0.0), rot=(0, 0.004 * i, 0)) for i in range(8)}
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=5, pose_lag_frames=0), combine="class_or_motion",
                           motion=MotionConfig(min_region_px=30, downscale=1))
    no_guard = dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, max_fraction=1.0))
    unguarded = _run(MaskScheduler(no_guard, OracleDetector(truth)),
                     frames, wrong)
    extra = (unguarded[-1].dynamic & ~truth[7]).mean()
    assert extra > cfg.motion.max_fraction, extra  # the wall taken for a moving object
    sched = MaskScheduler(cfg, OracleDetector(truth))
    masks = _run(sched, frames, wrong)
    assert sched.counts["motion_rejected"] >= 1
    for i, m in enumerate(masks):
        assert (m.dynamic & truth[i]).sum() > 0.85 * truth[i].sum(), i  # the person still masked
        # never more of the wall than the guard allows (+ the propagation's own error)
        assert (m.dynamic & ~truth[i]).mean() < cfg.motion.max_fraction + 0.05, i


def test_motion_flagging_most_of_what_people_leave_is_rejected():
    """People fill three quarters of the view: a pose error flags the little wall left, under
    max_fraction of the image but most of what the tracker has. max_free_fraction rejects it."""
    crowd = Patch(1.2, -5.0, 0.45, -5.0, 5.0, (255, 0, 0))
    frames, truth, _ = _sequence(8, lambda i: [WALL, crowd])
    assert 0.6 < truth[7].mean() < 0.85
    wrong = {i: pose(tx=0.02 * i, tz=(0.3 if i >= 4 else 0.0), rot=(0, 0.004 * i, 0)) for i in range(8)}
    # Detected on every frame: the class masks are right, only the motion check errs.
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=1, pose_lag_frames=0), combine="class_or_motion",
                           motion=MotionConfig(min_region_px=30, downscale=1))
    free = lambda m, i: (m.dynamic & ~truth[i]).sum() / (~truth[i]).sum()
    old_guard = MaskScheduler(cfg, OracleDetector(truth))
    unguarded = _run(old_guard, frames, wrong)
    assert old_guard.counts["motion_rejected"] == 0 and free(unguarded[-1], 7) > 0.5
    new = dataclasses.replace(cfg, motion=dataclasses.replace(cfg.motion, max_free_fraction=0.5))
    sched = MaskScheduler(new, OracleDetector(truth))
    masks = _run(sched, frames, wrong)
    assert sched.counts["motion_rejected"] >= 1
    assert all(free(m, i) < 0.5 for i, m in enumerate(masks))
    assert all((m.dynamic & truth[i]).sum() > 0.85 * truth[i].sum() for i, m in enumerate(masks))


def test_a_stopped_tracker_ends_the_wait_for_poses():
    """Offline, a mask waits for the tracker's pose of frame i - lag; when the tracker stage ends
    (finished or failed) no pose will come, and the wait must end then, not at pose_wait_s."""
    import threading

    frames, truth, _ = _sequence(6)
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=5, pose_lag_frames=2, pose_wait_s=600.0)),
                          OracleDetector(truth))
    got = []
    t = threading.Thread(target=lambda: got.append(sched.mask_for(frames[5])), daemon=True)
    t.start()
    t.join(0.3)
    assert t.is_alive() and not got  # waiting for frame 3's pose
    sched.feedback.tracker_stopped()
    t.join(30)
    assert not t.is_alive() and got[0].frame_id == 5
    assert sched.counts["pose_wait_timeouts"] == 0
    assert sched.mask_for(frames[4]).frame_id == 4  # and later frames do not wait either
    sched.close()


def test_onnxruntime_run_error_takes_the_model_error_path(monkeypatch):
    """onnxruntime's EPFail/DeviceReset derive from Exception, not RuntimeError: a run failing
    with one must still reach perception.on_model_error instead of ending the stage."""
    from rgs_edge.perception.config import SessionConfig
    from rgs_edge.perception.selfie import SelfieSegmenter
    from tests.perception.fake_ort import CPU, FakeOrt, err

    FakeOrt(run_fail={CPU: err("DeviceReset")}, available=[CPU]).install(monkeypatch)
    frames, truth, poses = _sequence(6)
    cfg = PerceptionConfig(detector="selfie", schedule=ScheduleConfig(every_n=1), on_model_error="fallback",
                           session=SessionConfig(providers="cpu"))
    sched = MaskScheduler(cfg, SelfieSegmenter(cfg))
    masks = _run(sched, frames, poses)
    assert len(masks) == 6 and sched.counts["model_errors"] == 6
    stop = dataclasses.replace(cfg, on_model_error="stop")
    with pytest.raises(ModelError, match="DeviceReset"):
        MaskScheduler(stop, SelfieSegmenter(stop)).mask_for(frames[0])


def test_memory_max_overlap_drops_the_carried_copy_of_a_person_found_again():
    frames, truth, poses = _sequence(8)
    # untrimmed: the sloppy detection's wall pixels must stay what the detector gave
    base = PerceptionConfig(schedule=ScheduleConfig(every_n=2), propagate=PropagateConfig(grow_px_per_frame=0.0),
                            trim=TrimConfig(behind_m=0.0))
    union = _run(MaskScheduler(base, ForgetfulDetector(truth, {4})), frames, poses)
    strict_cfg = dataclasses.replace(base, detect=DetectConfig(memory=True, memory_max_overlap=0.3))
    shifted = {i: np.roll(t, 6, axis=1) if i == 2 else t for i, t in truth.items()}  # a sloppy detection
    strict = _run(MaskScheduler(strict_cfg, ForgetfulDetector(shifted, {4})), frames, poses)
    loose = _run(MaskScheduler(base, ForgetfulDetector(shifted, {4})), frames, poses)
    # Found again at frame 2 (shifted copy carried from frame 0 overlaps it): not joined.
    assert np.array_equal(strict[2].dynamic, shifted[2])
    assert loose[2].dynamic.sum() > strict[2].dynamic.sum()
    # Missed at frame 4: the carried person (frame 2's sloppy detection) still joins, as with
    # the plain union.
    assert (strict[4].dynamic & truth[4]).sum() > 0.7 * truth[4].sum()
    assert np.array_equal(strict[4].dynamic, loose[4].dynamic)
    assert (union[4].dynamic & truth[4]).sum() > 0.8 * truth[4].sum()


def test_memory_apart_px_reaches_the_carried_regions_rule(monkeypatch):
    # the rule itself: tests/perception/test_masks.py (two people in one carried region)
    import rgs_edge.perception.cadence as cadence

    seen = []
    real = cadence.regions_not_covered

    def spy(carried, fresh, max_overlap, apart_px=0):
        seen.append(apart_px)
        return real(carried, fresh, max_overlap, apart_px)

    monkeypatch.setattr(cadence, "regions_not_covered", spy)
    frames, truth, poses = _sequence(6)
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=2),
                           detect=DetectConfig(memory=True, memory_max_overlap=0.3, memory_apart_px=24))
    _run(MaskScheduler(cfg, OracleDetector(truth)), frames, poses)
    assert seen and set(seen) == {24}


def test_a_motion_check_due_on_a_detection_frame_waits_one_frame(monkeypatch):
    import rgs_edge.perception.cadence as cadence

    frames, truth, poses = _sequence(13)
    checked_at: list[int] = []
    real = cadence.motion_mask
    current = {"frame": -1}

    def counting(*a, **kw):
        checked_at.append(current["frame"])
        return real(*a, **kw)

    monkeypatch.setattr(cadence, "motion_mask", counting)
    det = OracleDetector(truth)
    # Live timing: poses arrive right after each frame (no lag), so the newest tracked frame is
    # the previous one and a check every 2 frames falls due on the detector's frames (0, 2, ...).
    sched = MaskScheduler(PerceptionConfig(schedule=ScheduleConfig(every_n=2, pose_lag_frames=0),
                                           combine="class_or_motion",
                                           motion=MotionConfig(min_region_px=30, downscale=1, every=2, ref_gap=1)),
                          det)
    for f in frames:
        current["frame"] = f.frame_id
        sched.mask_for(f)
        sched.feedback.note_tracked(f.frame_id, Pose(poses[f.frame_id]), False)
    assert det.calls == [0, 2, 4, 6, 8, 10, 12]
    assert checked_at and not set(checked_at) & set(det.calls)  # never on a detection frame
    assert checked_at == list(range(3, 13, 2))  # and still every 2nd frame


class SpillingDetector(OracleDetector):
    """The truth grown by 12 px: a segmenter's soft edge plus its dilation, over the wall behind."""

    def detect(self, frame: Frame) -> Mask:
        m = super().detect(frame)
        return Mask(m.frame_id, dilate(m.dynamic, 12), (), "detector")


@pytest.mark.parametrize("scale", [1, 4])
def test_trim_takes_the_wall_behind_the_person_out_of_detected_and_propagated_masks(scale):
    frames, truth, poses = _sequence(6)
    base = PerceptionConfig(schedule=ScheduleConfig(every_n=3, pose_lag_frames=0),
                            propagate=PropagateConfig(grow_px_per_frame=0.0, scale=scale),
                            trim=TrimConfig(behind_m=0.0))
    plain = _run(MaskScheduler(base, SpillingDetector(truth)), frames, poses)
    trimmed = _run(MaskScheduler(dataclasses.replace(base, trim=TrimConfig(behind_m=0.15, band_px=20, inner_px=2)),
                                 SpillingDetector(truth)), frames, poses)
    assert [m.source for m in trimmed] == [m.source for m in plain]
    for p, t in zip(plain, trimmed):
        g = truth[t.frame_id]
        spill_p, spill_t = np.count_nonzero(p.dynamic & ~g), np.count_nonzero(t.dynamic & ~g)
        assert spill_t < 0.4 * spill_p, (t.frame_id, t.source, spill_t, spill_p)  # the wall 1.5 m behind goes
        assert np.count_nonzero(t.dynamic & g) >= 0.97 * np.count_nonzero(p.dynamic & g)  # the person stays


def _sliding_box_masks(**motion):
    """A textured box sliding sideways 8 cm a frame in front of the wall, the camera moving too;
    motion check only, every 3rd tracked frame, poses reported 2 frames late: every mask is
    the check of an older frame carried here. -> (recall, static fraction) per frame from 6."""
    box = lambda i: Patch(2.0, -0.9 + 0.08 * i, -0.3 + 0.08 * i, -0.3, 0.3, (0, 255, 0))
    frames, truth, poses = _sequence(16, lambda i: [WALL, box(i)])
    cfg = PerceptionConfig(schedule=ScheduleConfig(pose_lag_frames=2), combine="motion",
                           propagate=PropagateConfig(scale=4, flow=True, flow_mode="shift"),
                           motion=MotionConfig(min_region_px=30, downscale=1, every=3, ref_gap=2, **motion))
    ms = _run(MaskScheduler(cfg, None), frames, poses)
    recall = np.array([(m.dynamic & truth[i]).sum() / truth[i].sum() for i, m in enumerate(ms)][6:])
    static = np.array([(m.dynamic & ~truth[i]).mean() for i, m in enumerate(ms)][6:])
    return recall, static, ms


def test_motion_regions_carried_to_later_frames_move_with_their_own_flow():
    """The check's regions are of a frame 2-4 frames old: carried by the camera alone they lag
    the box; by their own flow they are where the box is now, and leave less of the wall behind it."""
    r_cam, s_cam, _ = _sliding_box_masks()
    r_flow, s_flow, _ = _sliding_box_masks(propagate_flow=True)
    assert r_flow.mean() > r_cam.mean() + 0.03, (r_cam, r_flow)
    assert s_flow.mean() <= s_cam.mean(), (s_cam, s_flow)


def test_motion_dilate_px_adds_a_margin_around_the_motion_regions():
    r0, _, m0 = _sliding_box_masks(propagate_flow=True)
    r4, _, m4 = _sliding_box_masks(propagate_flow=True, dilate_px=4)
    assert r4.mean() > r0.mean() + 0.05, (r0, r4)
    for a, b in zip(m0, m4):  # a margin only: nothing of the undilated regions lost
        assert not (a.dynamic & ~b.dynamic).any()


def test_carried_motion_regions_leave_the_wall_a_sliding_box_uncovered():
    """The check's regions, carried by the camera alone, lag the sliding box: with
    motion.left_behind_m the cells that see the wall behind where the box was go, and the box
    stays as masked as it was."""
    r_cam, s_cam, _ = _sliding_box_masks()
    r_lb, s_lb, _ = _sliding_box_masks(left_behind_m=0.3)
    assert s_lb.mean() < 0.85 * s_cam.mean(), (s_cam, s_lb)  # 1.9 -> 1.5 % of the image
    assert r_lb.mean() >= r_cam.mean() - 0.01, (r_cam, r_lb)


def test_left_behind_needs_the_propagation_grid():
    from rgs_edge.errors import ConfigError

    with pytest.raises(ConfigError, match="left_behind_m"):
        PerceptionConfig(propagate=PropagateConfig(scale=1), motion=MotionConfig(left_behind_m=0.3)).validate()


def _person_and_box_masks(**motion):
    """A walking person the oracle detector finds and a box sliding without a class, both in
    front of the wall; class or motion, a detection every 2nd frame. -> (masks, person truth,
    box truth) per frame."""
    walker = lambda i: Patch(1.5, -0.6 + 0.03 * i, -0.2 + 0.03 * i, -0.3, 0.4, (255, 0, 0))
    box = lambda i: Patch(2.0, 0.3 + 0.06 * i, 0.8 + 0.06 * i, 0.0, 0.35, (0, 255, 0))
    frames, person, poses = _sequence(12, lambda i: [WALL, walker(i), box(i)])
    boxes = {i: render(poses[i], [WALL, walker(i), box(i)])[2] == 2 for i in range(12)}
    cfg = PerceptionConfig(schedule=ScheduleConfig(every_n=2), combine="class_or_motion",
                           motion=MotionConfig(min_region_px=30, downscale=1, every=1, **motion))
    return _run(MaskScheduler(cfg, OracleDetector(person)), frames, poses), person, boxes


def test_classless_dilate_px_adds_a_margin_to_what_moves_without_a_class_only():
    plain, person, boxes = _person_and_box_masks()
    wide, _, _ = _person_and_box_masks(classless_dilate_px=6)
    everywhere, _, _ = _person_and_box_masks(classless_dilate_px=6, classless_max_overlap=1.0)
    on_box = by_person = by_person_everywhere = 0
    for i in range(6, 12):
        a, b, e, p, bx = plain[i].dynamic, wide[i].dynamic, everywhere[i].dynamic, person[i], boxes[i]
        # A margin: nothing of the person or the box lost (the trim may take a little more of
        # the wall behind a wider outline).
        assert not (a & ~b & (p | bx)).any()
        beside_person = dilate(p, 8) & ~dilate(bx, 8)
        on_box += np.count_nonzero(b & ~a & bx)
        by_person += np.count_nonzero(b & ~a & beside_person)
        by_person_everywhere += np.count_nonzero(e & ~a & beside_person)
    assert on_box > 0  # the box's outline, which the check's regions fall short of
    assert by_person == 0  # the person's motion regions lie in their class mask: no margin there
    assert by_person_everywhere > 0  # ... which a margin around every region would add


def test_classless_margin_config_errors():
    from rgs_edge.errors import ConfigError

    with pytest.raises(ConfigError, match="classless_dilate_px"):
        MotionConfig(classless_dilate_px=-1).validate()
    with pytest.raises(ConfigError, match="classless_max_overlap"):
        MotionConfig(classless_max_overlap=1.5).validate()
