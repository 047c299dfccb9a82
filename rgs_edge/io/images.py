"""Reading dataset images: colour PNG/JPEG -> RGB uint8, 16-bit depth PNG -> float32 metres.

Every failure is a `BadImageError` (a SourceError) carrying a short machine `reason`, so a source
can count skips by reason (`RecordedSource.counts`) or stop, as `source.on_bad_frame` says.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.errors import SourceError

# PNG files end with the IEND chunk (length 0, type IEND, CRC); JPEG with the EOI marker.
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"IEND\xaeB`\x82"
_JPEG_EOI = b"\xff\xd9"


class BadImageError(SourceError):
    """An image that cannot be used. `reason` is one of: missing_file, unreadable, truncated,
    wrong_bit_depth, wrong_channels."""

    def __init__(self, path: Path, reason: str, detail: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{path}: {detail}")


def _read_bytes(path: Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except FileNotFoundError as e:
        raise BadImageError(path, "missing_file", "file not found") from e
    except OSError as e:
        raise BadImageError(path, "unreadable", f"cannot read: {e}") from e


def _check_complete(path: Path, data: bytes) -> None:
    """Catch truncated files before decoding: cv2 may return a partly grey JPEG without error."""
    if data.startswith(_PNG_MAGIC):
        if not data.rstrip(b"\x00").endswith(_PNG_IEND):
            raise BadImageError(path, "truncated", f"truncated PNG ({len(data)} bytes, no IEND chunk)")
    elif data.startswith(b"\xff\xd8"):
        if _JPEG_EOI not in data[-16:]:
            raise BadImageError(path, "truncated", f"truncated JPEG ({len(data)} bytes, no EOI marker)")


def decode_image(path: Path) -> np.ndarray:
    """Any image file -> ndarray as stored (cv2 IMREAD_UNCHANGED: BGR order, native bit depth).

    Raises BadImageError: missing_file, unreadable, truncated (PNG without IEND, JPEG without EOI).
    """
    data = _read_bytes(path)
    if not data:
        raise BadImageError(path, "truncated", "empty file")
    _check_complete(path, data)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise BadImageError(path, "unreadable", "not a decodable image (corrupt or unknown format)")
    return img


def read_rgb(path: Path) -> np.ndarray:
    """Colour image file -> (H,W,3) uint8 RGB (BGR converted here, once).

    Grey 8-bit images are expanded to 3 channels; an alpha channel is dropped. Raises
    BadImageError(reason="wrong_bit_depth") for 16-bit colour, "wrong_channels" for other layouts.
    """
    img = decode_image(path)
    if img.dtype != np.uint8:
        raise BadImageError(path, "wrong_bit_depth", f"colour image must be 8-bit, got {img.dtype.name}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    raise BadImageError(path, "wrong_channels", f"colour image has shape {img.shape}, expected HxWx3")


def depth_raw_to_m(raw: np.ndarray, depth_scale: float, max_depth_m: float) -> np.ndarray:
    """(H,W) uint16 raw depth -> (H,W) float32 metres. 0 stays 0 (invalid); > max_depth_m -> 0."""
    check_array("raw depth", raw, (None, None), np.uint16)
    depth_m = raw.astype(np.float32) / np.float32(depth_scale)
    depth_m[depth_m > max_depth_m] = 0.0
    return depth_m


def read_depth_raw(path: Path) -> np.ndarray:
    """16-bit single-channel depth PNG -> (H,W) uint16 as stored (depth_raw_to_m makes metres).

    An 8-bit depth PNG is rejected (reason "wrong_bit_depth"): scaling it would silently give
    depths in a 5 cm range.
    """
    img = decode_image(path)
    if img.ndim != 2:
        raise BadImageError(path, "wrong_channels", f"depth image must be single-channel, got shape {img.shape}")
    if img.dtype != np.uint16:
        raise BadImageError(path, "wrong_bit_depth", f"depth PNG must be 16-bit, got {img.dtype.name}")
    return img


def read_depth_png(path: Path, depth_scale: float, max_depth_m: float) -> np.ndarray:
    """16-bit single-channel depth PNG -> (H,W) float32 metres (read_depth_raw, depth_raw_to_m)."""
    return depth_raw_to_m(read_depth_raw(path), depth_scale, max_depth_m)


def write_png(path: Path, img: np.ndarray, compression: int = 3) -> Path:
    """Encode img (as cv2 takes it: (H,W) or (H,W,3) BGR, uint8 or uint16) to PNG in memory and
    write it through the atomic writer (io/atomic.py): the file is complete or absent, and a
    full disk is an OutputError naming the path."""
    from rgs_edge.io.atomic import atomic_write_bytes

    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, int(compression)])
    if not ok:
        raise SourceError(f"{path}: cannot encode {img.dtype.name} image of shape {img.shape} as PNG")
    return atomic_write_bytes(Path(path), buf.tobytes())


def write_depth_png(path: Path, depth_m: np.ndarray, depth_scale: float, compression: int = 3) -> Path:
    """(H,W) float metres -> 16-bit PNG at depth_scale units per metre (0 / non-finite = invalid)."""
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    raw = np.clip(np.round(d * depth_scale), 0, 65535).astype(np.uint16)
    return write_png(path, raw, compression)
