"""`rgs-edge record`: write any Source to disk in the TUM RGB-D layout (or as a ROS 2 MCAP bag),
so it replays and scores.

    OUT/rgb/<ts>.png      8-bit colour (RGB converted to BGR for the PNG only here)
    OUT/depth/<ts>.png    16-bit depth, 5000 units per metre (TUM), 0 = invalid
    OUT/rgb.txt, OUT/depth.txt   `timestamp filename` lines with TUM headers
    OUT/calibration.yaml  fx fy cx cy width height dist depth_scale (io/calibration.py)
    OUT/record.json       source name, counts, frames written (rewritten at the end)

<ts> is the frame's t_sensor_s as "%.6f" (for live sources the capture time on the host's
monotonic clock), which is also what `Frame.name` of the replayed sequence will be.

Crash safety: every file goes through io/atomic.py. Each image is written to a temporary file,
fsync'ed and renamed into place before its line is appended (one write(2), AppendFile) to
rgb.txt/depth.txt, so a recording cut short by kill -9 or a power loss lists only complete images
and replays as it is; a full disk stops it with an OutputError naming the file, and the lists keep
every complete line.

`--format mcap` writes OUT as a ROS 2 bag directory (metadata.yaml + OUT.mcap) with realsense-ros
topic names (colour rgb8, aligned depth 16UC1 millimetres, CameraInfo), replayed with
`rgs-edge run --source bag:OUT`. An MCAP cut short has no summary section and must be
reindexed (`ros2 bag reindex`) before it replays.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal, Protocol

import cv2

from rgs_edge.core.clock import now_ns
from rgs_edge.core.types import Frame, Intrinsics
from rgs_edge.errors import EndOfStream, SourceError
from rgs_edge.io.calibration import CALIBRATION_FILE, TUM_DEPTH_SCALE, write_calibration_yaml
from rgs_edge.io.atomic import AppendFile, atomic_write_json
from rgs_edge.io.images import write_depth_png, write_png
from rgs_edge.sources.base import Source

log = logging.getLogger(__name__)

RGB_HEADER = "# color images\n# file: '{name}'\n# timestamp filename\n"
DEPTH_HEADER = "# depth maps\n# file: '{name}'\n# timestamp filename\n"


@dataclass(slots=True)
class RecordSummary:
    out_dir: str
    source: str
    frames_written: int = 0
    skipped_non_increasing_ts: int = 0
    timeouts: int = 0
    stop_reason: str = ""
    duration_s: float = 0.0
    source_counts: dict = field(default_factory=dict)


def frame_stamp(frame: Frame) -> str:
    """The TUM timestamp string of a frame (also the replayed Frame.name)."""
    return f"{frame.t_sensor_s:.6f}"


_FAST_PNG = 1  # PNG compression level: recording runs at sensor rate


def write_rgb_png(path: Path, rgb) -> None:
    """(H,W,3) uint8 RGB -> 8-bit PNG, atomically (io/images.write_png)."""
    write_png(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), _FAST_PNG)


class Recorder(Protocol):
    """Where `record` puts frames. Single thread."""

    written: int

    def write(self, frame: Frame) -> bool: ...

    def close(self) -> None: ...


RecordFormat = Literal["tum", "mcap"]
FORMATS = ("tum", "mcap")


class McapRecorder:
    """Appends frames to a ROS 2 MCAP bag at out_dir (must not exist). Single thread."""

    def __init__(self, out_dir: Path, intrinsics: Intrinsics):
        from rgs_edge.io.rosbag_write import RgbdBagWriter  # lazy: rosbags is optional

        self.out_dir = Path(out_dir)
        if self.out_dir.exists():
            raise SourceError(f"{self.out_dir}: exists; a bag is written to a new directory (choose a new --out)")
        self.intrinsics = intrinsics
        self._bag = RgbdBagWriter(self.out_dir, intrinsics, fmt="mcap", topics="realsense",
                                  depth_encoding="16UC1")
        self._last_t: float | None = None
        self.written = 0

    def write(self, frame: Frame) -> bool:
        """Write one frame; False (not written) when its timestamp does not increase."""
        if self._last_t is not None and frame.t_sensor_s <= self._last_t:
            return False
        if (frame.intrinsics.width, frame.intrinsics.height) != (self.intrinsics.width, self.intrinsics.height):
            raise SourceError(f"frame {frame.frame_id}: size {frame.intrinsics.width}x{frame.intrinsics.height} "
                              f"differs from the recording's {self.intrinsics.width}x{self.intrinsics.height}")
        self._bag.write(frame.t_sensor_s, frame.rgb, frame.depth_m)
        self._last_t = frame.t_sensor_s
        self.written += 1
        return True

    def close(self) -> None:
        self._bag.close()


class TumRecorder:
    """Appends frames to a TUM-layout directory. Single thread."""

    def __init__(self, out_dir: Path, intrinsics: Intrinsics, depth_scale: float = TUM_DEPTH_SCALE):
        self.out_dir = Path(out_dir)
        if (self.out_dir / "rgb.txt").exists():
            raise SourceError(f"{self.out_dir}: already holds a recording (rgb.txt); choose a new --out")
        (self.out_dir / "rgb").mkdir(parents=True, exist_ok=True)
        (self.out_dir / "depth").mkdir(exist_ok=True)
        self.intrinsics = intrinsics
        self.depth_scale = depth_scale
        write_calibration_yaml(self.out_dir / CALIBRATION_FILE, intrinsics, depth_scale)
        name = self.out_dir.name
        self._rgb_txt = AppendFile(self.out_dir / "rgb.txt")
        self._depth_txt = AppendFile(self.out_dir / "depth.txt")
        self._rgb_txt.write(RGB_HEADER.format(name=name))
        self._depth_txt.write(DEPTH_HEADER.format(name=name))
        self._last_t: float | None = None
        self.written = 0

    def write(self, frame: Frame) -> bool:
        """Write one frame; False (not written) when its timestamp does not increase."""
        stamp = frame_stamp(frame)
        if self._last_t is not None and float(stamp) <= self._last_t:
            return False
        if (frame.intrinsics.width, frame.intrinsics.height) != (self.intrinsics.width, self.intrinsics.height):
            raise SourceError(f"frame {frame.frame_id}: size {frame.intrinsics.width}x{frame.intrinsics.height} "
                              f"differs from the recording's {self.intrinsics.width}x{self.intrinsics.height}")
        rgb_rel, depth_rel = f"rgb/{stamp}.png", f"depth/{stamp}.png"
        write_rgb_png(self.out_dir / rgb_rel, frame.rgb)
        write_depth_png(self.out_dir / depth_rel, frame.depth_m, self.depth_scale, _FAST_PNG)
        # Index lines only after both images are in place: the listing never names a partial file.
        self._depth_txt.write(f"{stamp} {depth_rel}\n")
        self._rgb_txt.write(f"{stamp} {rgb_rel}\n")
        self._last_t = float(stamp)
        self.written += 1
        return True

    def close(self) -> None:
        for f in (self._rgb_txt, self._depth_txt):
            f.close()  # fsync'ed there


def record(source: Source, out_dir: Path, max_frames: int | None = None,
           stop_event: threading.Event | None = None, read_timeout_s: float = 0.5,
           fmt: RecordFormat = "tum") -> RecordSummary:
    """Read `source` until EndOfStream, `max_frames`, or `stop_event`; write OUT in TUM layout
    (fmt "tum") or as a ROS 2 MCAP bag directory (fmt "mcap").

    Generic over any Source (live, recorded, generated). Opens and closes the source.
    Returns a RecordSummary (also written to OUT/record.json).
    """
    out_dir = Path(out_dir)
    stop_event = stop_event or threading.Event()
    source.open()
    t0 = now_ns()
    summary = RecordSummary(out_dir=str(out_dir), source=source.name)
    recorder: Recorder | None = None
    try:
        recorder = (McapRecorder(out_dir, source.intrinsics) if fmt == "mcap"
                    else TumRecorder(out_dir, source.intrinsics))
        while True:
            if stop_event.is_set():
                summary.stop_reason = "stop requested"
                break
            if max_frames is not None and recorder.written >= max_frames:
                summary.stop_reason = f"max_frames={max_frames}"
                break
            try:
                frame = source.read(read_timeout_s)
            except EndOfStream:
                summary.stop_reason = "end of stream"
                break
            if frame is None:
                summary.timeouts += 1
                continue
            if not recorder.write(frame):
                summary.skipped_non_increasing_ts += 1
                log.warning("record: frame %d skipped: timestamp %s does not increase", frame.frame_id,
                            frame_stamp(frame))
    finally:
        source.close()
        if recorder is not None:
            recorder.close()
            summary.frames_written = recorder.written
        summary.duration_s = (now_ns() - t0) / 1e9
        summary.source_counts = dict(getattr(source, "counts", {}) or {})
        if recorder is not None and out_dir.is_dir():  # never into a directory it refused
            atomic_write_json(out_dir / "record.json", asdict(summary), indent=2)
    log.info("recorded %d frames from %s into %s (%s)", summary.frames_written, summary.source, out_dir,
             summary.stop_reason)
    return summary


def record_from_spec(spec: str, out_dir: Path, profile: str | Path = "cpu", max_frames: int | None = None,
                     overrides: list[str] | None = None, fmt: RecordFormat = "tum") -> RecordSummary:
    """What `rgs-edge record --source SPEC --out DIR` runs: SIGINT/SIGTERM stop it cleanly."""
    import signal

    from rgs_edge.config import load_config
    from rgs_edge.sources.factory import open_source

    cfg = load_config(profile, overrides)
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        return record(open_source(spec, cfg), out_dir, max_frames=max_frames, stop_event=stop, fmt=fmt)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
