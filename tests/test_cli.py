"""The CLI maps errors to exit codes: RgsEdgeError -> 2 with one line, success -> 0."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rgs_edge.cli import main
from rgs_edge.core.geometry import make_T, so3_exp
from rgs_edge.core.types import Pose
from rgs_edge.io.trajectory import write_tum_trajectory


def test_help_lists_every_command(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    for cmd in ("run", "demo", "synth", "eval", "bench", "profile", "report", "models", "service",
                "record", "doctor", "render", "eval-render", "view"):
        assert cmd in out


def test_missing_sequence_is_one_line_exit_2(tmp_path, capsys):
    rc = main(["run", "--source", f"tum:{tmp_path / 'nope'}", "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err[-1].startswith("rgs-edge: error:") and "nope" in err[-1]


def test_unknown_config_key_names_it(tmp_path, capsys):
    rc = main(["run", "--source", "synth:static", "--out", str(tmp_path / "o"), "--set", "tracker.bogus=1"])
    assert rc == 2
    assert "tracker.bogus" in capsys.readouterr().err


def test_eval_prints_ate_and_writes_json(tmp_path, capsys):
    ts = 100.0 + np.arange(60) / 30.0
    poses = [Pose(make_T(so3_exp([0, 0.01 * i, 0]), [0.01 * i, 0.1 * np.sin(i / 9), 0.05 * np.cos(i / 7)]))
             for i in range(60)]
    write_tum_trajectory(tmp_path / "gt.txt", ts, poses)
    write_tum_trajectory(tmp_path / "est.txt", ts, poses)
    rc = main(["eval", "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est.txt"),
               "--json", str(tmp_path / "r.json")])
    assert rc == 0
    assert "ATE RMSE" in capsys.readouterr().out
    assert (tmp_path / "r.json").is_file()


def test_console_script_entry_runs():
    r = subprocess.run([sys.executable, "-m", "rgs_edge.cli", "doctor"], capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    assert "diagnosis" in r.stdout


def test_eval_of_a_degenerate_trajectory_is_a_typed_error(tmp_path, capsys):
    ts = 100.0 + np.arange(30) / 30.0
    still = [Pose(np.eye(4)) for _ in ts]
    write_tum_trajectory(tmp_path / "gt.txt", ts, still)
    write_tum_trajectory(tmp_path / "est.txt", ts, still)
    rc = main(["eval", "--gt", str(tmp_path / "gt.txt"), "--est", str(tmp_path / "est.txt")])
    assert rc == 2
    assert "align" in capsys.readouterr().err


def _gt_est(tmp_path):
    from tests.eval.test_trajectory_metrics import _traj, _write_tum

    ts, Ts, _ = _traj(n=60)
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    _write_tum(tmp_path / "est.txt", ts, Ts)
    return tmp_path / "gt.txt", tmp_path / "est.txt"


@pytest.mark.parametrize("flag", ["--plot", "--json"])
def test_eval_output_in_an_unwritable_place_prints_the_figures_then_one_line(tmp_path, capsys, flag):
    """The ATE is printed before the plot/JSON is written; an unwritable target is exit 2 and one
    line naming it (a file where a folder is needed: works as root too)."""
    gt, est = _gt_est(tmp_path)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    target = blocker / ("p.png" if flag == "--plot" else "r.json")
    rc = main(["eval", "--gt", str(gt), "--est", str(est), flag, str(target)])
    out, err = capsys.readouterr()
    assert rc == 2 and "ATE RMSE" in out
    assert err.count("\n") == 1 and str(blocker) in err and "Traceback" not in err


@pytest.mark.parametrize("flag", ["--plot", "--json"])
def test_eval_output_on_a_read_only_mount(tmp_path, capsys, flag):
    from tests.mounts import tmpfs

    gt, est = _gt_est(tmp_path)
    with tmpfs(tmp_path / "ro", 64, read_only=True) as ro:
        target = ro / ("p.png" if flag == "--plot" else "r.json")
        rc = main(["eval", "--gt", str(gt), "--est", str(est), flag, str(target)])
    out, err = capsys.readouterr()
    assert rc == 2 and "ATE RMSE" in out and str(target) in err and "read-only" in err
    assert err.count("\n") == 1 and "Traceback" not in err


# -- `rgs-edge run`: bad input, faults and the OUT policy, each one line and its exit code --------
@pytest.fixture(scope="module")
def small_seq(tmp_path_factory):
    from rgs_edge.sources.synth import generate

    return generate("static", tmp_path_factory.mktemp("seq"), n_frames=100, seed=7, width=160, height=120)


def _run(out, seq, *extra):
    return main(["run", "--source", f"tum:{seq}", "--out", str(out), "--no-progress",
                 "--set", "perception.detector=none", "--set", "profiling.plots=false",
                 "--set", "mapper.enabled=false", "--set", "restoration.enabled=false", *extra])


def _one_line(err):
    return err.count("\n") == 1 and "Traceback" not in err


def test_run_on_a_small_full_tmpfs_keeps_the_trajectory(tmp_path, small_seq, capsys):
    """OUT on a 300 kB tmpfs: the run stops with exit 2 and one line naming the path and the
    free space; trajectory.txt parses with every pose written; run.json `failed` with the reason."""
    from tests.mounts import tmpfs

    with tmpfs(tmp_path / "mnt", 300) as mnt:
        rc = _run(mnt / "run", small_seq, "--set", "profiling.sample_period_s=0.05")
        out, err = capsys.readouterr()
        assert rc == 2 and _one_line(err) and "No space left" in err and "free space" in err
        info = json.loads((mnt / "run" / "run.json").read_text())
        assert info["status"] == "failed" and "No space left" in info["error"]["message"]
        rows = [ln for ln in (mnt / "run" / "trajectory.txt").read_text().splitlines() if not ln.startswith("#")]
        assert rows and len(rows) == info["counts"]["poses_written"]
        from rgs_edge.io.trajectory import read_tum_trajectory

        read_tum_trajectory(mnt / "run" / "trajectory.txt")
        assert not [p for p in (mnt / "run").iterdir() if p.name.endswith(".tmp")]


def test_run_into_a_read_only_mount_or_a_file_is_one_line(tmp_path, small_seq, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert _run(f, small_seq) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and str(f) in err and "not a folder" in err
    from tests.mounts import tmpfs

    with tmpfs(tmp_path / "ro", 64, read_only=True) as ro:
        assert _run(ro / "run", small_seq) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "read-only" in err


def test_run_refuses_an_out_holding_another_run_unless_overwrite(tmp_path, small_seq, capsys):
    out = tmp_path / "out"
    assert _run(out, small_seq, "--max-frames", "10", "--save-masks") == 0
    (out / "eval.json").write_text("{}")  # what `demo` or a user added beside it
    capsys.readouterr()
    assert _run(out, small_seq, "--max-frames", "5") == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "holds another run" in err and "--overwrite" in err
    assert _run(out, small_seq, "--max-frames", "5", "--overwrite") == 0
    assert not (out / "eval.json").exists() and not (out / "masks").exists()
    assert json.loads((out / "run.json").read_text())["counts"]["frames_read"] == 5


def test_two_runs_never_share_an_out(tmp_path, small_seq, capsys):
    from rgs_edge.io.outdir import OutDir

    with OutDir(tmp_path / "out"):  # another run holds it
        assert _run(tmp_path / "out", small_seq, "--max-frames", "3") == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "another rgs-edge process" in err


def test_masks_matching_no_frame_is_one_line(tmp_path, small_seq, capsys):
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "frame_0001.png").write_bytes(b"x")
    assert main(["run", "--source", f"tum:{small_seq}", "--out", str(tmp_path / "o"), "--no-progress",
                 "--masks", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "no mask matches" in err and ".png'" in err


def test_out_of_range_config_is_one_line(tmp_path, small_seq, capsys):
    assert _run(tmp_path / "o", small_seq, "--set", "tracker.keyframe.rho=-5") == 2
    err = capsys.readouterr().err
    assert _one_line(err) and "tracker.keyframe.rho" in err and "[0, 1]" in err


@pytest.mark.parametrize("raise_what, code", [("bug", 1), ("input", 2)])
def test_stage_bug_exits_1_with_traceback_in_run_json(tmp_path, small_seq, capsys, caplog, monkeypatch, raise_what,
                                                      code):
    """A ValueError from deep inside a stage is a bug: exit 1, one line naming stage, frame and
    where the traceback is; the traceback is in run.json. A stage's RgsEdgeError stays exit 2."""
    from rgs_edge.errors import ShapeError
    from rgs_edge.tracking.orb_tracker import OrbTracker

    track = OrbTracker.track

    def failing(self, frame, mask):
        if frame.frame_id == 4:
            raise ValueError("array must not contain infs or NaNs") if raise_what == "bug" else \
                ShapeError("frame 4: bad shape")
        return track(self, frame, mask)
    monkeypatch.setattr(OrbTracker, "track", failing)
    assert _run(tmp_path / "o", small_seq) == code
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert "stage 'tracker' failed at frame 4" in last and "Traceback" not in last
    info = json.loads((tmp_path / "o" / "run.json").read_text())
    assert info["status"] == "failed" and info["error"]["stage"] == "tracker" and info["error"]["frame_id"] == 4
    if raise_what == "bug":
        assert "(a bug" in last and str(tmp_path / "o" / "run.json") in last
        assert info["error"]["bug"] and "ValueError" in info["error"]["traceback"] and "in failing" in info["error"]["traceback"]
        assert any(r.levelname == "ERROR" and "Traceback" in r.getMessage() for r in caplog.records)
    else:
        assert not info["error"]["bug"]


def test_bench_takes_the_generator_options_and_prints_its_figures(tmp_path, capsys):
    rc = main(["bench", "pipeline", "--frames", "6", "--seed", "3", "--width", "160", "--height", "120",
               "--runs", "off", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "(6 frames)" in out and "static-6-3-160x120" in out
    assert (tmp_path / "pipeline" / "bench_pipeline.json").is_file()


@pytest.mark.parametrize("argv,seed", [(["--set", "source.synth_seed=5"], 5), (["--seed", "4", "--set", "source.synth_seed=5"], 4),
                                       ([], 0)])
def test_bench_seed_from_the_synth_seed_key(tmp_path, monkeypatch, capsys, argv, seed):
    """`--set source.synth_seed=S` picks the generated sequence's seed (as it does for a synth:
    source of `rgs-edge run`); --seed wins over it."""
    import rgs_edge.eval.bench.pipeline as bp

    seen = {}
    monkeypatch.setattr(bp, "bench_pipeline", lambda cfg, out, source=None, gen=None, **kw: seen.setdefault("gen", gen))
    monkeypatch.setattr(bp, "format_pipeline", lambda res: "ok")
    assert main(["bench", "pipeline", "--source", "synth:people", "--frames", "8", "--out", str(tmp_path)] + argv) == 0
    assert seen["gen"].seed == seed and seen["gen"].frames == 8


def test_bench_with_a_source_it_cannot_score_is_exit_2(tmp_path, capsys):
    rc = main(["bench", "ablation", "--source", "oakd", "--out", str(tmp_path)])
    assert rc == 2 and "tum:DIR or bonn:DIR" in capsys.readouterr().err


def test_bench_repeat_is_passed_to_bench_pipeline_and_refused_elsewhere(tmp_path, monkeypatch, capsys):
    import rgs_edge.eval.bench.pipeline as bp

    seen = {}
    monkeypatch.setattr(bp, "bench_pipeline", lambda cfg, out, source=None, gen=None, **kw: seen.update(kw))
    monkeypatch.setattr(bp, "format_pipeline", lambda res: "ok")
    assert main(["bench", "pipeline", "--repeat", "3", "--runs", "off", "--out", str(tmp_path)]) == 0
    assert seen["repeat"] == 3 and seen["runs"] == ("off",)
    rc = main(["bench", "tracker", "--repeat", "2", "--out", str(tmp_path)])
    assert rc == 2 and "--repeat is an option of bench pipeline only" in capsys.readouterr().err


def test_bench_against_is_bench_trackers_option_only(tmp_path, capsys):
    rc = main(["bench", "pipeline", "--against", "HEAD", "--out", str(tmp_path)])
    assert rc == 2 and "--against is an option of bench tracker only" in capsys.readouterr().err
