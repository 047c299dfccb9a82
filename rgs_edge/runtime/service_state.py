"""What the service leaves on disk: one directory per session, and crash-safe checkpoints.

    DATA/sessions/<UTC YYYYmmddTHHMMSSZ>-<n>/     n increases by one per start (never reused)
        session.json        state (running | stopped | finished | failed | interrupted), times,
                            profile, source, pid, summary; rewritten atomically
        trajectory.txt ...  the pipeline's outputs (run.json, keyframes.txt, reports, map.ply)
        checkpoint/
            latest.json     names + sha256 of the newest complete trajectory and map checkpoint
            trajectory-<seq>.txt, map-<seq>.ply   (the newest `keep` of each)

Durability: a checkpoint file is written under a temporary name, fsync'ed, renamed into place,
and the directory fsync'ed; only then does latest.json (written the same way) name it. A crash or
power loss at any instant leaves latest.json naming complete files, at most one checkpoint
interval old. A restart never writes into an old session: it only marks a session that was
`running` (the process died) as `interrupted`, so old sessions stay readable as they were.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import threading
from datetime import datetime, timezone
from pathlib import Path

from rgs_edge.errors import RgsEdgeError
from rgs_edge.io.atomic import atomic_write_bytes
from rgs_edge.io.manifest import sha256_file

log = logging.getLogger(__name__)

SESSIONS = "sessions"
SESSION_JSON = "session.json"
CHECKPOINT_DIR = "checkpoint"
LATEST = "latest.json"
_SESSION_RE = re.compile(r"^(\d{8}T\d{6}Z)-(\d+)$")


# -- durable writes ----------------------------------------------------------------------------
def fsync_dir(path: Path) -> None:
    """fsync a directory so a rename inside it survives a power loss."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def durable_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` atomically and durably: io/atomic.py's writer (tmp + fsync +
    rename + fsync dir; a full disk is an OutputError naming the path)."""
    atomic_write_bytes(Path(path), data)


def durable_write_json(path: Path, data: dict) -> None:
    durable_write_bytes(path, (json.dumps(data, indent=1, default=str) + "\n").encode())


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def utc_now() -> datetime:
    return datetime.now(timezone.utc)


# -- sessions ----------------------------------------------------------------------------------
def list_sessions(data_dir: Path) -> list[Path]:
    """Session directories under DATA/sessions, oldest first (by their start counter)."""
    root = Path(data_dir) / SESSIONS
    if not root.is_dir():
        return []
    found = [(int(m.group(2)), p) for p in root.iterdir() if p.is_dir() and (m := _SESSION_RE.match(p.name))]
    return [p for _, p in sorted(found)]


def new_session_dir(data_dir: Path, now: datetime | None = None) -> Path:
    """Create DATA/sessions/<UTC time>-<n> with n one above every existing session's."""
    root = Path(data_dir) / SESSIONS
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RgsEdgeError(f"{root}: cannot create the sessions directory: {e} (the service's "
                           f"data directory must be writable: ReadWritePaths= in the unit)") from e
    stamp = (now or utc_now()).strftime("%Y%m%dT%H%M%SZ")
    n = max((int(_SESSION_RE.match(p.name).group(2)) for p in list_sessions(data_dir)), default=0) + 1
    while True:
        path = root / f"{stamp}-{n}"
        try:
            path.mkdir()  # exclusive: two starts in the same second get different n
        except FileExistsError:
            n += 1
            continue
        fsync_dir(root)
        return path


def read_session(session_dir: Path) -> dict:
    try:
        return json.loads((Path(session_dir) / SESSION_JSON).read_text())
    except (OSError, ValueError):
        return {}


def write_session(session_dir: Path, **fields) -> dict:
    """Merge `fields` into session.json (atomic, durable) and return the new content."""
    info = read_session(session_dir)
    info.update(fields)
    durable_write_json(Path(session_dir) / SESSION_JSON, info)
    return info


def mark_interrupted_sessions(data_dir: Path, current_pid: int) -> list[Path]:
    """Sessions left `starting` or `running` by a process that is gone (killed, power loss) ->
    `interrupted` (nothing else changes)."""
    marked = []
    for s in list_sessions(data_dir):
        info = read_session(s)
        if info.get("state") not in ("starting", "running") or info.get("pid") == current_pid:
            continue
        pid = info.get("pid")
        if isinstance(pid, int) and _pid_alive(pid):
            continue  # another live instance owns it (should not happen under systemd)
        write_session(s, state="interrupted", interrupted_seen_at=utc_now().isoformat(timespec="seconds"))
        latest = read_latest(s)
        log.warning("previous session %s did not stop cleanly; its last checkpoint: %s", s.name,
                    ", ".join(f"{k} #{v.get('seq')} ({v.get('t_utc')})" for k, v in latest.items()) or "none")
        marked.append(s)
    return marked


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# -- checkpoints -------------------------------------------------------------------------------
def read_latest(session_dir: Path) -> dict:
    try:
        return json.loads((Path(session_dir) / CHECKPOINT_DIR / LATEST).read_text())
    except (OSError, ValueError):
        return {}


def complete_lines(data: bytes) -> bytes:
    """The prefix of `data` up to its last newline (a writer may be mid-line)."""
    cut = data.rfind(b"\n")
    return data[: cut + 1] if cut >= 0 else b""


class Checkpointer:
    """Writes trajectory and map checkpoints of one session. Thread-safe: the trajectory is
    checkpointed by the service's heartbeat thread, the map by the mapper thread."""

    def __init__(self, session_dir: Path, keep: int = 2):
        self.dir = Path(session_dir) / CHECKPOINT_DIR
        self.dir.mkdir(parents=True, exist_ok=True)
        self.keep = max(1, keep)
        self._lock = threading.Lock()
        self._latest: dict = read_latest(session_dir)
        self._seq = {k: int(v.get("seq", 0)) for k, v in self._latest.items()}
        self._last_traj_sha = self._latest.get("trajectory", {}).get("sha256")

    def _publish(self, kind: str, path: Path, sha: str, **extra) -> None:
        """Name `path` in latest.json (called with the lock held) and prune old files."""
        self._latest[kind] = {"file": path.name, "sha256": sha, "seq": self._seq[kind],
                              "t_utc": utc_now().isoformat(timespec="milliseconds"), **extra}
        durable_write_json(self.dir / LATEST, self._latest)
        prefix, suffix = path.name.split("-", 1)[0], path.suffix
        old = sorted(self.dir.glob(f"{prefix}-*{suffix}"))
        for stale in old[: -self.keep]:
            stale.unlink(missing_ok=True)

    def trajectory(self, trajectory_txt: Path) -> bool:
        """Checkpoint the complete lines of a growing TUM file; False if nothing new."""
        try:
            data = complete_lines(Path(trajectory_txt).read_bytes())
        except FileNotFoundError:
            return False
        sha = sha256_bytes(data)
        with self._lock:
            if sha == self._last_traj_sha:
                return False
            self._seq["trajectory"] = self._seq.get("trajectory", 0) + 1
            path = self.dir / f"trajectory-{self._seq['trajectory']:08d}.txt"
            durable_write_bytes(path, data)
            poses = sum(1 for ln in data.splitlines() if ln.strip() and not ln.startswith(b"#"))
            self._publish("trajectory", path, sha, poses=poses)
            self._last_traj_sha = sha
        return True

    def map(self, save, **extra) -> Path:
        """Checkpoint a map: `save(path)` writes it (the mapper's own save, in its thread)."""
        with self._lock:
            self._seq["map"] = self._seq.get("map", 0) + 1
            path = self.dir / f"map-{self._seq['map']:08d}.ply"
        save(path)  # outside the lock: a map save takes a while, the trajectory must not wait
        fsync_file(path)
        fsync_dir(self.dir)
        sha = sha256_file(path)
        with self._lock:
            self._publish("map", path, sha, **extra)
        return path


def read_checkpoint(session_dir: Path) -> dict[str, Path]:
    """The newest checkpoint files of a session, verified against latest.json's sha256.

    -> {"trajectory": Path, "map": Path} (only the kinds that were checkpointed). Raises
    RgsEdgeError naming the file when one is missing or does not match its checksum.
    """
    latest = read_latest(session_dir)
    out = {}
    for kind, entry in latest.items():
        path = Path(session_dir) / CHECKPOINT_DIR / entry["file"]
        if not path.is_file():
            raise RgsEdgeError(f"{path}: named by {LATEST} but missing")
        if sha256_file(path) != entry["sha256"]:
            raise RgsEdgeError(f"{path}: sha256 does not match {LATEST} (corrupt checkpoint)")
        out[kind] = path
    return out
