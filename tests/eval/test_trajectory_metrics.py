import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rgs_edge.core.geometry import make_T, rotmat_to_quat_wxyz, so3_exp
from rgs_edge.errors import SourceError
from rgs_edge.eval.trajectory_metrics import evaluate_trajectory


def _write_tum(path, ts, Ts):
    with open(path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, T in zip(ts, Ts):
            w, x, y, z = rotmat_to_quat_wxyz(T[:3, :3])
            tx, ty, tz = T[:3, 3]
            f.write(f"{t:.6f} {tx:.6f} {ty:.6f} {tz:.6f} {x:.6f} {y:.6f} {z:.6f} {w:.6f}\n")


def _traj(n=120, seed=0):
    rng = np.random.default_rng(seed)
    ts = 1000.0 + np.arange(n) / 30.0
    Ts = [make_T(so3_exp([0.1 * np.sin(i / 20), 0.05 * i / n, 0.0]),
                 [0.5 * np.sin(i / 15), 0.3 * np.cos(i / 25), 0.01 * i]) for i in range(n)]
    return ts, Ts, rng


def test_rigidly_moved_estimate_has_zero_ate(tmp_path):
    ts, Ts, _ = _traj()
    G = make_T(so3_exp([0.3, -0.2, 1.0]), [1.0, 2.0, -0.5])
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    _write_tum(tmp_path / "est.txt", ts + 0.005, [G @ T for T in Ts])  # within t_max_diff
    r = evaluate_trajectory(tmp_path / "gt.txt", tmp_path / "est.txt")
    assert r.rmse_cm < 0.01
    assert r.n_matched == len(ts)


def test_known_noise_gives_known_ate(tmp_path):
    ts, Ts, rng = _traj(n=400)
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    noisy = []
    for T in Ts:
        T2 = T.copy()
        T2[:3, 3] += rng.normal(scale=0.01, size=3)  # 1 cm per axis -> ~1.73 cm RMSE
        noisy.append(T2)
    _write_tum(tmp_path / "est.txt", ts, noisy)
    r = evaluate_trajectory(tmp_path / "gt.txt", tmp_path / "est.txt", plot_png=tmp_path / "p.png")
    assert 1.5 < r.rmse_cm < 1.95
    assert (tmp_path / "p.png").stat().st_size > 1000
    assert r.rpe_delta_frames == 30


def test_missing_file_is_typed_error(tmp_path):
    with pytest.raises(SourceError, match="does not exist"):
        evaluate_trajectory(tmp_path / "nope.txt", tmp_path / "nope2.txt")


EVO_APE = shutil.which("evo_ape", path=str(Path(sys.executable).parent)) or shutil.which("evo_ape")


@pytest.mark.skipif(EVO_APE is None, reason="evo_ape CLI not installed")
def test_agrees_with_evo_ape_cli(tmp_path):
    ts, Ts, rng = _traj(n=200, seed=3)
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    est = []
    for T in Ts:
        T2 = T.copy()
        T2[:3, 3] += rng.normal(scale=0.02, size=3)
        est.append(make_T(so3_exp([0.01, 0.02, 0.0]), [0.1, 0, 0]) @ T2)
    _write_tum(tmp_path / "est.txt", ts + 0.003, est)
    zip_path = tmp_path / "res.zip"
    subprocess.run([EVO_APE, "tum", str(tmp_path / "gt.txt"), str(tmp_path / "est.txt"), "-a",
                    "--t_max_diff", "0.02", "--save_results", str(zip_path), "--no_warnings"],
                   check=True, capture_output=True)
    import zipfile

    with zipfile.ZipFile(zip_path) as z:
        stats = json.loads(z.read("stats.json"))
    r = evaluate_trajectory(tmp_path / "gt.txt", tmp_path / "est.txt")
    assert abs(r.rmse_cm - stats["rmse"] * 100) < 1e-4
    assert abs(r.mean_cm - stats["mean"] * 100) < 1e-4


@pytest.mark.parametrize("case, expect", [
    ("nan_timestamp_gt", r"gt\.txt:3: NaN/inf"),
    ("empty_est", r"estimated trajectory: .*est\.txt: no pose lines"),
    ("seven_columns_est", r"est\.txt:4: expected 8 values"),
    ("inf_quaternion_est", r"est\.txt:2: NaN/inf"),
])
def test_bad_trajectory_lines_are_named(tmp_path, case, expect):
    """eval: one NaN timestamp used to read as 'no matching timestamps, same clock?', an empty
    estimate as 'must have 8 entries per row', a 7-column line had no line number and -Inf in a
    quaternion was accepted with a numpy warning."""
    ts, Ts, _ = _traj(n=20)
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    _write_tum(tmp_path / "est.txt", ts, Ts)
    gt, est = tmp_path / "gt.txt", tmp_path / "est.txt"
    if case == "nan_timestamp_gt":
        lines = gt.read_text().splitlines()
        lines[2] = "nan " + lines[2].split(" ", 1)[1]
        gt.write_text("\n".join(lines) + "\n")
    elif case == "empty_est":
        est.write_text("")
    elif case == "seven_columns_est":
        lines = est.read_text().splitlines()
        lines[3] = " ".join(lines[3].split()[:7])
        est.write_text("\n".join(lines) + "\n")
    else:
        lines = est.read_text().splitlines()
        f = lines[1].split()
        f[5] = "-inf"
        lines[1] = " ".join(f)
        est.write_text("\n".join(lines) + "\n")
    with pytest.raises(SourceError, match=expect):
        evaluate_trajectory(gt, est)


def test_poses_in_memory_give_the_files_figures_and_use_the_eval_window(tmp_path):
    from rgs_edge.errors import ShapeError
    from rgs_edge.eval.trajectory_metrics import DEFAULT_T_MAX_DIFF_S, evaluate_poses

    ts, Ts, rng = _traj()
    noisy = [T.copy() for T in Ts]
    for T in noisy:
        T[:3, 3] += rng.normal(0, 0.01, 3)
    t_est = ts + 0.015  # inside 0.02 s (the `rgs-edge eval` window), outside 0.01 s
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    _write_tum(tmp_path / "est.txt", t_est, noisy)
    files = evaluate_trajectory(tmp_path / "gt.txt", tmp_path / "est.txt")
    mem = evaluate_poses(ts, np.stack(Ts), t_est, np.stack(noisy))
    assert DEFAULT_T_MAX_DIFF_S == 0.02 and mem.n_matched == files.n_matched == len(ts)
    assert mem.rmse_cm == pytest.approx(files.rmse_cm, abs=1e-3)  # the files round to 1e-6 m
    with pytest.raises(Exception, match="0.01 s"):
        evaluate_poses(ts, np.stack(Ts), t_est, np.stack(noisy), t_max_diff_s=0.01)
    with pytest.raises(ShapeError, match=r"\(N,4,4\)"):
        evaluate_poses(ts, np.stack(Ts)[:, :3], t_est, np.stack(noisy))


def test_frame_errors_are_the_aligned_per_pose_errors_of_the_ate(tmp_path):
    from rgs_edge.eval.trajectory_metrics import frame_errors_cm

    ts, Ts, rng = _traj()
    G = make_T(so3_exp([0.1, 0.2, -0.3]), [0.5, -1.0, 0.2])
    est = [G @ T for T in Ts]
    est[40] = est[40] @ make_T(np.eye(3), [0.06, 0.0, 0.0])  # one frame 6 cm off
    _write_tum(tmp_path / "gt.txt", ts, Ts)
    _write_tum(tmp_path / "est.txt", ts, est)
    t_s, err = frame_errors_cm(tmp_path / "gt.txt", tmp_path / "est.txt")
    r = evaluate_trajectory(tmp_path / "gt.txt", tmp_path / "est.txt")
    assert t_s.shape == err.shape == (len(ts),)
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(r.rmse_cm, rel=1e-9)
    assert err.max() == pytest.approx(r.max_cm, rel=1e-9)
    assert int(np.argmax(err)) == 40 and t_s[40] == pytest.approx(ts[40], abs=1e-6)
