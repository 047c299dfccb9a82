"""Camera calibration of recorded sequences: published defaults and `calibration.yaml`.

Priority when a sequence is opened (see `tum.load_tum_sequence`, `replica.load_replica_sequence`):
`calibration.yaml` beside rgb.txt (keys below) > the dataset's published values
chosen from the sequence name. A sequence whose camera cannot be told is an error, never a guess.

calibration.yaml keys: fx, fy, cx, cy (px), width, height (px), dist (list in OpenCV order
k1 k2 p1 p2 k3, may be empty = rectified), depth_scale (raw depth units per metre: 5000 for TUM).
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from rgs_edge.core.types import Intrinsics
from rgs_edge.errors import SourceError
from rgs_edge.io.atomic import atomic_write_text

log = logging.getLogger(__name__)

CALIBRATION_FILE = "calibration.yaml"
TUM_DEPTH_SCALE = 5000.0  # TUM/Bonn depth PNG: 16-bit, 5000 units per metre
REPLICA_DEPTH_SCALE = 6553.5  # NICE-SLAM Replica depth PNG: 16-bit, 6553.5 units per metre


@dataclass(frozen=True, slots=True)
class Calibration:
    """Intrinsics plus the depth PNG scale of one sequence, and where they came from."""

    intrinsics: Intrinsics
    depth_scale: float  # raw depth units per metre
    origin: str  # human-readable provenance, e.g. "TUM fr3 published" or a file path


# TUM RGB-D published calibrated values (cvg.cit.tum.de "file formats / intrinsic parameters").
TUM_FR1 = Calibration(
    Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    TUM_DEPTH_SCALE, "TUM fr1 published")
TUM_FR2 = Calibration(
    Intrinsics(520.9, 521.0, 325.1, 249.7, 640, 480, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    TUM_DEPTH_SCALE, "TUM fr2 published")
TUM_FR3 = Calibration(Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480, ()), TUM_DEPTH_SCALE,
                      "TUM fr3 published")
# Bonn RGB-D Dynamic (Palazzolo et al. 2019), values from the dataset page.
BONN = Calibration(
    Intrinsics(542.822841, 542.576870, 315.593520, 237.756098, 640, 480,
               (0.039903, -0.099343, -0.000730, -0.000144, 0.000000)),
    TUM_DEPTH_SCALE, "Bonn RGB-D Dynamic published")
# Replica as rendered for NICE-SLAM (configs/Replica/replica.yaml there).
REPLICA = Calibration(Intrinsics(600.0, 600.0, 599.5, 339.5, 1200, 680, ()), REPLICA_DEPTH_SCALE,
                      "Replica (NICE-SLAM) default")

_REQUIRED = ("fx", "fy", "cx", "cy", "width", "height", "depth_scale")
_KNOWN = set(_REQUIRED) | {"dist"}


def is_bonn_name(name: str) -> bool:
    """Bonn sequences are named rgbd_bonn_<scene>."""
    return name.lower().startswith("rgbd_bonn_")


def published_calibration(seq_name: str) -> Calibration | None:
    """Published TUM/Bonn calibration from a sequence directory name, None if it names no camera.

    TUM names carry the camera: rgbd_dataset_freiburg3_walking_xyz, or the short fr3_walking_xyz.
    """
    low = seq_name.lower()
    if is_bonn_name(low):
        return BONN
    m = re.search(r"(?:freiburg|fr)([123])(?![0-9])", low)
    if m is None:
        return None
    return {"1": TUM_FR1, "2": TUM_FR2, "3": TUM_FR3}[m.group(1)]


def read_calibration_yaml(path: Path) -> Calibration:
    """Read a sequence's calibration.yaml (format in the module docstring).

    Raises SourceError naming the file and the key that is missing or wrong.
    """
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as e:
        raise SourceError(f"{path}: cannot read calibration: {e}") from e
    if not isinstance(data, dict):
        raise SourceError(f"{path}: expected a mapping with keys {', '.join(_REQUIRED)}, dist")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise SourceError(f"{path}: missing key(s) {', '.join(missing)} (needs {', '.join(_REQUIRED)}"
                          f" and optional dist)")
    unknown = sorted(set(data) - _KNOWN)
    if unknown:
        # A data file, not a config: extra keys (comments from a generator) are tolerated, loudly.
        log.warning("%s: ignoring unknown calibration key(s) %s", path, ", ".join(map(str, unknown)))

    def number(key: str) -> float:
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SourceError(f"{path}: key '{key}' must be a finite number, got {v!r}")
        return float(v)

    def size(key: str) -> int:
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise SourceError(f"{path}: key '{key}' must be a positive integer, got {v!r}")
        return v

    dist_raw = data.get("dist") or []
    if not isinstance(dist_raw, (list, tuple)) or not all(
            isinstance(d, (int, float)) and not isinstance(d, bool) for d in dist_raw):
        raise SourceError(f"{path}: key 'dist' must be a list of numbers (OpenCV order), got {dist_raw!r}")
    if len(dist_raw) not in (0, 4, 5, 8, 12, 14):
        raise SourceError(f"{path}: key 'dist' has {len(dist_raw)} coefficients; OpenCV takes 4, 5, 8, 12 or 14")
    fx, fy, depth_scale = number("fx"), number("fy"), number("depth_scale")
    for key, v in (("fx", fx), ("fy", fy), ("depth_scale", depth_scale)):
        if v <= 0:
            raise SourceError(f"{path}: key '{key}' must be > 0, got {v}")
    intr = Intrinsics(fx, fy, number("cx"), number("cy"), size("width"), size("height"),
                      tuple(float(d) for d in dist_raw))
    return Calibration(intr, depth_scale, str(path))


def write_calibration_yaml(path: Path, intrinsics: Intrinsics, depth_scale: float) -> Path:
    """Write calibration.yaml with the keys above (for generators and recorders)."""
    data = {"fx": float(intrinsics.fx), "fy": float(intrinsics.fy), "cx": float(intrinsics.cx),
            "cy": float(intrinsics.cy), "width": int(intrinsics.width), "height": int(intrinsics.height),
            "dist": [float(d) for d in intrinsics.dist], "depth_scale": float(depth_scale)}
    path = Path(path)
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))
    return path


def resolve_calibration(seq_dir: Path, seq_name: str, *, bonn: bool = False) -> Calibration:
    """calibration.yaml in seq_dir if present, else the published values for the name.

    `bonn` forces the Bonn camera (spec `bonn:DIR`) when there is no calibration.yaml.
    """
    cal_path = Path(seq_dir) / CALIBRATION_FILE
    if cal_path.is_file():
        return read_calibration_yaml(cal_path)
    cal = BONN if bonn else published_calibration(seq_name)
    if cal is None:
        raise SourceError(
            f"{seq_dir}: cannot tell the camera: no {CALIBRATION_FILE} there and the directory name "
            f"'{seq_name}' names no TUM camera (freiburg1/2/3, fr1/2/3) nor Bonn (rgbd_bonn_*). "
            f"Add {cal_path} with keys {', '.join(_REQUIRED)}, dist")
    return cal
