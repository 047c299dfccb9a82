"""RecordedSource: frames of an indexed recorded sequence (TUM, Bonn, Replica, generated).

The index (`rgs_edge.io.sequence.SequenceIndex`) is parsed up front, so a bad sequence fails when
it is opened; images are decoded lazily in `read`, one frame per call, or, up to
`source.preload_max_mb`, all at once when the source opens (a paced replay then delivers decoded
frames as a camera does). Bad images are skipped and counted by reason, or raise, as
`SourceConfig.on_bad_frame` says, wherever they were decoded.

Thread ownership: single thread (the source stage), like every Source.
"""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

import numpy as np

from rgs_edge.core.clock import now_ns
from rgs_edge.core.types import Frame, Intrinsics, Mask, Pose
from rgs_edge.errors import EndOfStream, SourceError
from rgs_edge.io.images import BadImageError, depth_raw_to_m, read_depth_raw, read_rgb
from rgs_edge.io.masks import ExternalMasks
from rgs_edge.io.replica import replica_groundtruth, write_replica_groundtruth_tum
from rgs_edge.io.sequence import SequenceIndex
from rgs_edge.io.trajectory import read_tum_trajectory
from rgs_edge.sources.config import SourceConfig

log = logging.getLogger(__name__)


class RecordedSource:
    """A Source over a SequenceIndex.

    Frames get frame_id 0, 1, 2... in delivery order (skipped frames use no id), t_sensor_s =
    the rgb timestamp, t_host_ns = now_ns() once the frame is read (decoded then, or preloaded:
    the moment a live camera would have delivered it), name = the dataset frame name (TUM rgb
    timestamp string).
    `read` never returns None (no timeouts on disk); it raises EndOfStream after the last frame,
    or SourceError if not one frame of the sequence could be read.
    """

    def __init__(self, index: SequenceIndex, cfg: SourceConfig, masks: ExternalMasks | None = None):
        self.index = index
        self.cfg = cfg
        self.masks = masks
        self._pos = 0
        self._next_id = 0
        self._opened = False
        # entry position -> its decoded (rgb, raw depth) or the BadImageError decoding it raised,
        # for the frames preloaded at open and not read yet
        self._preloaded: dict[int, tuple[np.ndarray, np.ndarray] | BadImageError] = {}
        self._groundtruth_path = index.groundtruth_path
        self._reset_counts()

    # -- Source protocol -------------------------------------------------------------------
    @property
    def intrinsics(self) -> Intrinsics:
        return self.index.calibration.intrinsics

    @property
    def name(self) -> str:
        return self.index.name

    def open(self) -> None:
        """(Re)start at the first frame; counts restart too."""
        self._pos = 0
        self._next_id = 0
        self._reset_counts()
        self._opened = True
        cal = self.index.calibration
        log.info("%s source %s: %d frames, %dx%d, calibration from %s", self.index.kind, self.index.root,
                 len(self.index.entries), cal.intrinsics.width, cal.intrinsics.height, cal.origin)
        self._preloaded = {}
        if self.cfg.preload_max_mb > 0:
            self._preload(self.cfg.preload_max_mb)

    def _preload(self, max_mb: float) -> None:
        t0, n_bytes = time.perf_counter(), 0
        for pos, entry in enumerate(self.index.entries):
            if n_bytes >= max_mb * 2**20:
                break
            try:
                rgb, raw = self._decode(entry)
                n_bytes += rgb.nbytes + raw.nbytes
                self._preloaded[pos] = (rgb, raw)
            except BadImageError as e:
                self._preloaded[pos] = e
        log.info("%s source: %d of %d frames decoded before the first read (%.0f MB, %.1f s; "
                 "source.preload_max_mb %.0f)", self.index.kind, len(self._preloaded), len(self.index.entries),
                 n_bytes / 2**20, time.perf_counter() - t0, max_mb)

    @staticmethod
    def _decode(entry) -> tuple[np.ndarray, np.ndarray]:
        """(H,W,3) uint8 RGB and (H,W) uint16 raw depth of one index entry; BadImageError."""
        return read_rgb(entry.rgb_path), read_depth_raw(entry.depth_path)

    def read(self, timeout_s: float | None = None) -> Frame | None:
        """Next frame (timeout_s is ignored: a file is always ready)."""
        if not self._opened:
            self.open()
        entries = self.index.entries
        while self._pos < len(entries):
            entry = entries[self._pos]
            decoded = self._preloaded.pop(self._pos, None)
            self._pos += 1
            try:
                if isinstance(decoded, BadImageError):
                    raise decoded
                rgb, raw = decoded if decoded is not None else self._decode(entry)
                depth_m = depth_raw_to_m(raw, self.index.calibration.depth_scale, self.cfg.max_depth_m)
                if rgb.shape[:2] != depth_m.shape:
                    raise BadImageError(entry.depth_path, "size_mismatch",
                                        f"depth is {depth_m.shape[1]}x{depth_m.shape[0]} but rgb "
                                        f"{entry.rgb_path.name} is {rgb.shape[1]}x{rgb.shape[0]}")
            except BadImageError as e:
                if self.cfg.on_bad_frame == "error":
                    raise SourceError(f"frame '{entry.name}': {e} (set source.on_bad_frame=skip to "
                                      f"skip such frames)") from e
                self._skip(entry.name, e)
                continue
            intr = self.intrinsics
            if rgb.shape[:2] != (intr.height, intr.width):
                detail = (f"image is {rgb.shape[1]}x{rgb.shape[0]} but the calibration "
                          f"({self.index.calibration.origin}) says {intr.width}x{intr.height}")
                msg = f"{entry.rgb_path}: {detail}"
                if self.counts["read"] == 0 or self.cfg.on_bad_frame == "error":
                    # the first frame: a whole-sequence problem (wrong calibration), never skipped
                    raise SourceError(msg if self.counts["read"] == 0 else
                                      f"frame '{entry.name}': {msg} (set source.on_bad_frame=skip to skip such frames)")
                # later frames of the calibrated size were read: this one frame is bad
                self._skip(entry.name, BadImageError(entry.rgb_path, "size_mismatch", detail))
                continue
            frame = Frame(self._next_id, float(entry.t_rgb_s), now_ns(), rgb, depth_m, intr, entry.name)
            self._next_id += 1
            self.counts["read"] += 1
            return frame
        if self.counts["read"] == 0:
            raise SourceError(f"{self.index.root}: no readable frame among {len(entries)} listed "
                              f"(skipped by reason: {self.counts['skip_reasons']})")
        raise EndOfStream(f"{self.index.root}: end after {self.counts['read']} frames")

    def close(self) -> None:
        self._opened = False
        self._preloaded = {}

    def __enter__(self) -> "RecordedSource":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- extras the pipeline and eval use ----------------------------------------------------
    def __len__(self) -> int:
        """Frames listed in the index (an upper bound on frames delivered)."""
        return len(self.index.entries)

    @property
    def kind(self) -> str:
        return self.index.kind

    @property
    def sequence_dir(self) -> Path:
        """The sequence directory (a generated one holds masks_gt/<name>.png beside rgb.txt)."""
        return self.index.root

    @property
    def frame_names(self) -> list[str]:
        """Dataset names of the listed frames, in order."""
        return [e.name for e in self.index.entries]

    @property
    def groundtruth_path(self) -> Path | None:
        """TUM-format ground truth on disk, if any (Replica: only after write_groundtruth_tum)."""
        return self._groundtruth_path

    def groundtruth(self) -> tuple[np.ndarray, list[Pose]] | None:
        """Ground truth in memory: (timestamps (N,) s, N poses T_wc), None if the sequence has none."""
        if self.index.kind == "replica":
            if not (self.index.root / "traj.txt").is_file():
                return None
            return replica_groundtruth(self.index.root)
        if self.index.groundtruth_path is None:
            return None
        return read_tum_trajectory(self.index.groundtruth_path)

    def write_groundtruth_tum(self, out_path: Path) -> Path | None:
        """Put the ground truth as a TUM file at out_path (copy, or Replica traj.txt converted).

        Returns out_path, or None if the sequence has no ground truth. Updates groundtruth_path.
        """
        out_path = Path(out_path)
        if self.index.kind == "replica":
            if not (self.index.root / "traj.txt").is_file():
                return None
            write_replica_groundtruth_tum(self.index.root, out_path)
        elif self.index.groundtruth_path is None:
            return None
        elif self.index.groundtruth_path.resolve() != out_path.resolve():
            out_path.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(self.index.groundtruth_path, out_path)
        self._groundtruth_path = out_path
        return out_path

    def mask_for(self, frame: Frame) -> Mask | None:
        """External mask of the frame (`--masks DIR`), None without masks or without a file."""
        return self.masks.get(frame) if self.masks is not None else None

    # -- internals ---------------------------------------------------------------------------
    def _reset_counts(self) -> None:
        self.counts: dict = {"listed": len(self.index.entries), "read": 0, "skipped": 0,
                             "skip_reasons": {}, **self.index.index_counts}

    def _skip(self, name: str, err: BadImageError) -> None:
        self.counts["skipped"] += 1
        reasons = self.counts["skip_reasons"]
        reasons[err.reason] = reasons.get(err.reason, 0) + 1
        log.warning("skipping frame '%s': %s", name, err)
