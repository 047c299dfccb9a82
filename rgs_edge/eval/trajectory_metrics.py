"""ATE and RPE through evo's API, the way `evo_ape tum GT EST -a --t_max_diff 0.02` computes them.

Both trajectories are TUM files (T_wc per line). The estimate is associated to the ground truth
by nearest timestamp within `t_max_diff_s`, aligned with SE(3) Umeyama (no scale) and the
translation error is reported in centimetres. RPE is over 1 s: evo's RPE takes deltas in frames,
metres or degrees, not seconds, so 1 s is converted to frames at the associated trajectory's
median frame interval (the same thing TUM's evaluate_rpe.py approximates at 30 Hz).
"""

from __future__ import annotations

import copy
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rgs_edge.errors import RgsEdgeError, ShapeError, SourceError

log = logging.getLogger(__name__)

# Association window of `rgs-edge eval` and of every benchmark (evo_ape --t_max_diff 0.02).
DEFAULT_T_MAX_DIFF_S = 0.02


@dataclass(frozen=True, slots=True)
class AteResult:
    rmse_cm: float
    mean_cm: float
    median_cm: float
    std_cm: float
    max_cm: float
    n_matched: int
    n_estimated: int
    rpe_trans_rmse_cm: float | None  # RPE over 1 s, translation part
    rpe_rot_rmse_deg: float | None
    rpe_delta_frames: int | None

    def to_dict(self) -> dict:
        return asdict(self)


def _read(path: Path, what: str):
    """evo's trajectory of a TUM file, checked line by line first by the package's own reader
    (io/trajectory.py), so a bad file is one SourceError naming the file and the line: a column
    count, a NaN/inf (timestamp, position or quaternion), a zero quaternion, no pose at all."""
    from evo.tools import file_interface

    from rgs_edge.io.trajectory import read_tum_trajectory

    path = Path(path)
    if not path.is_file():
        raise SourceError(f"{what} trajectory '{path}' does not exist")
    try:
        read_tum_trajectory(path)
    except SourceError as e:
        raise SourceError(f"{what} trajectory: {e}") from e
    try:
        traj = file_interface.read_tum_trajectory_file(str(path))
    except Exception as e:  # evo raises its own FileInterfaceException and ValueErrors
        raise SourceError(f"{what} trajectory '{path}' is not a valid TUM file: {e}") from e
    if traj.num_poses == 0:
        raise SourceError(f"{what} trajectory '{path}' has no poses")
    return traj


def evaluate_trajectory(gt_path: Path, est_path: Path, t_max_diff_s: float = DEFAULT_T_MAX_DIFF_S,
                        rpe_delta_s: float = 1.0, plot_png: Path | None = None) -> AteResult:
    """ATE (cm) after SE(3) Umeyama alignment and RPE over `rpe_delta_s`; optional plot PNG
    (written after the figures are computed; OutputError when it cannot be written)."""
    res, ref, est_aligned = evaluate_aligned(gt_path, est_path, t_max_diff_s, rpe_delta_s)
    if plot_png is not None:
        plot_trajectories(ref, est_aligned, Path(plot_png), res.rmse_cm)
    return res


def evaluate_aligned(gt_path: Path, est_path: Path, t_max_diff_s: float = DEFAULT_T_MAX_DIFF_S,
                     rpe_delta_s: float = 1.0):
    """-> (AteResult, associated ground truth, SE(3)-aligned estimate) (evo trajectories)."""
    return _evaluate(_read(gt_path, "ground-truth"), _read(est_path, "estimated"), str(gt_path),
                     str(est_path), t_max_diff_s, rpe_delta_s)


def frame_errors_cm(gt_path: Path, est_path: Path,
                    t_max_diff_s: float = DEFAULT_T_MAX_DIFF_S) -> tuple[np.ndarray, np.ndarray]:
    """Per associated pose of the estimate: (timestamps s (N,), translation error cm (N,)) after
    the SE(3) alignment of evaluate_trajectory (their RMSE is its ATE RMSE, their max its max)."""
    _, ref, est_aligned = evaluate_aligned(gt_path, est_path, t_max_diff_s)
    err = np.linalg.norm(ref.positions_xyz - est_aligned.positions_xyz, axis=1) * 100.0
    return np.asarray(est_aligned.timestamps, np.float64), err


def evaluate_poses(t_gt_s: np.ndarray, T_wc_gt: np.ndarray, t_est_s: np.ndarray, T_wc_est: np.ndarray,
                   t_max_diff_s: float = DEFAULT_T_MAX_DIFF_S, rpe_delta_s: float = 1.0) -> AteResult:
    """The same figures as evaluate_trajectory for trajectories in memory.

    t_gt_s (N,), T_wc_gt (N,4,4), t_est_s (M,), T_wc_est (M,4,4): timestamps in seconds, camera-to-world.
    """
    from evo.core.trajectory import PoseTrajectory3D

    for name, t, T in (("ground truth", t_gt_s, T_wc_gt), ("estimate", t_est_s, T_wc_est)):
        t, T = np.asarray(t, float), np.asarray(T, float)
        if t.ndim != 1 or T.shape != (t.size, 4, 4):
            raise ShapeError(f"evaluate_poses: {name} needs t (N,) and T_wc (N,4,4), got {t.shape} and {T.shape}")
        if t.size == 0:
            raise SourceError(f"evaluate_poses: the {name} trajectory has no poses")
    ref = PoseTrajectory3D(poses_se3=list(np.asarray(T_wc_gt, float)), timestamps=np.asarray(t_gt_s, float))
    est = PoseTrajectory3D(poses_se3=list(np.asarray(T_wc_est, float)), timestamps=np.asarray(t_est_s, float))
    return _evaluate(ref, est, "ground truth", "estimate", t_max_diff_s, rpe_delta_s)[0]


def _evaluate(traj_ref, traj_est, gt_name: str, est_name: str, t_max_diff_s: float, rpe_delta_s: float):
    from evo.core import metrics, sync
    from evo.core.units import Unit

    n_est = traj_est.num_poses
    try:
        ref, est = sync.associate_trajectories(traj_ref, traj_est, max_diff=t_max_diff_s)
    except Exception as e:
        raise RgsEdgeError(f"cannot associate '{est_name}' with '{gt_name}' within "
                           f"{t_max_diff_s} s: {e} (are both in seconds, same clock?)") from e
    if est.num_poses < 3:
        raise RgsEdgeError(f"only {est.num_poses} poses of '{est_name}' match '{gt_name}' within "
                           f"{t_max_diff_s} s: need at least 3 to align")
    from evo.core.geometry import GeometryException

    est_aligned = copy.deepcopy(est)
    try:
        est_aligned.align(ref, correct_scale=False)
    except GeometryException as e:
        raise RgsEdgeError(f"cannot SE(3)-align '{est_name}' to '{gt_name}': {e} (a trajectory that "
                           "does not move, or moves along one line only, has no unique alignment)") from e
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est_aligned))
    s = ape.get_all_statistics()

    rpe_t = rpe_r = None
    dt = float(np.median(np.diff(est.timestamps))) if est.num_poses > 1 else 0.0
    delta = int(round(rpe_delta_s / dt)) if dt > 0 else 0
    if 0 < delta < est.num_poses:
        rpe_tm = metrics.RPE(metrics.PoseRelation.translation_part, delta=delta,
                             delta_unit=Unit.frames, all_pairs=False)
        rpe_tm.process_data((ref, est))
        rpe_rm = metrics.RPE(metrics.PoseRelation.rotation_angle_deg, delta=delta,
                             delta_unit=Unit.frames, all_pairs=False)
        rpe_rm.process_data((ref, est))
        rpe_t = float(rpe_tm.get_statistic(metrics.StatisticsType.rmse)) * 100.0
        rpe_r = float(rpe_rm.get_statistic(metrics.StatisticsType.rmse))
    else:
        delta = None

    return AteResult(
        rmse_cm=s["rmse"] * 100.0, mean_cm=s["mean"] * 100.0, median_cm=s["median"] * 100.0,
        std_cm=s["std"] * 100.0, max_cm=s["max"] * 100.0, n_matched=est.num_poses,
        n_estimated=n_est, rpe_trans_rmse_cm=rpe_t, rpe_rot_rmse_deg=rpe_r, rpe_delta_frames=delta,
    ), ref, est_aligned


def plot_trajectories(ref, est_aligned, png: Path, rmse_cm: float) -> None:
    """Top view (x-y) and x-z of the aligned estimate over the ground truth, error-coloured."""
    import io
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rgs_edge.io.atomic import atomic_write_bytes

    png = Path(png)
    if not png.parent.is_dir():
        try:
            png.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            from rgs_edge.io.atomic import output_error

            raise output_error(png, e, "cannot create the plot's folder") from e
    err_cm = np.linalg.norm(ref.positions_xyz - est_aligned.positions_xyz, axis=1) * 100.0
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j, name) in zip(axes, [(0, 1, "x-y"), (0, 2, "x-z")]):
        ax.plot(ref.positions_xyz[:, i], ref.positions_xyz[:, j], "k--", lw=1, label="ground truth")
        sc = ax.scatter(est_aligned.positions_xyz[:, i], est_aligned.positions_xyz[:, j], c=err_cm,
                        s=4, cmap="viridis", label="estimate (SE(3)-aligned)")
        ax.set_xlabel("xyz"[i] + " [m]")
        ax.set_ylabel("xyz"[j] + " [m]")
        ax.set_title(name)
        ax.axis("equal")
        ax.legend(loc="best", fontsize=8)
    fig.colorbar(sc, ax=axes, label="translation error [cm]")
    fig.suptitle(f"ATE RMSE {rmse_cm:.2f} cm ({ref.num_poses} poses)")
    buf = io.BytesIO()
    with warnings.catch_warnings():  # layout/legend chatter is not the user's business
        warnings.simplefilter("ignore")
        fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(png, buf.getvalue())


def format_result(r: AteResult) -> str:
    lines = [
        f"ATE RMSE   {r.rmse_cm:9.4f} cm",
        f"ATE mean   {r.mean_cm:9.4f} cm",
        f"ATE median {r.median_cm:9.4f} cm",
        f"ATE SD     {r.std_cm:9.4f} cm",
        f"ATE max    {r.max_cm:9.4f} cm",
        f"matched    {r.n_matched} of {r.n_estimated} estimated poses",
    ]
    if r.rpe_trans_rmse_cm is not None:
        lines.append(f"RPE (1 s, {r.rpe_delta_frames} frames) trans RMSE {r.rpe_trans_rmse_cm:.4f} cm, "
                     f"rot RMSE {r.rpe_rot_rmse_deg:.4f} deg")
    return "\n".join(lines)
