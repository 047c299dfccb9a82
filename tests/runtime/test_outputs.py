"""Output safety of a run: a full disk loses nothing already written and says so in run.json;
finalisation never removes a good trajectory; the refined files hold what the writer wrote."""

from __future__ import annotations

import errno
import json
import os

import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.core.types import Pose
from rgs_edge.errors import OutputError, StageError
from rgs_edge.io import atomic
from rgs_edge.io.trajectory import read_tum_trajectory
from rgs_edge.runtime.outputs import finalize_trajectories
from rgs_edge.runtime.build import PipelineParts
from rgs_edge.runtime.supervisor import run_parts
from tests.runtime.fakes import FakeSource, FakeTracker


class FullDisk:
    """`_write_all` of a disk that fills at the n-th write: every later write raises ENOSPC,
    until the run releases its space reserve (then `room` bytes fit again)."""

    def __init__(self, n: int, out, room: int = 256 * 1024):
        self.n, self.out, self.room, self.calls = n, out, room, 0
        self.real = atomic._write_all

    def __call__(self, fd, data):
        self.calls += 1
        reserve_gone = self.calls > self.n and not (self.out / ".rgs-edge.reserve").exists()
        if self.calls >= self.n and not (reserve_gone and self.room >= len(data)):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        if self.calls >= self.n:
            self.room -= len(data)
        self.real(fd, data)


def _parts(n=60):
    return PipelineParts(FakeSource(n=n, width=64, height=48),
                         lambda intr: FakeTracker(intr, track_s=0.0, final=True), source_spec="fake:disk")


def _tum_lines(path):
    """Every non-comment line of a TUM file parses (an empty trajectory is fine)."""
    rows = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    if rows:
        read_tum_trajectory(path)
    return rows


@pytest.fixture(scope="module")
def writes_of_a_run(tmp_path_factory):
    """How many writes a good run of _parts() makes (the fault points are spread over them)."""
    counter = FullDisk(10**9, tmp_path_factory.mktemp("count"))
    mp = pytest.MonkeyPatch()
    mp.setattr(atomic, "_write_all", counter)
    try:
        run_parts(_cfg(), _parts(), tmp_path_factory.mktemp("good"), progress=False)
    finally:
        mp.undo()
    return counter.calls


def _cfg():
    return load_config("cpu", ["profiling.plots=false", "runtime.run_json_period_s=0.05", "mapper.enabled=false", "restoration.enabled=false"])


# (the last write is the final run.json, which the space reserve lets through: no fault left)
@pytest.mark.parametrize("share", [0.05, 0.1, 0.5, 0.8, 0.9, 0.95])
def test_run_on_a_disk_that_fills_at_the_nth_write(tmp_path, monkeypatch, share, writes_of_a_run):
    """Fault injection: wherever the disk fills (trajectory lines, timings, run.json, refined
    trajectory, reports), trajectory.txt parses and holds every pose written before, no temp
    file stays, and run.json says `failed` with the reason."""
    cfg = _cfg()
    n, err = max(1, int(share * writes_of_a_run)), None
    for attempt in range(3):
        out = tmp_path / f"out{attempt}"
        fault = FullDisk(n, out)
        monkeypatch.setattr(atomic, "_write_all", fault)
        try:
            run_parts(cfg, _parts(), out, progress=False)
        except StageError as e:
            err = e
            break
        # How often run.json and the timings are rewritten follows the run's speed: this run
        # made fewer writes than the counted one and ended before the fault. Again, at the same
        # share of its own writes.
        assert fault.calls < n, (fault.calls, n)
        n = max(1, int(share * fault.calls))
    assert err is not None, f"no run reached its fault point ({share:.0%} of its writes)"
    assert isinstance(err.cause, OutputError) and not err.is_bug and "No space" in str(err)
    assert "free space" in str(err)
    rows = _tum_lines(out / "trajectory.txt")
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and "No space" in info["error"]["message"]
    assert len(rows) == info["counts"]["poses_written"]  # every pose written is there, whole
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
    assert not (out / ".rgs-edge.reserve").exists()


def test_a_disk_full_from_the_start_is_one_output_error(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_write_all", FullDisk(1, tmp_path / "out", room=0))
    with pytest.raises(StageError, match="No space") as ei:
        run_parts(_cfg(), _parts(), tmp_path / "out", progress=False)
    assert isinstance(ei.value.cause, OutputError)


def test_finalize_on_a_full_disk_keeps_the_online_trajectory(tmp_path, monkeypatch):
    """Finalisation renamed trajectory.txt away before writing the refined one: a full disk
    then left no trajectory.txt at all."""
    traj = tmp_path / "trajectory.txt"
    online = "# timestamp tx ty tz qx qy qz qw\n1.000000 0 0 0 0 0 0 1\n"
    traj.write_text(online)
    monkeypatch.setattr(atomic, "_write_all", FullDisk(1, tmp_path, room=0))
    with pytest.raises(OutputError, match="No space"):
        finalize_trajectories(tmp_path, [(0, 1.0, Pose.identity())], None)
    assert traj.read_text() == online
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_refined_trajectory_holds_exactly_the_poses_written(tmp_path):
    """After a stop, trajectory.txt held one pose more than run.json's poses_written (the
    tracker had tracked a frame the writer never got)."""
    import threading

    cfg = load_config("cpu", ["profiling.plots=false", "mapper.enabled=false", "restoration.enabled=false"])
    stop = threading.Event()
    parts = _parts(n=100_000)
    orig = parts.make_tracker

    def make(intr):
        t = orig(intr)
        track = t.track

        def tracked(frame, mask):
            if frame.frame_id == 30:
                stop.set()
            return track(frame, mask)
        t.track = tracked
        return t
    parts.make_tracker = make
    s = run_parts(cfg, parts, tmp_path, progress=False, stop=stop)
    info = json.loads((tmp_path / "run.json").read_text())
    assert s.status == "stopped"
    assert len(_tum_lines(tmp_path / "trajectory.txt")) == info["counts"]["poses_written"]


def test_a_bad_frame_that_ends_the_run_keeps_the_frames_read_before(tmp_path):
    """on_bad_frame=error: the source's SourceError ends the run as failed (exit 2), but the
    frames already read are still tracked and written (they were discarded by the abort)."""
    from rgs_edge.errors import SourceError

    class BadAt(FakeSource):
        def read(self, timeout_s=None):
            if self._i == 25:
                raise SourceError("frame '1000.833333': depth is 66x48 but rgb is 64x48")
            return super().read(timeout_s)

    parts = _parts()
    parts.source = BadAt(n=60, width=64, height=48)
    with pytest.raises(StageError, match="stage 'source' failed.*66x48") as ei:
        run_parts(_cfg(), parts, tmp_path, progress=False)
    assert not ei.value.is_bug
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["status"] == "failed" and info["counts"]["frames_processed"] == 25
    assert len(_tum_lines(tmp_path / "trajectory.txt")) == info["counts"]["poses_written"] == 25
