"""The perception stage wired from the config with the real stages: the selfie segmenter behind
the mask scheduler (cadence + propagation fed by the tracker's poses), the saved masks being the
ones the tracker used, the models recorded in run.json, and the "restored" tracker input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.io.manifest import load_manifest
from rgs_edge.io.masks import read_mask_png
from rgs_edge.runtime.build import build_parts
from rgs_edge.runtime.supervisor import run_parts

N_FRAMES = 24
BASE = ["profiling.plots=false", "perception.detector=selfie", "perception.cadence=every_n",
        "perception.schedule.every_n=4", "perception.combine=class", "mapper.enabled=false", "restoration.enabled=false"]


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from rgs_edge.sources.synth import generate

    return Path(generate("people", tmp_path_factory.mktemp("seq"), n_frames=N_FRAMES, seed=5,
                         width=320, height=240))


class Recording:
    """Wraps the real tracker (a Tracker itself) and keeps what it was given per frame."""

    def __init__(self, tracker):
        self.tracker = tracker
        self.seen: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}

    def track(self, frame, mask):
        self.seen[frame.frame_id] = (np.array(frame.rgb), None if mask is None else np.array(mask.dynamic))
        return self.tracker.track(frame, mask)

    def upkeep(self):
        self.tracker.upkeep()

    def reset(self):
        self.tracker.reset()

    def final_trajectory(self):
        return self.tracker.final_trajectory()

    def keyframe_poses(self):
        return self.tracker.keyframe_poses()

    def counts(self):
        return self.tracker.counts()

    def close(self):
        self.tracker.close()


def _run(cfg, seq: Path, out: Path) -> tuple[Recording, dict]:
    parts = build_parts(cfg, f"tum:{seq}", None, out)
    make = parts.make_tracker
    box: list[Recording] = []
    parts.make_tracker = lambda intr: box.append(Recording(make(intr))) or box[0]
    s = run_parts(cfg, parts, out, progress=False, save_masks=True)
    assert s.status == "finished" and s.frames_processed == N_FRAMES
    return box[0], json.loads((out / "run.json").read_text())


def test_selfie_scheduler_cadence_saved_masks_and_models(seq, tmp_path):
    cfg = load_config("cpu", BASE)
    rec, info = _run(cfg, seq, tmp_path)
    pc = info["counts"]["perception_counts"]
    assert pc.get("detector", 0) == N_FRAMES // 4  # detected on frames 0, 4, 8, ...
    assert pc.get("propagated", 0) + pc.get("detector", 0) + pc.get("empty", 0) == N_FRAMES
    # --save-masks writes exactly the mask the tracker used for each frame
    names = sorted(p.name for p in (seq / "rgb").glob("*.png"))
    assert len(rec.seen) == N_FRAMES
    for fid, name in enumerate(names):
        saved = read_mask_png(tmp_path / "masks" / name)
        used = rec.seen[fid][1]
        np.testing.assert_array_equal(saved, used if used is not None else np.zeros_like(saved))
    assert sum(m is not None and m.any() for _, m in rec.seen.values()) > N_FRAMES // 2  # people seen
    # run.json records the model that really ran, with the manifest's sha256
    models = info["models"]
    entry = load_manifest(Path(__file__).resolve().parents[2] / "models")[cfg.perception.detect.selfie.model]
    assert models[cfg.perception.detect.selfie.model]["sha256"] == entry.sha256
    assert info["stages"][:3] == ["source", "perception", "tracker"]


def test_external_masks_bypass_the_scheduler_and_record_no_model(seq, tmp_path):
    cfg = load_config("cpu", BASE)
    parts = build_parts(cfg, f"tum:{seq}", seq / "masks_gt", tmp_path)
    assert parts.detector is None and parts.masks is not None
    run_parts(cfg, parts, tmp_path, progress=False)
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["models"] == {} and "perception_counts" not in info["counts"]


def test_restored_tracker_input_fills_frames_from_restored_keyframes(seq, tmp_path):
    cfg = load_config("cpu", BASE + ["restoration.enabled=true", "restoration.tracker_input=restored",
                                     "mapper.enabled=false"])
    rec, info = _run(cfg, seq, tmp_path)
    ti = info["counts"]["tracker_input_counts"]
    assert ti["frames"] == N_FRAMES and ti.get("filled", 0) > 0 and 0 < ti["filled_px"] <= ti["hole_px"]
    assert info["counts"]["restoration_counts"]["keyframes"] == info["counts"]["keyframes"]
    names = sorted(p.name for p in (seq / "rgb").glob("*.png"))
    from rgs_edge.sources.factory import open_source

    src = open_source(f"tum:{seq}", cfg)
    src.open()
    changed = 0
    for fid, name in enumerate(names):
        frame = src.read()
        rgb_seen, mask_seen = rec.seen[fid]
        dyn = read_mask_png(tmp_path / "masks" / name)  # the frame's whole dynamic mask
        diff = (rgb_seen != frame.rgb).any(-1)
        assert not (diff & ~dyn).any()  # only the dynamic region is ever replaced
        if mask_seen is not None:
            assert not (mask_seen & ~dyn).any()  # the tracker's mask is what stayed unfilled
            changed += int(mask_seen.sum() < dyn.sum())
    src.close()
    assert changed == ti["filled"]


class FailingTracker(Recording):
    """Slow (so the perception stage runs ahead and waits for poses), then fails on frame 6."""

    def track(self, frame, mask):
        import time

        time.sleep(0.2)
        if frame.frame_id == 6:
            raise RuntimeError("tracker broke on frame 6")
        return super().track(frame, mask)


def test_a_failing_tracker_releases_the_perception_wait(seq, tmp_path):
    """The perception stage waits offline for the tracker's poses (pose_lag_frames); when the
    tracker fails, its stage tells the scheduler, so the run stops with the tracker's error
    instead of each remaining mask waiting out schedule.pose_wait_s."""
    from rgs_edge.errors import StageError

    cfg = load_config("cpu", BASE + ["perception.schedule.pose_wait_s=60"])
    parts = build_parts(cfg, f"tum:{seq}", None, tmp_path)
    assert parts.pose_feedback is not None and parts.detector.feedback is parts.pose_feedback
    make = parts.make_tracker
    parts.make_tracker = lambda intr: FailingTracker(make(intr))
    with pytest.raises(StageError) as ei:
        run_parts(cfg, parts, tmp_path, progress=False)
    assert ei.value.stage == "tracker"
    import threading

    # the perception thread did not stay behind, blocked in a wait for poses
    assert not [t.name for t in threading.enumerate() if "perception" in t.name and t.is_alive()]
    counts = json.loads((tmp_path / "run.json").read_text())["counts"]
    assert counts.get("perception_counts", {}).get("pose_wait_timeouts", 0) == 0


def test_one_pose_feedback_feeds_the_scheduler_and_the_restored_input(seq, tmp_path):
    cfg = load_config("cpu", BASE + ["restoration.enabled=true", "restoration.tracker_input=restored"])
    parts = build_parts(cfg, f"tum:{seq}", None, tmp_path)
    assert parts.pose_feedback is not None
    assert parts.detector.feedback is parts.pose_feedback and parts.tracker_input.feedback is parts.pose_feedback
    parts.detector.close()
    # no perception part reads poses: no feedback
    assert build_parts(load_config("cpu", BASE + ["perception.detector=none", "perception.combine=class"]),
                       f"tum:{seq}", None, tmp_path).pose_feedback is None
