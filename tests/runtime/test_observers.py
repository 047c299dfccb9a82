"""The run feeds its observers: `--rrd` writes a recording with every entity (read back with
rerun's own reader), and a stalled observer never holds up the tracker."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.observe.base import ObserverGroup
from rgs_edge.observe.thread import ObserverThread
from rgs_edge.runtime.build import build_parts
from rgs_edge.runtime.supervisor import run_parts
from tests.observe.test_thread import RecordingSink

N_FRAMES = 20


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from rgs_edge.sources.synth import generate

    return Path(generate("people", tmp_path_factory.mktemp("seq"), n_frames=N_FRAMES, seed=6,
                         width=160, height=120))


def test_a_stalled_observer_never_blocks_the_run(seq, tmp_path):
    cfg = load_config("cpu", ["profiling.plots=false", "mapper.enabled=false", "restoration.enabled=false"])
    stall = threading.Event()
    sink = RecordingSink(stall=stall)
    parts = build_parts(cfg, f"tum:{seq}", None, tmp_path)
    parts.observers = ObserverGroup((ObserverThread(sink, "stalled", cfg.observe.queue_capacity(),
                                                    close_timeout_s=0.5),))
    try:
        s = run_parts(cfg, parts, tmp_path, progress=False)
    finally:
        stall.set()
    assert s.status == "finished" and s.frames_processed == N_FRAMES
    ob = parts.observers.observers[0]
    assert ob.dropped["frame"] >= N_FRAMES - cfg.observe.queue_frames - 1  # dropped, never waited for
    assert ob.dropped["timing"] > 0 or ob.delivered == 0


def test_observer_sees_every_frame_timing_and_status(seq, tmp_path):
    cfg = load_config("cpu", ["profiling.plots=false", "observe.queue_frames=64", "profiling.sample_period_s=0.2",
                              "mapper.enabled=false", "restoration.enabled=false"])
    sink = RecordingSink()
    parts = build_parts(cfg, f"tum:{seq}", None, tmp_path)
    parts.observers = ObserverGroup((ObserverThread(sink, "all", cfg.observe.queue_capacity()),))
    s = run_parts(cfg, parts, tmp_path, progress=False)
    kinds = [k for k, _ in sink.got]
    assert kinds[0] == "start" and kinds.count("frame") == s.frames_processed == N_FRAMES
    assert "timing" in kinds and "status" in kinds and "keyframe" in kinds
    last = [item for k, item in sink.got if k == "status"][-1]
    assert last.frames_processed == N_FRAMES and last.frames_in == N_FRAMES and last.keyframes == s.keyframes
    assert sink.closed


@pytest.mark.slow
def test_rrd_recording_of_a_run_holds_every_entity(seq, tmp_path):
    pytest.importorskip("rerun")
    from rgs_edge.cli import main
    from rgs_edge.observe.viewer import ENTITY
    from tests.observe.test_viewer import rrd_entities

    rrd = tmp_path / "out" / "run.rrd"  # inside OUT: a file of the run
    rc = main(["run", "--source", f"tum:{seq}", "--out", str(tmp_path / "out"), "--rrd", str(rrd),
               "--no-progress", "--set", "mapper.enabled=true", "--set", "profiling.plots=false",
               "--set", "mapper.budget.iterations=20", "--set", "mapper.budget.min_iterations=20",
               "--set", "mapper.budget.final_time_s=0",
               "--set", "observe.image_period_s=0", "--set", "observe.queue_frames=64"])
    assert rc == 0
    rows = rrd_entities(rrd)
    for key in ("rgb", "mask", "depth", "camera", "trajectory", "keyframes", "map", "fps"):
        assert rows.get("/" + ENTITY[key], 0) >= 1, (key, sorted(rows))
    assert rows["/" + ENTITY["rgb"]] == N_FRAMES
    assert rows.get("/latency/tracker", 0) == N_FRAMES and rows.get("/latency/mapper", 0) >= 1
