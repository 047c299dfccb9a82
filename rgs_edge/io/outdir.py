"""The output folder of a run (OUT): who may write into it, and when.

* A new run refuses an OUT that holds another run's outputs unless `overwrite` (then the old
  run's files are removed first, so nothing of it stays mixed in); a folder with other files
  and no run is refused too (never delete what rgs-edge did not write).
* A lock (`fcntl.flock` on OUT/.rgs-edge.lock, held for the run's whole life and released by
  the kernel when the process dies, kill -9 included) means two runs never share an OUT.
* `add` mode (render, eval-render): add files into a finished run, under the same lock.
* OUT that is a file, or cannot be created or written, is an OutputError naming it.
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import shutil
from pathlib import Path

from rgs_edge.errors import OutputError
from rgs_edge.io.atomic import output_error

log = logging.getLogger(__name__)

LOCK_NAME = ".rgs-edge.lock"
RESERVE_NAME = ".rgs-edge.reserve"
# What a run (and render/eval on it, and the mapper bench's figures of it) writes into OUT:
# cleared by overwrite, nothing else is.
RUN_FILES = ("run.json", "trajectory.txt", "trajectory_online.txt", "keyframes.txt", "timings.jsonl",
             "report.json", "report.md", "trace.json", "latency_hist.png", "fps_latency.png", "timeline.png",
             "map.ply", "map.keyframes.txt", "eval.json", "eval_render.json", "contact_sheet.png",
             "trajectory.png", "bench_mapper.json", RESERVE_NAME)
RUN_DIRS = ("masks", "renders", "renders_heldout")
# What another part of rgs-edge puts into OUT before the run starts (the service's session
# record and checkpoints): neither "another run" nor foreign, and never removed here.
NEUTRAL = (LOCK_NAME, "session.json", "checkpoint")


def _is_run_file(name: str) -> bool:
    return name in RUN_FILES or (name.startswith(".") and name.endswith(".tmp")) or name.startswith("map_kf")


def run_files_in(out: Path) -> list[Path]:
    """The files and folders of a run found in out (what overwrite removes)."""
    if not out.is_dir():
        return []
    return sorted(p for p in out.iterdir() if _is_run_file(p.name) or (p.is_dir() and p.name in RUN_DIRS))


class OutDir:
    """Holds OUT for one run (or one render into a finished run). Use as a context manager."""

    def __init__(self, path: Path, *, overwrite: bool = False, mode: str = "new"):
        if mode not in ("new", "add"):
            raise ValueError(mode)
        self.path = Path(path)
        self.overwrite = overwrite
        self.mode = mode
        self._fd: int | None = None

    def __enter__(self) -> "OutDir":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> None:
        out = self.path
        if out.exists() and not out.is_dir():
            raise OutputError(f"{out}: OUT exists and is not a folder: choose another --out")
        if self.mode == "add" and not out.is_dir():
            raise OutputError(f"{out}: no such run folder")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise output_error(out, e, "cannot create the output folder") from e
        self._lock()
        try:
            if self.mode == "new":
                self._claim_new()
            else:
                self._check_finished()
        except BaseException:
            self.release()
            raise

    def _lock(self) -> None:
        lock = self.path / LOCK_NAME
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as e:
            raise output_error(lock, e, "cannot create the lock file") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(f"{self.path}: another rgs-edge process is writing into this folder "
                                  f"(lock {lock} held): wait for it or choose another --out") from e
            raise output_error(lock, e, "cannot lock") from e
        self._fd = fd
        try:  # who holds it, for a person looking at the folder (the lock itself is the flock)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError:
            pass

    def release(self) -> None:
        if self._fd is not None:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None

    def _claim_new(self) -> None:
        out = self.path
        old = run_files_in(out)
        others = sorted(p.name for p in out.iterdir() if p.name not in NEUTRAL and p not in old)
        if not old and not others:
            return
        if not self.overwrite:
            what = _describe_run(out) if old else f"files not written by rgs-edge ({', '.join(others[:3])})"
            raise OutputError(f"{out}: holds {what}: pass --overwrite to replace the old run's files, "
                              f"or choose another --out")
        if others:
            raise OutputError(f"{out}: holds files not written by rgs-edge ({', '.join(others[:3])}): "
                              f"--overwrite only removes a run's own files; choose another --out")
        for p in old:
            try:
                shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
            except OSError as e:
                raise output_error(p, e, "cannot remove the old run's file") from e
        log.info("%s: removed %d files of the previous run (--overwrite)", out, len(old))

    def _check_finished(self) -> None:
        run_json = self.path / "run.json"
        try:
            status = json.loads(run_json.read_text()).get("status")
        except FileNotFoundError:
            raise OutputError(f"{self.path}: no run.json: not the output folder of a run") from None
        except (OSError, ValueError) as e:
            raise OutputError(f"{run_json}: unreadable ({e}): not a finished run") from e
        if status not in ("finished", "stopped"):
            raise OutputError(f"{self.path}: the run is '{status}', not finished: render or evaluate "
                              f"a finished run")


def _describe_run(out: Path) -> str:
    try:
        info = json.loads((out / "run.json").read_text())
        return f"another run ({info.get('status')}, started {info.get('started_at')}, source {info.get('source')})"
    except (OSError, ValueError):
        return "another run's outputs"
