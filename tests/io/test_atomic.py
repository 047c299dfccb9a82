"""The output writer (io/atomic.py): atomic files, record streams, full and read-only disks."""

from __future__ import annotations

import errno
import json
import os
import re
import stat
from pathlib import Path

import pytest

from rgs_edge.errors import OutputError
from rgs_edge.io import atomic


class FailAt:
    """A `_write_all` that raises ENOSPC from its n-th call on (fault injection)."""

    def __init__(self, n: int, err: int = errno.ENOSPC):
        self.n, self.err, self.calls = n, err, 0
        self.real = atomic._write_all

    def __call__(self, fd, data):
        self.calls += 1
        if self.calls >= self.n:
            raise OSError(self.err, os.strerror(self.err))
        self.real(fd, data)


def _leftovers(d):
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp"))


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "a.json"
    atomic.atomic_write_json(p, {"x": 1})
    atomic.atomic_write_json(p, {"x": 2})
    assert json.loads(p.read_text()) == {"x": 2} and _leftovers(tmp_path) == []


def test_atomic_write_has_the_usual_mode_not_0600(tmp_path):
    old = os.umask(0o022)
    try:
        p = atomic.atomic_write_bytes(tmp_path / "m.ply", b"ply")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS])
def test_failed_atomic_write_keeps_the_old_file(tmp_path, monkeypatch, err):
    p = tmp_path / "run.json"
    atomic.atomic_write_json(p, {"status": "running"})
    monkeypatch.setattr(atomic, "_write_all", FailAt(1, err))
    with pytest.raises(OutputError) as ei:
        atomic.atomic_write_json(p, {"status": "finished"})
    msg = str(ei.value)
    assert str(p) in msg and "free space" in msg and ei.value.errno == err
    assert json.loads(p.read_text()) == {"status": "running"} and _leftovers(tmp_path) == []


def test_append_file_cuts_back_to_the_last_record_on_a_full_disk(tmp_path, monkeypatch):
    p = tmp_path / "trajectory.txt"
    f = atomic.AppendFile(p)
    f.write("# header\n")
    f.write("1 0 0 0 0 0 0 1\n")
    real = atomic._write_all

    def half_then_enospc(fd, data):  # a short write, then no space: a torn record on disk
        os.write(fd, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic, "_write_all", half_then_enospc)
    with pytest.raises(OutputError, match="No space"):
        f.write("2 0 0 0 0 0 0 1\n")
    monkeypatch.setattr(atomic, "_write_all", real)
    f.close()
    assert p.read_text() == "# header\n1 0 0 0 0 0 0 1\n"
    assert f.n_records == 2


def test_space_reserve_frees_room_for_the_last_write(tmp_path, monkeypatch):
    r = atomic.SpaceReserve(tmp_path, 64 * 1024)
    assert r.path.exists() and r.size == 64 * 1024
    calls = {"n": 0}

    def write():
        calls["n"] += 1
        if calls["n"] == 1:
            e = OutputError("full")
            e.errno = errno.ENOSPC
            raise e
        return "ok"

    assert atomic.write_with_reserve(write, r) == "ok" and not r.path.exists()
    with pytest.raises(OutputError):  # released once: a second full disk is reported
        atomic.write_with_reserve(lambda: (_ for _ in ()).throw(OutputError("full")), r)


def test_durable_link_copy(tmp_path):
    src = tmp_path / "trajectory.txt"
    src.write_text("a\n")
    dst = atomic.durable_link_copy(src, tmp_path / "trajectory_online.txt")
    assert dst.read_text() == "a\n" and src.read_text() == "a\n"


# -- every output goes through this module: no direct writes anywhere else ----------------------
_DIRECT_WRITES = re.compile(
    r"\.write_text\(|\.write_bytes\(|cv2\.imwrite\(|json\.dump\(|np\.save[z]?\(|\.tofile\(|"
    r"open\([^)]*['\"][wax]b?['\"]|os\.open\([^)]*O_WRONLY")
# the writer itself. (Files a library writes by path - rosbags' MCAP writer, rerun's .rrd,
# onnx.save of the contract models - are not Python writes and not caught here.)
_ALLOWED = {"rgs_edge/io/atomic.py"}


def test_no_output_is_written_around_the_atomic_writer():
    root = Path(__file__).resolve().parents[2]
    offenders = []
    for p in sorted((root / "rgs_edge").rglob("*.py")):
        rel = p.relative_to(root).as_posix()
        if rel in _ALLOWED:
            continue
        for no, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if _DIRECT_WRITES.search(code):
                offenders.append(f"{rel}:{no}: {line.strip()}")
    assert offenders == [], "write through rgs_edge/io/atomic.py instead:\n" + "\n".join(offenders)


def test_write_png_is_atomic_and_reports_a_full_disk(tmp_path, monkeypatch):
    import cv2
    import numpy as np

    from rgs_edge.io.images import write_png

    img = (np.arange(48 * 64 * 3) % 251).astype(np.uint8).reshape(48, 64, 3)
    p = write_png(tmp_path / "a.png", img)
    assert np.array_equal(cv2.imread(str(p)), img) and _leftovers(tmp_path) == []
    monkeypatch.setattr(atomic, "_write_all", FailAt(1))
    with pytest.raises(OutputError, match="b.png"):
        write_png(tmp_path / "b.png", img)
    assert not (tmp_path / "b.png").exists() and _leftovers(tmp_path) == []
