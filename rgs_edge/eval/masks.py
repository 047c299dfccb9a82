"""The one mask scorer: dynamic masks against ground-truth masks (masks_gt/).

Only frames whose ground truth has a dynamic pixel are scored. Per-frame figures (recall, IoU)
are averaged over those frames; pooled figures sum pixels over all of them, so a person half out
of view weighs less than one filling the frame. A frame without a predicted mask counts as an
empty mask (nothing masked), never as skipped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from rgs_edge.errors import ShapeError


@dataclass(frozen=True, slots=True)
class MaskScore:
    frames_scored: int  # frames with at least one dynamic ground-truth pixel
    recall: float  # mean over frames of the fraction of dynamic pixels masked (nan: no frame)
    recall_pooled: float  # all masked dynamic pixels / all dynamic pixels
    recall_min: float  # the worst frame's recall
    iou: float  # mean over frames
    iou_pooled: float
    precision_pooled: float  # all masked dynamic pixels / all masked pixels (0 when nothing masked)
    iou_propagated: float  # the same two over frames whose mask was propagated, not detected
    recall_propagated: float
    # static pixels masked, as a fraction of the image, averaged over every frame with ground
    # truth (dynamic pixels or not): on a static sequence the only figure
    static_masked_fraction: float
    # ... split by distance to the nearest truly dynamic pixel: within STATIC_BANDS_PX[0] (what
    # a mask's dilation covers), up to STATIC_BANDS_PX[1] (a mask lagging or grown), farther
    # (or in a frame with nothing dynamic: a false detection or motion region); each a
    # fraction of the image averaged like static_masked_fraction, the three summing to it.
    static_masked_bands: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    def to_dict(self) -> dict:
        return asdict(self)


def score_masks(pred: Sequence[np.ndarray | None], gt: Sequence[np.ndarray | None],
                propagated: Sequence[bool] | None = None) -> MaskScore:
    """pred, gt: per frame (H,W) bool masks (True = dynamic), same length; pred None = nothing
    masked, gt None = no ground truth (not scored). propagated: per frame, whether the mask was
    propagated rather than detected (for the *_propagated figures)."""
    if len(pred) != len(gt) or (propagated is not None and len(propagated) != len(gt)):
        raise ShapeError(f"score_masks: {len(pred)} predicted masks, {len(gt)} ground-truth masks"
                         + ("" if propagated is None else f", {len(propagated)} propagated flags")
                         + ": one of each per frame")
    rec, iou, rec_p, iou_p, static, bands = [], [], [], [], [], []
    tp_all = gt_all = pred_all = union_all = 0
    for i, (p, g) in enumerate(zip(pred, gt)):
        if g is None:
            continue
        if p is None:
            p = np.zeros_like(g)
        if p.shape != g.shape:
            raise ShapeError(f"score_masks: frame {i}: predicted mask {p.shape}, ground truth {g.shape}")
        wrong = p & ~g
        static.append(np.count_nonzero(wrong) / g.size)
        bands.append(_static_bands(wrong, g))
        if not g.any():
            continue
        tp = int(np.count_nonzero(p & g))
        n_g, n_p, n_u = int(np.count_nonzero(g)), int(np.count_nonzero(p)), int(np.count_nonzero(p | g))
        r, j = tp / n_g, tp / n_u
        rec.append(r)
        iou.append(j)
        if propagated is not None and propagated[i]:
            rec_p.append(r)
            iou_p.append(j)
        tp_all, gt_all, pred_all, union_all = tp_all + tp, gt_all + n_g, pred_all + n_p, union_all + n_u

    def mean(xs: list[float]) -> float:
        return float(np.mean(xs)) if xs else math.nan

    return MaskScore(frames_scored=len(rec), recall=mean(rec),
                     recall_pooled=tp_all / gt_all if gt_all else math.nan,
                     recall_min=float(np.min(rec)) if rec else math.nan, iou=mean(iou),
                     iou_pooled=tp_all / union_all if union_all else math.nan,
                     precision_pooled=tp_all / pred_all if pred_all else 0.0,
                     iou_propagated=mean(iou_p), recall_propagated=mean(rec_p),
                     static_masked_fraction=mean(static),
                     static_masked_bands=tuple(float(v) for v in np.mean(bands, axis=0)) if bands
                     else (math.nan, math.nan, math.nan))


STATIC_BANDS_PX = (10.0, 30.0)


def _static_bands(wrong: np.ndarray, gt: np.ndarray) -> tuple[float, float, float]:
    """Fractions of the image of `wrong` (H,W) bool within STATIC_BANDS_PX[0], between the two,
    and beyond STATIC_BANDS_PX[1] of the nearest pixel of gt (H,W) bool."""
    n = wrong.size
    if not wrong.any():
        return 0.0, 0.0, 0.0
    if not gt.any():
        return 0.0, 0.0, np.count_nonzero(wrong) / n
    d = cv2.distanceTransform((~gt).view(np.uint8), cv2.DIST_L2, 5)[wrong]
    near, mid = STATIC_BANDS_PX
    a = np.count_nonzero(d <= near)
    b = np.count_nonzero(d <= mid) - a
    return a / n, b / n, (d.size - a - b) / n


def score_mask_dir(used_dir: Path, gt_dir: Path, only_used: bool = False) -> MaskScore | None:
    """The masks a run used (OUT/masks/<name>.png, from --save-masks) against gt_dir/<name>.png.
    None when gt_dir is absent or empty (a static sequence: frames_scored 0, static_masked_fraction).
    A frame without a saved mask counts as nothing masked; with only_used it is not scored (a
    real-time run's dropped frames: never tracked, so no mask of theirs reached the tracker)."""
    from rgs_edge.io.masks import read_mask_png

    used_dir, gt_dir = Path(used_dir), Path(gt_dir)
    if not gt_dir.is_dir():
        return None
    gts, preds = [], []
    for gt_path in sorted(gt_dir.glob("*.png")):
        g = read_mask_png(gt_path)
        used_path = used_dir / gt_path.name
        if only_used and not used_path.is_file():
            continue
        gts.append(g)
        preds.append(read_mask_png(used_path) if used_path.is_file() else None)
    if not gts:
        return None
    return score_masks(preds, gts)


RECALL_HEADER = "recall px/fr"


def fmt_recall(score: MaskScore | None) -> str:
    """'0.984/0.945' (recall pooled / mean of per-frame recalls) for a table cell, '-' without."""
    return "-" if score is None or score.frames_scored == 0 else f"{score.recall_pooled:.3f}/{score.recall:.3f}"
