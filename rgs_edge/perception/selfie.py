"""Person segmenter (CPU default): the MediaPipe selfie segmentation model converted to ONNX.

Model contract (models/manifest.yaml): input `input` [1,H,W,3] RGB in 0..1 (NHWC; landscape
H,W = 144,256), output [1,H,W,1] person probability. The frame is letterboxed (aspect kept) or
stretched to the input, the probability mapped back to the frame, thresholded, cleaned of small
blobs and dilated by perception.detect.dilate_px.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.core.types import Frame, Mask
from rgs_edge.errors import ModelError
from rgs_edge.perception.config import PerceptionConfig
from rgs_edge.perception.masks import (Letterbox, blobs_kept, dilate, drop_flush_blobs, letterbox, remove_small,
                                      unletterbox)
from rgs_edge.perception.session import ModelSession, check_finite, open_model

log = logging.getLogger(__name__)


def selfie_preprocess(rgb: np.ndarray, in_w: int, in_h: int, mode: str) -> tuple[np.ndarray, Letterbox]:
    """rgb (H,W,3) uint8 -> (1,in_h,in_w,3) float32 in 0..1 and where the frame lies in it."""
    h, w = rgb.shape[:2]
    if mode == "letterbox":
        img, lb = letterbox(rgb, in_w, in_h, pad_value=0)
    else:
        img = cv2.resize(rgb, (in_w, in_h), interpolation=cv2.INTER_AREA)
        lb = Letterbox(min(in_w / w, in_h / h), 0, 0, in_w, in_h)
    return (img.astype(np.float32) * (1.0 / 255.0))[None], lb


def selfie_postprocess(prob_in: np.ndarray, lb: Letterbox, frame_w: int, frame_h: int,
                       threshold: float, min_area_px: int, dilate_px: int) -> tuple[np.ndarray, np.ndarray]:
    """prob_in (in_h,in_w) -> (dynamic (H,W) bool dilated, prob (H,W) float32) at frame size."""
    check_array("selfie prob", prob_in, (None, None))
    in_h, in_w = prob_in.shape
    prob = unletterbox(prob_in.astype(np.float32), lb, in_w, in_h, frame_w, frame_h)
    mask = remove_small(prob > threshold, min_area_px)
    return dilate(mask, dilate_px), prob


class SelfieSegmenter:
    """Detector: one person mask per frame. Owned by the perception stage's thread."""

    def __init__(self, cfg: PerceptionConfig, session: ModelSession | None = None):
        self.cfg = cfg
        self.model = session or open_model(cfg.models_dir, cfg.detect.selfie.model, cfg.session)
        shape = self.model.entry.inputs[self.model.input_names[0]]
        self.in_h, self.in_w = int(shape[1]), int(shape[2])
        self.resize = cfg.detect.selfie.resize
        self.last_ms: dict[str, float] = {}
        self.counts: dict[str, int] = {}  # Detector protocol: blobs dropped as flush (pictures)

    def close(self) -> None:
        """Detector protocol: nothing to release (the session goes with the object)."""

    def warmup(self) -> None:
        ms = self.model.warmup()
        log.info("selfie segmenter warm (%.1f ms/run on %s)", ms, self.model.providers[0])

    def segment(self, rgb: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        """rgb (H,W,3) uint8 -> (person probability (in_h,in_w) float32, letterbox); ModelError on bad output."""
        check_array("selfie rgb", rgb, (None, None, 3), np.uint8)
        x, lb = selfie_preprocess(rgb, self.in_w, self.in_h, self.resize)
        return self._infer(x), lb

    def _infer(self, x: np.ndarray) -> np.ndarray:
        out = np.asarray(next(iter(self.model.run({self.model.input_names[0]: x}).values())), np.float32)
        if out.size != self.in_h * self.in_w:
            raise ModelError(f"{self.model.path}: output '{self.model.output_names[0]}' has shape "
                             f"{list(out.shape)}, expected [1,{self.in_h},{self.in_w},1] (wrong model "
                             f"for perception.detect.selfie.model?)")
        prob = out.reshape(self.in_h, self.in_w)
        check_finite(self.model.entry.name, self.model.output_names[0], prob, 0.0, 1.0)
        return prob

    def detect(self, frame: Frame) -> Mask:
        t0 = time.perf_counter_ns()
        x, lb = selfie_preprocess(frame.rgb, self.in_w, self.in_h, self.resize)
        t1 = time.perf_counter_ns()
        prob_in = self._infer(x)
        t2 = time.perf_counter_ns()
        h, w = frame.rgb.shape[:2]
        prob = unletterbox(prob_in.astype(np.float32), lb, prob_in.shape[1], prob_in.shape[0], w, h)
        raw = prob > self.cfg.detect.selfie.threshold
        dc = self.cfg.detect
        if dc.flush_min_fraction > 0:
            raw, dropped = drop_flush_blobs(raw, frame.depth_m, dc.flush_jump_m, dc.flush_min_fraction)
            if dropped:
                self.counts["flush_blobs_dropped"] = self.counts.get("flush_blobs_dropped", 0) + dropped
        dyn, dets = blobs_kept(raw, prob, self.cfg.detect.selfie.min_area_px, dc.dilate_px, "person", 0)
        t3 = time.perf_counter_ns()
        self.last_ms = {"pre": (t1 - t0) / 1e6, "infer": (t2 - t1) / 1e6, "post": (t3 - t2) / 1e6}
        return Mask(frame.frame_id, dyn, dets, "detector")
