"""Source section of the config."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rgs_edge.errors import ConfigError


@dataclass(frozen=True, slots=True)
class SourceConfig:
    # What to do with a frame whose rgb/depth image is missing, unreadable, truncated or of the
    # wrong bit depth: "error" stops with SourceError naming the file; "skip" drops the frame,
    # logs it and counts it by reason in the source's .counts (run.json).
    on_bad_frame: Literal["error", "skip"] = "skip"
    # Max |t_rgb - t_depth| for TUM association (s); TUM's associate.py default.
    max_assoc_dt_s: float = 0.02
    # Depth beyond this (m) is treated as invalid (Kinect range).
    max_depth_m: float = 8.0
    # synth:VARIANT sources: number of frames and random seed of the generated sequence (the
    # cache directory is keyed by variant, frames and seed).
    synth_frames: int = 300
    synth_seed: int = 0
    # bag:FILE sources whose CameraInfo has distortion: "undistort" remaps colour (bilinear) and
    # depth (nearest) to the pinhole model of K once at the source, since no stage reads
    # Intrinsics.dist; "refuse" stops with an error naming the model and coefficients.
    bag_distortion: Literal["undistort", "refuse"] = "undistort"
    # Recorded sequences: decode the first frames into memory when the source opens, up to this
    # many MB of images (colour and raw 16-bit depth, ~1.5 MB per 640x480 frame), so a paced
    # replay delivers decoded frames as a camera does: PNG decoding, which a live sensor never
    # costs, then takes no CPU from the stages during the run (`rgs-edge bench pipeline`'s
    # "camera" run). Frames past the cap are decoded as they are read. 0 = off.
    preload_max_mb: float = 0.0

    def validate(self, path: str = "source") -> None:
        if not self.max_assoc_dt_s > 0:
            raise ConfigError(f"{path}.max_assoc_dt_s: must be > 0, got {self.max_assoc_dt_s}")
        if not self.max_depth_m > 0:
            raise ConfigError(f"{path}.max_depth_m: must be > 0, got {self.max_depth_m}")
        if not self.preload_max_mb >= 0:
            raise ConfigError(f"{path}.preload_max_mb: must be >= 0 (0 = off), got {self.preload_max_mb}")
        if self.synth_frames < 1:
            raise ConfigError(f"{path}.synth_frames: must be >= 1, got {self.synth_frames}")
