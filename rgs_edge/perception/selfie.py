"""Person segmenter (CPU default): the MediaPipe selfie segmentation model converted to ONNX.

Model contract (models/manifest.yaml): input `input` [1,H,W,3] RGB in 0..1 (NHWC; landscape
H,W = 144,256), output [1,H,W,1] person probability. The frame is letterboxed (aspect kept) or
stretched to the input, the probability mapped back to the frame, thresholded, cleaned of
pictures (flush blobs) and small blobs and dilated by perception.detect.dilate_px.
"""

from __future__ import annotations

import logging
import time

import cv2
import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.core.spans import span
from rgs_edge.core.types import Detection, Frame, Mask
from rgs_edge.errors import ModelError
from rgs_edge.perception.border_tiles import Tile, edge_probability, mosaic_input, side_tiles
from rgs_edge.perception.config import DetectConfig, PerceptionConfig
from rgs_edge.perception.masks import Letterbox, blobs_kept, drop_flush_blobs, letterbox, unletterbox
from rgs_edge.perception.session import ModelSession, check_finite, open_model
from rgs_edge.perception.surfaces import snap_to_surfaces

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


def post_grid(h: int, w: int, cfg: DetectConfig) -> tuple[int, int, int]:
    """(step, grid_h, grid_w): the grid of every cfg.selfie.post_step-th pixel of an (h,w) frame
    on which the mask is made (selfie_mask)."""
    s = max(1, int(cfg.selfie.post_step))
    return s, -(-h // s), -(-w // s)


def selfie_grid_prob(prob_in: np.ndarray, lb: Letterbox, h: int, w: int, cfg: DetectConfig) -> np.ndarray:
    """prob_in (in_h,in_w) person probability over the model input -> (grid_h,grid_w) float32
    over the (h,w) frame, on the grid of post_grid."""
    check_array("selfie prob", prob_in, (None, None))
    in_h, in_w = prob_in.shape
    _, hs, ws = post_grid(h, w, cfg)
    return unletterbox(prob_in.astype(np.float32), lb, in_w, in_h, ws, hs)


def selfie_postprocess(prob_in: np.ndarray, lb: Letterbox, depth_m: np.ndarray, cfg: DetectConfig,
                       K: np.ndarray | None = None) -> tuple[np.ndarray, tuple[Detection, ...], int]:
    """prob_in (in_h,in_w) person probability over the model input -> selfie_mask of it."""
    check_array("selfie depth_m", depth_m, (None, None), np.float32)
    h, w = depth_m.shape
    return selfie_mask(selfie_grid_prob(prob_in, lb, h, w, cfg), depth_m, cfg, K)


def selfie_mask(prob: np.ndarray, depth_m: np.ndarray, cfg: DetectConfig,
                K: np.ndarray | None = None) -> tuple[np.ndarray, tuple[Detection, ...], int]:
    """prob (grid_h,grid_w) float32 person probability on the frame's post grid (post_grid),
    depth_m (H,W) float32 of the frame, K (3,3) its intrinsics (needed with
    cfg.selfie.snap_fraction > 0) -> (dynamic (H,W) bool, thresholded, cleaned of flush blobs,
    grown to the surfaces it covers, cleaned of small blobs, dilated; one Detection per kept
    blob, boxes in frame px; flush blobs dropped).

    Works on the grid of every cfg.selfie.post_step-th frame pixel (areas, the dilation and the
    flush check's ring scaled to it) and upsamples the result (nearest)."""
    check_array("selfie depth_m", depth_m, (None, None), np.float32)
    h, w = depth_m.shape
    s, hs, ws = post_grid(h, w, cfg)
    check_array("selfie grid prob", prob, (hs, ws), np.float32)
    snap = cfg.selfie.snap_fraction
    if snap > 0:
        if K is None:
            raise ValueError("selfie_mask: perception.detect.selfie.snap_fraction > 0 needs the "
                             "frame's intrinsics K")
        check_array("selfie K", K, (3, 3))
    raw = prob > cfg.selfie.threshold
    dropped = 0
    if cfg.flush_min_fraction > 0 or snap > 0:
        depth_s = depth_m if s == 1 else np.ascontiguousarray(depth_m[::s, ::s])
    if cfg.flush_min_fraction > 0:
        raw, dropped = drop_flush_blobs(raw, depth_s, cfg.flush_jump_m, cfg.flush_min_fraction,
                                        step=max(1, 4 // s), ring_px=10.0 / s, keep_border=cfg.flush_keep_border)
    if snap > 0:
        K_s = np.array(K, np.float64, copy=True)
        K_s[:2] /= s  # pixel i of the grid is frame pixel i*s
        raw = snap_to_surfaces(raw, depth_s, K_s, snap)
    dyn, dets = blobs_kept(raw, prob, -(-cfg.selfie.min_area_px // (s * s)), round(cfg.dilate_px / s), "person", 0)
    if s == 1:
        return dyn, dets, dropped
    dyn = cv2.resize(dyn.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).view(bool)
    dets = tuple(Detection(d.class_id, d.class_name, d.score,
                           tuple(float(min(lim, v * s)) for v, lim in zip(d.box_xyxy, (w, h, w, h))))
                 for d in dets)
    return dyn, dets, dropped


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
        self._tiles: tuple[tuple[int, int], tuple[Tile, ...]] | None = None  # (frame w,h), its side tiles
        self._n_detections = 0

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
        h, w = frame.depth_m.shape
        prob = selfie_grid_prob(prob_in, lb, h, w, self.cfg.detect)
        t3 = time.perf_counter_ns()
        border = self._border_probability(frame, prob)
        if border is not None:
            prob = np.maximum(prob, border)
        t4 = time.perf_counter_ns()
        dyn, dets, dropped = selfie_mask(prob, frame.depth_m, self.cfg.detect, frame.intrinsics.K)
        if dropped:
            self.counts["flush_blobs_dropped"] = self.counts.get("flush_blobs_dropped", 0) + dropped
        t5 = time.perf_counter_ns()
        # post: the probability mapped back and the mask made of it; border: the side tiles
        self.last_ms = {"pre": (t1 - t0) / 1e6, "infer": (t2 - t1) / 1e6, "border": (t4 - t3) / 1e6,
                        "post": (t3 - t2 + t5 - t4) / 1e6}
        return Mask(frame.frame_id, dyn, dets, "detector")

    def _border_probability(self, frame: Frame, prob: np.ndarray) -> np.ndarray | None:
        """The side tiles' edge blobs (perception/border_tiles.py) on the post grid, those the
        full view's blobs (its probability `prob` on that grid over the threshold) cover for at
        most selfie.border_max_overlap; on every selfie.border_every-th detection with
        selfie.border_tile_px > 0, else None."""
        sc = self.cfg.detect.selfie
        self._n_detections += 1
        if sc.border_tile_px <= 0 or (self._n_detections - 1) % sc.border_every:
            return None
        h, w = frame.depth_m.shape
        if self._tiles is None or self._tiles[0] != (w, h):
            self._tiles = ((w, h), side_tiles(w, h, sc.border_tile_px, self.in_w, self.in_h, sc.border_gap_px))
        tiles = self._tiles[1]
        with span("perception.detect.border"):
            tile_prob = self._infer(mosaic_input(frame.rgb, tiles, self.in_w, self.in_h))
            step, _, _ = post_grid(h, w, self.cfg.detect)
            return edge_probability(tile_prob, tiles, prob > sc.threshold, step, sc.threshold,
                                    sc.border_max_overlap)
