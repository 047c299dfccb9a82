"""rgs-edge record: any Source -> TUM layout that the TUM reader replays bit-exactly."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from rgs_edge.config import load_config
from rgs_edge.errors import SourceError
from rgs_edge.io.calibration import read_calibration_yaml
from rgs_edge.record import TumRecorder, record
from rgs_edge.sources.factory import open_source
from tests.robot.fakes import INTR, ScriptedSource, make_frame


def _replay(seq_dir):
    src = open_source(f"tum:{seq_dir}", load_config("cpu"))
    src.open()
    frames = []
    try:
        while True:
            frames.append(src.read())
    except Exception as e:  # EndOfStream ends the replay
        assert type(e).__name__ == "EndOfStream", e
    return frames


def test_recording_replays_exactly(tmp_path):
    out = tmp_path / "session"
    src = ScriptedSource(0, script=["f", None, "f", "f", None, "f"])
    summary = record(src, out)
    assert summary.frames_written == 4 and summary.timeouts == 2 and summary.stop_reason == "end of stream"
    assert src.opened == 1 and src.closed == 1
    cal = read_calibration_yaml(out / "calibration.yaml")
    assert cal.depth_scale == 5000.0
    assert (cal.intrinsics.fx, cal.intrinsics.cx, cal.intrinsics.width) == (INTR.fx, INTR.cx, INTR.width)
    frames = _replay(out)
    assert len(frames) == 4
    for k, f in enumerate(frames):
        want = make_frame(k, 1000.0 + k / 30)
        assert f.name == f"{1000.0 + k / 30:.6f}" and f.t_sensor_s == pytest.approx(want.t_sensor_s, abs=1e-6)
        assert np.array_equal(f.rgb, want.rgb)
        assert np.allclose(f.depth_m, want.depth_m, atol=0.5 / 5000 + 1e-7)
        assert f.depth_m[0, 0] == 0.0
    assert (out / "record.json").is_file()


def test_max_frames_and_stop_event(tmp_path):
    assert record(ScriptedSource(10), tmp_path / "a", max_frames=3).frames_written == 3
    stop = threading.Event()
    stop.set()
    s = record(ScriptedSource(10), tmp_path / "b", stop_event=stop)
    assert s.frames_written == 0 and s.stop_reason == "stop requested"


def test_non_increasing_timestamps_are_skipped(tmp_path):
    rec = TumRecorder(tmp_path / "c", INTR)
    assert rec.write(make_frame(0, 5.0))
    assert not rec.write(make_frame(1, 5.0))
    assert not rec.write(make_frame(2, 4.0))
    assert rec.write(make_frame(3, 5.1))
    rec.close()
    assert [ln.split()[0] for ln in (tmp_path / "c" / "rgb.txt").read_text().splitlines()
            if not ln.startswith("#")] == ["5.000000", "5.100000"]


def test_refuses_to_overwrite(tmp_path):
    record(ScriptedSource(1), tmp_path / "d")
    with pytest.raises(SourceError, match="already holds"):
        record(ScriptedSource(1), tmp_path / "d")


def test_recording_cut_short_lists_only_complete_images(tmp_path):
    """A recorder killed mid-way (no close()) leaves a listing that replays as it is."""
    rec = TumRecorder(tmp_path / "e", INTR)
    for k in range(3):
        rec.write(make_frame(k, 10.0 + k))
    (tmp_path / "e" / "rgb" / ".tmp-13.000000.png").write_bytes(b"\x89PNG partial")  # died mid-write
    frames = _replay(tmp_path / "e")
    assert [f.name for f in frames] == ["10.000000", "11.000000", "12.000000"]


def test_oakd_recording_replays(tmp_path):
    """`rgs-edge record --source oakd` path with the fake device: output is a readable TUM sequence."""
    from rgs_edge.sources.oakd import OakdOptions, OakdSource
    from tests.robot import fake_depthai as fdai

    fdai.WORLD.__init__()
    fdai.WORLD.script = [fdai.make_group(i, 50.0 + i / 15, 64, 40) for i in range(5)]
    src = OakdSource(OakdOptions(width=64, height=40), dai=fdai)
    s = record(src, tmp_path / "oak", max_frames=5)
    assert s.frames_written == 5 and s.source_counts["frames"] == 5
    frames = _replay(tmp_path / "oak")
    assert len(frames) == 5 and frames[0].depth_m[5, 5] == pytest.approx(1.5, abs=1e-3)
    assert frames[0].rgb[0, 0].tolist() == [10, 0, 200]


def test_record_cli_rerecords_any_source(tmp_path):
    from rgs_edge.cli import main

    first = tmp_path / "first"
    record(ScriptedSource(6), first)
    assert main(["record", "--source", f"tum:{first}", "--out", str(tmp_path / "second"), "--max-frames", "4"]) == 0
    frames = _replay(tmp_path / "second")
    assert [f.name for f in frames] == [f.name for f in _replay(first)][:4]


def test_recording_as_mcap_replays_as_a_bag(tmp_path):
    pytest.importorskip("rosbags")
    out = tmp_path / "session_bag"
    summary = record(ScriptedSource(0, script=["f", None, "f", "f"]), out, fmt="mcap")
    assert summary.frames_written == 3 and (out / "metadata.yaml").is_file()
    src = open_source(f"bag:{out}", load_config("cpu"))
    src.open()
    assert src.index.topics_from == "preset realsense (found from topics)"
    for k in range(3):
        f, want = src.read(), make_frame(k, 1000.0 + k / 30)
        assert f.name == f"{1000.0 + k / 30:.6f}"
        assert np.array_equal(f.rgb, want.rgb)
        assert np.allclose(f.depth_m, want.depth_m, atol=0.5e-3 + 1e-7)  # 16UC1: millimetres
    with pytest.raises(SourceError, match="exists"):
        record(ScriptedSource(1), out, fmt="mcap")


@pytest.mark.parametrize("fail_at", [4, 5, 6, 7, 9, 12])
def test_full_disk_stops_the_recording_and_keeps_what_is_complete(tmp_path, monkeypatch, fail_at):
    """Every file of a recording goes through io/atomic.py: a disk that fills at any write
    (fault injection at the n-th write) is an OutputError naming the file, leaves no partial
    file, and the listing replays every frame written before."""
    from rgs_edge.errors import OutputError
    from rgs_edge.io import atomic
    from tests.io.test_atomic import FailAt

    out = tmp_path / "full"
    monkeypatch.setattr(atomic, "_write_all", FailAt(fail_at))
    with pytest.raises(OutputError, match=str(out)):
        record(ScriptedSource(0, script=["f"] * 6), out)
    monkeypatch.undo()
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    # 3 files before the first frame (calibration, two list headers), then 4 writes per frame
    n_complete = (fail_at - 4) // 4
    listed = [ln for ln in (out / "rgb.txt").read_text().splitlines() if not ln.startswith("#")]
    assert len(listed) == n_complete
    if n_complete == 0:
        return
    frames = _replay(out)
    assert len(frames) == n_complete
    for k, f in enumerate(frames):
        assert np.array_equal(f.rgb, make_frame(k, 1000.0 + k / 30).rgb)
