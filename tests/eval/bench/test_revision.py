"""`bench tracker --against REV`: an earlier revision's code runs in a subprocess and is scored here."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from rgs_edge.config import load_config
from rgs_edge.errors import BenchError
from rgs_edge.eval.bench import revision
from rgs_edge.eval.bench.common import run_and_score
from rgs_edge.eval.bench.revision import check_imports_from, export_revision, run_at_revision
from rgs_edge.eval.bench.tracker import DEFAULT_SETS
from tests.eval.bench.conftest import GEN

REPO = Path(__file__).resolve().parents[3]


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], check=True, capture_output=True, text=True).stdout


@pytest.fixture(scope="module")
def head_export(tmp_path_factory):
    try:
        _git("rev-parse", "HEAD")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return export_revision("HEAD", tmp_path_factory.mktemp("rev"))


def test_export_holds_the_revisions_files_and_imports_them(head_export):
    sha, src = head_export
    assert sha == _git("rev-parse", "HEAD").strip()
    for path in ("rgs_edge/cli.py", "profiles/cpu.yaml", "models/manifest.yaml"):
        assert (src / path).read_text() == _git("show", f"HEAD:{path}"), path
    check_imports_from(src)  # raises when this checkout's package would be imported instead
    # exported once: a second call reuses the folder
    assert export_revision(sha[:12], src.parents[1]) == (sha, src)


def test_a_revision_that_is_not_a_commit_is_a_typed_error(tmp_path, head_export):
    with pytest.raises(BenchError, match="no-such-rev.*not a commit"):
        export_revision("no-such-rev", tmp_path)


def test_outside_a_git_checkout_is_a_typed_error(tmp_path, monkeypatch):
    monkeypatch.setattr(revision, "__file__", str(tmp_path / "a" / "b" / "c" / "revision.py"))
    with pytest.raises(BenchError, match="not a git checkout"):
        revision.project_repo()


def test_the_copy_must_import_its_own_code(tmp_path):
    (tmp_path / "rgs_edge").mkdir()  # no __init__: Python falls through to this checkout's package
    with pytest.raises(BenchError, match="must import its own copy"):
        check_imports_from(tmp_path)


def test_run_at_head_is_scored_like_a_run_in_this_process(golden_root, head_export, tmp_path):
    _, src = head_export
    seq = golden_root / GEN.with_variant("people").slug
    got = run_at_revision(src, seq, tmp_path / "at_head")
    assert got.n_matched == GEN.frames and got.frames_lost == 0
    assert got.masks is not None and got.masks.frames_scored == GEN.frames
    assert 0.0 < got.masks.recall_pooled <= 1.0
    # With nothing uncommitted, the export is this code: the same run, the same figures.
    dirty = _git("status", "--porcelain", "--", "rgs_edge", "profiles", "models").strip()
    if dirty:
        pytest.skip(f"uncommitted changes, HEAD's code is not this process's: {dirty.splitlines()[0]}")
    here = run_and_score(load_config("cpu", DEFAULT_SETS), seq, tmp_path / "here", None)
    assert got.ate_rmse_cm == pytest.approx(here.ate_rmse_cm, rel=1e-9)
    assert got.keyframes == here.keyframes
    assert got.masks.recall_pooled == pytest.approx(here.masks.recall_pooled, rel=1e-9)
    assert got.masks.static_masked_fraction == pytest.approx(here.masks.static_masked_fraction, rel=1e-9)
