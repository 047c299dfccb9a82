"""The OUT policy (io/outdir.py): another run refused unless overwrite, one run per OUT (flock)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rgs_edge.errors import OutputError
from rgs_edge.io.outdir import LOCK_NAME, OutDir


def _old_run(out):
    out.mkdir(parents=True, exist_ok=True)
    (out / "run.json").write_text(json.dumps({"status": "finished", "started_at": "2026-01-01", "source": "s"}))
    (out / "trajectory.txt").write_text("# x\n")
    (out / "eval.json").write_text("{}")
    (out / "masks").mkdir()
    (out / "masks" / "1.png").write_bytes(b"x")


def test_a_fresh_or_empty_out_is_taken(tmp_path):
    with OutDir(tmp_path / "new"):
        assert (tmp_path / "new" / LOCK_NAME).exists()
    with OutDir(tmp_path / "new"):  # only its lock file: still empty
        pass


def test_another_run_is_refused_without_overwrite_and_cleared_with_it(tmp_path):
    out = tmp_path / "out"
    _old_run(out)
    with pytest.raises(OutputError, match=r"holds another run \(finished.*--overwrite"):
        OutDir(out).acquire()
    assert (out / "eval.json").exists()  # refused: nothing touched
    with OutDir(out, overwrite=True):
        left = sorted(p.name for p in out.iterdir())
    assert left == [LOCK_NAME]  # masks/ and eval.json of the old run do not stay mixed in


def test_the_mapper_bench_figures_of_a_run_are_cleared_with_it(tmp_path):
    # `rgs-edge bench mapper` writes bench_mapper.json into its run folders and reruns there
    out = tmp_path / "out"
    _old_run(out)
    (out / "bench_mapper.json").write_text("{}")
    with OutDir(out, overwrite=True):
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]


def test_foreign_files_are_never_removed(tmp_path):
    out = tmp_path / "out"
    _old_run(out)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="holds another run"):
        OutDir(out).acquire()
    with pytest.raises(OutputError, match="not written by rgs-edge"):
        OutDir(out, overwrite=True).acquire()
    assert (out / "notes.txt").read_text() == "mine"


def test_out_that_is_a_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        OutDir(f).acquire()


def test_two_processes_never_share_an_out(tmp_path):
    out = tmp_path / "out"
    with OutDir(out):
        code = (f"import sys; sys.path.insert(0, {str(__import__('pathlib').Path.cwd())!r})\n"
                "from rgs_edge.io.outdir import OutDir\n"
                "from rgs_edge.errors import OutputError\n"
                f"try:\n    OutDir({str(out)!r}).acquire()\nexcept OutputError as e:\n    print(e); sys.exit(3)\n")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert r.returncode == 3 and "another rgs-edge process" in r.stdout
    with OutDir(out):  # released: taken again
        pass


def test_add_mode_needs_a_finished_run(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="no such run folder"):
        OutDir(out, mode="add").acquire()
    out.mkdir()
    with pytest.raises(OutputError, match="no run.json"):
        OutDir(out, mode="add").acquire()
    (out / "run.json").write_text(json.dumps({"status": "running"}))
    with pytest.raises(OutputError, match="'running', not finished"):
        OutDir(out, mode="add").acquire()
    (out / "run.json").write_text(json.dumps({"status": "finished"}))
    with OutDir(out, mode="add"):
        (out / "renders").mkdir()
