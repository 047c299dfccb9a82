"""YOLOv8-seg detector with the ultralytics ONNX export contract.

Contract: input `images` [1,3,640,640] RGB 0..1 (letterboxed, grey 114 border);
`output0` [1, 4+nc+32, 8400]: box (cx,cy,w,h) in input px, nc class scores (already sigmoid),
32 mask coefficients; `output1` [1,32,160,160] mask prototypes. FP32 or FP16 (outputs cast).
Decoding: score filter on the wanted classes, class-aware NMS, mask = sigmoid(coeffs @ protos)
cropped to its box, mapped back through the letterbox to the frame, thresholded, dilated.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.core.types import Detection, Frame, Mask
from rgs_edge.errors import ModelError
from rgs_edge.perception.coco import COCO80, class_ids
from rgs_edge.perception.config import PerceptionConfig
from rgs_edge.perception.masks import Letterbox, dilate, letterbox, unletterbox
from rgs_edge.perception.session import ModelSession, check_finite, open_model

log = logging.getLogger(__name__)
N_COEF = 32


@dataclass(frozen=True, slots=True)
class RawDetections:
    """Detections in model-input px: boxes (N,4) xyxy, scores (N,), classes (N,), coeffs (N,32)."""

    boxes_xyxy: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    coeffs: np.ndarray


def iou_one_to_many(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """IoU of box (4,) xyxy with boxes (M,4) xyxy."""
    x0 = np.maximum(box[0], boxes[:, 0])
    y0 = np.maximum(box[1], boxes[:, 1])
    x1 = np.minimum(box[2], boxes[:, 2])
    y1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda b: np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1], 0, None)
    return inter / np.maximum(area(box) + area(boxes) - inter, 1e-9)


def nms_class_aware(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou_thr: float,
                    max_det: int) -> np.ndarray:
    """Greedy NMS within each class. boxes (N,4) xyxy -> kept indices, best score first."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    suppressed = np.zeros(len(scores), bool)
    for i in order:
        if suppressed[i]:
            continue
        keep.append(int(i))
        if len(keep) >= max_det:
            break
        same = (classes == classes[i]) & ~suppressed
        same[i] = False
        idx = np.flatnonzero(same)
        if idx.size:
            suppressed[idx[iou_one_to_many(boxes[i], boxes[idx]) > iou_thr]] = True
    return np.array(keep, np.int64)


def decode_predictions(out0: np.ndarray, wanted: tuple[int, ...], score_thr: float, iou_thr: float,
                       max_det: int) -> RawDetections:
    """out0 (4+nc+32, A) -> filtered, NMS'd detections of the `wanted` class ids."""
    check_array("yolo output0", out0, (None, None))
    nc = out0.shape[0] - 4 - N_COEF
    if nc <= 0 or any(c >= nc for c in wanted):
        raise ModelError(f"yolo output0 has {out0.shape[0]} channels: expected 4 + classes + {N_COEF} "
                         f"with every wanted class id {wanted} < classes")
    p = out0.astype(np.float32, copy=False)
    cls_scores = p[4:4 + nc][list(wanted)]  # (k, A): only the wanted classes compete
    best = cls_scores.argmax(0)
    score = cls_scores[best, np.arange(p.shape[1])]
    sel = np.flatnonzero(score > score_thr)
    cx, cy, w, h = p[0, sel], p[1, sel], p[2, sel], p[3, sel]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)
    classes = np.asarray(wanted, np.int64)[best[sel]]
    keep = nms_class_aware(boxes, score[sel], classes, iou_thr, max_det) if sel.size else np.zeros(0, np.int64)
    return RawDetections(boxes[keep], score[sel][keep], classes[keep], p[4 + nc:, sel][:, keep].T)


def instance_masks(coeffs: np.ndarray, protos: np.ndarray, boxes_xyxy: np.ndarray,
                   in_w: int, in_h: int) -> np.ndarray:
    """coeffs (N,32) x protos (32,mh,mw) -> (N,mh,mw) probabilities, zero outside each box."""
    check_array("yolo protos", protos, (N_COEF, None, None))
    n = coeffs.shape[0]
    mh, mw = protos.shape[1:]
    if n == 0:
        return np.zeros((0, mh, mw), np.float32)
    logits = (coeffs.astype(np.float32) @ protos.reshape(N_COEF, -1).astype(np.float32)).reshape(n, mh, mw)
    prob = 1.0 / (1.0 + np.exp(-np.clip(logits, -50, 50)))
    # Crop to the box at prototype resolution (pixel centres inside the scaled box).
    xs = (np.arange(mw) + 0.5) * (in_w / mw)
    ys = (np.arange(mh) + 0.5) * (in_h / mh)
    b = boxes_xyxy
    inside = ((xs[None, None, :] >= b[:, 0, None, None]) & (xs[None, None, :] < b[:, 2, None, None]) &
              (ys[None, :, None] >= b[:, 1, None, None]) & (ys[None, :, None] < b[:, 3, None, None]))
    return np.where(inside, prob, 0.0).astype(np.float32)


def masks_to_frame(prob: np.ndarray, lb: Letterbox, in_w: int, in_h: int, frame_w: int, frame_h: int,
                   thr: float) -> np.ndarray:
    """(N,mh,mw) instance probabilities -> (N,H,W) bool at frame resolution."""
    out = np.zeros((prob.shape[0], frame_h, frame_w), bool)
    for i in range(prob.shape[0]):
        out[i] = unletterbox(prob[i], lb, in_w, in_h, frame_w, frame_h) > thr
    return out


def boxes_to_frame(boxes_xyxy: np.ndarray, lb: Letterbox, frame_w: int, frame_h: int) -> np.ndarray:
    """Model-input px boxes -> frame px boxes, clipped to the frame."""
    b = (boxes_xyxy - np.array([lb.pad_x, lb.pad_y, lb.pad_x, lb.pad_y])) / lb.scale
    return np.clip(b, 0, [frame_w, frame_h, frame_w, frame_h])


class YoloSegDetector:
    """Detector for any COCO classes (perception.detect.yolo.classes). Owned by the perception thread."""

    def __init__(self, cfg: PerceptionConfig, session: ModelSession | None = None):
        self.cfg = cfg
        self.wanted = class_ids(cfg.detect.yolo.classes)
        self.model = session or open_model(cfg.models_dir, cfg.detect.yolo.model, cfg.session)
        if "images" not in self.model.input_names or len(self.model.output_names) < 2:
            raise ModelError(f"{self.model.path}: not a YOLOv8-seg export (needs input 'images' and "
                             f"outputs output0, output1; has {self.model.input_names} -> "
                             f"{self.model.output_names})")
        shape = self.model.entry.inputs["images"]
        self.in_h, self.in_w = int(shape[2]), int(shape[3])
        self.last_ms: dict[str, float] = {}
        self.counts: dict[str, int] = {}  # Detector protocol; a raw model counts nothing

    def close(self) -> None:
        """Detector protocol: nothing to release (the session goes with the object)."""

    def warmup(self) -> None:
        ms = self.model.warmup()
        log.info("yolov8-seg warm (%.1f ms/run on %s)", ms, self.model.providers[0])

    def detect(self, frame: Frame) -> Mask:
        t0 = time.perf_counter_ns()
        h, w = frame.rgb.shape[:2]
        img, lb = letterbox(frame.rgb, self.in_w, self.in_h, 114)
        x = (img.transpose(2, 0, 1)[None].astype(np.float32)) * (1.0 / 255.0)
        t1 = time.perf_counter_ns()
        outs = self.model.run({"images": x})
        t2 = time.perf_counter_ns()
        out0 = np.asarray(outs[self.model.output_names[0]], np.float32)
        out1 = np.asarray(outs[self.model.output_names[1]], np.float32)
        if out0.ndim != 3 or out1.ndim != 4 or out1.shape[1] != N_COEF:
            raise ModelError(f"{self.model.path}: outputs {list(out0.shape)}, {list(out1.shape)} do not "
                             f"follow the YOLOv8-seg contract [1,4+nc+32,A], [1,32,mh,mw]")
        check_finite(self.model.entry.name, "output0", out0)
        check_finite(self.model.entry.name, "output1", out1)
        ycfg = self.cfg.detect.yolo
        raw = decode_predictions(out0[0], self.wanted, ycfg.score, ycfg.iou, ycfg.max_det)
        prob = instance_masks(raw.coeffs, out1[0], raw.boxes_xyxy, self.in_w, self.in_h)
        inst = masks_to_frame(prob, lb, self.in_w, self.in_h, w, h, self.cfg.detect.yolo.mask_threshold)
        dyn = dilate(inst.any(0) if len(inst) else np.zeros((h, w), bool), self.cfg.detect.dilate_px)
        fboxes = boxes_to_frame(raw.boxes_xyxy, lb, w, h)
        dets = tuple(Detection(int(c), COCO80[int(c)] if c < len(COCO80) else str(int(c)), float(s),
                               tuple(float(v) for v in b))
                     for c, s, b in zip(raw.classes, raw.scores, fboxes))
        t3 = time.perf_counter_ns()
        self.last_ms = {"pre": (t1 - t0) / 1e6, "infer": (t2 - t1) / 1e6, "post": (t3 - t2) / 1e6}
        return Mask(frame.frame_id, dyn, dets, "detector")
