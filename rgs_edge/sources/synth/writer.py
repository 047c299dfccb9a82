"""TUM RGB-D layout on disk: text files with TUM's headers, PNGs, calibration.yaml.

Formats converted only here: RGB -> BGR for cv2, metres -> 16-bit 5000/m, wxyz -> xyzw.
Every file goes through the atomic writer (io/atomic.py): complete or absent.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from rgs_edge.core.geometry import rotmat_to_quat_wxyz
from rgs_edge.core.types import Intrinsics
from rgs_edge.io.atomic import atomic_write_text
from rgs_edge.io.images import write_png

DEPTH_SCALE = 5000.0  # TUM: 16-bit depth PNG units per metre
_PNG_COMPRESSION = 1  # fast; files stay lossless


def ts_str(t_s: float) -> str:
    """TUM image timestamp string (also the file stem and Frame.name)."""
    return f"{t_s:.6f}"


def _imwrite(path: Path, img: np.ndarray) -> None:
    write_png(path, img, _PNG_COMPRESSION)  # atomic (io/atomic.py); a full disk: OutputError


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    _imwrite(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))  # RGB in memory, BGR on disk (cv2)


def write_depth(path: Path, depth_m: np.ndarray) -> None:
    raw = np.clip(np.round(depth_m * DEPTH_SCALE), 0, 65535).astype(np.uint16)
    _imwrite(path, raw)


def write_mask(path: Path, dynamic: np.ndarray) -> None:
    _imwrite(path, np.where(dynamic, 255, 0).astype(np.uint8))


def write_image_list(path: Path, folder: str, bag: str, stamps: list[str]) -> None:
    """rgb.txt / depth.txt with TUM's three-line header."""
    title = {"rgb": "color images", "depth": "depth maps"}[folder]
    lines = [f"# {title}", f"# file: '{bag}'", "# timestamp filename"]
    lines += [f"{s} {folder}/{s}.png" for s in stamps]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_associations(path: Path, rgb_stamps: list[str], depth_stamps: list[str]) -> None:
    """associate.py output, as ORB-SLAM's examples use: `rgb_ts rgb/x.png depth_ts depth/y.png`."""
    atomic_write_text(path, "".join(f"{r} rgb/{r}.png {d} depth/{d}.png\n" for r, d in zip(rgb_stamps, depth_stamps)))


def write_groundtruth(path: Path, bag: str, t_s: np.ndarray, T_wc: list[np.ndarray]) -> None:
    """groundtruth.txt: `timestamp tx ty tz qx qy qz qw` (T_wc, camera OpenCV axes).

    TUM's mocap file prints 4 decimals; 6 are written here so the ground truth is exact to the
    micrometre and the quaternions are unit to 1e-6 (readers parse floats either way)."""
    lines = ["# ground truth trajectory", f"# file: '{bag}'", "# timestamp tx ty tz qx qy qz qw"]
    for t, T in zip(t_s, T_wc):
        w, x, y, z = rotmat_to_quat_wxyz(T[:3, :3])  # internal wxyz -> TUM xyzw below
        tx, ty, tz = T[:3, 3]
        lines.append(f"{t:.4f} {tx:.6f} {ty:.6f} {tz:.6f} {x:.6f} {y:.6f} {z:.6f} {w:.6f}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_calibration(path: Path, intr: Intrinsics) -> None:
    """calibration.yaml (io/calibration.py): fx fy cx cy width height dist depth_scale."""
    atomic_write_text(
        path,
        f"# synthetic camera (TUM fr3-like pinhole, rectified)\n"
        f"fx: {intr.fx:.6f}\nfy: {intr.fy:.6f}\ncx: {intr.cx:.6f}\ncy: {intr.cy:.6f}\n"
        f"width: {intr.width}\nheight: {intr.height}\ndist: []\ndepth_scale: {DEPTH_SCALE:g}\n"
    )
