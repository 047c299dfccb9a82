"""A sequence tracked by an earlier revision's code and CPU profile, scored by this revision's
metrics: the "no worse than before" rows of `rgs-edge bench tracker --against REV`.

The revision's files are exported from the project's git repository (`git archive`, nothing
registered in the repository) into the benchmark folder, and its own `rgs-edge run` is started
in a subprocess with that copy first on PYTHONPATH and as working directory, so its code, its
profiles/ and its models/ run, with this environment's packages. Its trajectory and saved masks
are scored here with the same functions as the current rows (common.score_run), so a metric that
changed since then cannot make the comparison unfair.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

from rgs_edge.errors import BenchError
from rgs_edge.eval.bench.common import RunScore, score_run

# The tracking-alone rows of bench tracker: no mapping, no restoration (keys every revision has).
_RUN_SETS = ("mapper.enabled=false", "restoration.enabled=false")


def project_repo() -> Path:
    """The git work tree this package was imported from (BenchError when it is an installed copy)."""
    root = Path(__file__).resolve().parents[3]
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], check=True,
                             capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError) as e:
        raise BenchError(f"bench tracker --against: {root} is not a git checkout of rgs-edge "
                         f"({e}); run it from a clone of the repository") from e
    return Path(top)


def export_revision(rev: str, dest_root: Path) -> tuple[str, Path]:
    """`rev` (any git revision) -> (its full commit id, the folder its files were exported to,
    dest_root/<short id>/src; reused when it is there already)."""
    repo = project_repo()
    try:
        sha = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", f"{rev}^{{commit}}"],
                             check=True, capture_output=True, text=True).stdout.strip()
    except subprocess.CalledProcessError as e:
        raise BenchError(f"bench tracker --against {rev}: not a commit of {repo} "
                         f"({e.stderr.strip()}); give a commit id, tag or branch") from e
    src = Path(dest_root) / sha[:10] / "src"
    if (src / "rgs_edge" / "cli.py").is_file():
        return sha, src
    if src.exists():
        shutil.rmtree(src)
    src.mkdir(parents=True)
    tar = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", sha], check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(src, filter="data")
    return sha, src


def _env(src: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(src) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def check_imports_from(src: Path) -> None:
    """The subprocess must import the exported code, not this checkout (an editable install's
    finder could win over PYTHONPATH): BenchError naming both paths otherwise."""
    got = subprocess.run([sys.executable, "-c", "import rgs_edge; print(rgs_edge.__file__)"], cwd=src,
                         env=_env(src), capture_output=True, text=True)
    path = Path(got.stdout.strip() or "?").resolve()
    if got.returncode != 0 or not path.is_relative_to(src.resolve()):
        raise BenchError(f"bench tracker --against: the exported revision in {src} imports rgs_edge from "
                         f"{path} ({got.stderr.strip()[-300:]}); it must import its own copy")


def run_at_revision(src: Path, seq: Path, out: Path, profile: str = "cpu") -> RunScore:
    """The revision exported to `src` tracks TUM-layout `seq` into `out` with its own `profile`
    (mapping and restoration off, its masks saved) -> the run scored by this revision's metrics."""
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)  # a benchmark's own scratch; the old CLI may refuse a used folder
    cmd = [sys.executable, "-m", "rgs_edge.cli", "run", "--source", f"tum:{Path(seq).resolve()}",
           "--out", str(out.resolve()), "--profile", profile, "--save-masks", "--no-progress"]
    for s in _RUN_SETS:
        cmd += ["--set", s]
    got = subprocess.run(cmd, cwd=src, env=_env(src), capture_output=True, text=True)
    if got.returncode != 0:
        raise BenchError(f"bench tracker --against: the revision in {src} failed on {seq} "
                         f"(exit {got.returncode}): {got.stderr.strip()[-600:]}")
    return score_run(Path(seq), out, f"revision {src.parent.name}")
