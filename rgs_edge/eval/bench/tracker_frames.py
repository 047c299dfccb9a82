"""The frames of a run far off the ground truth, and why: which mask missed what.

For each pose whose error (after the SE(3) alignment of the ATE) is above a threshold, the masks
the run used (OUT/masks/, --save-masks) are compared with the ground truth (masks_gt/) on that
frame and the frames just before it (a pose goes wrong when the tracker takes a moving object's
features for the scene, and that error stays a few frames): the frame of that window whose mask
left the tracker the largest share of moving pixels names the miss (with people filling most of
the view, a mask missing 5 % of them can leave the tracker a view one fifth dynamic: recall
alone called that "near ground truth"), how much of the missed area lies in a band along the
image edge says whether it was a person entering or leaving the view, and the static area
masked says whether the mask starved the tracker instead. A picture per frame (frame | the run's
mask | ground-truth mask, missed dynamic pixels red) goes beside the figures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair

# A band this wide (px) along the image edge holds what "entered or left through the edge".
EDGE_BAND_PX = 32
# Frames before a far-off frame whose masks may have caused it.
WINDOW_FRAMES = 5
# Below this recall, or with at least this share of the pixels it leaves unmasked dynamic, a
# frame's mask "missed" dynamic pixels; above this static fraction it "starved" the tracker.
MISS_RECALL = 0.9
MISS_LEFT = 0.1
STARVED_STATIC = 0.25


class MaskMiss(NamedTuple):
    """What a frame's mask missed: recall (nan without dynamic pixels), missed dynamic px, the
    share of them within EDGE_BAND_PX of the image edge, and their share of the pixels the mask
    leaves unmasked (what the tracker sees)."""

    recall: float
    missed_px: int
    edge_fraction: float
    left_fraction: float


@dataclass(frozen=True, slots=True)
class FarFrame:
    """One frame above the threshold. The mask figures are those of `worst`, the frame of the
    window whose mask left the tracker the largest share of dynamic pixels (the frame itself
    when no frame before it left more)."""

    name: str  # the frame's name (rgb timestamp), as its mask files
    index: int  # position in the sequence
    error_cm: float
    worst: str  # name of the window's frame whose mask left the largest share of dynamic pixels
    recall: float  # of `worst` (nan: no dynamic pixel in the whole window)
    missed_px: int
    missed_edge_fraction: float  # of missed_px, the share within EDGE_BAND_PX of the image edge
    missed_left_fraction: float  # missed_px / the pixels `worst`'s mask leaves unmasked
    static_masked_fraction: float  # of the frame itself: static pixels masked / image
    why: str
    picture: str | None  # the PNG's path

    def to_dict(self) -> dict:
        return asdict(self)


def edge_band(h: int, w: int, px: int = EDGE_BAND_PX) -> np.ndarray:
    """(h,w) bool, True within `px` of the image edge."""
    band = np.ones((h, w), bool)
    if 2 * px < min(h, w):
        band[px:h - px, px:w - px] = False
    return band


def mask_miss(pred: np.ndarray | None, gt: np.ndarray) -> MaskMiss:
    """pred (H,W) bool or None (nothing masked), gt (H,W) bool -> MaskMiss."""
    check_array("mask_miss gt", gt, (None, None), np.bool_)
    p = np.zeros_like(gt) if pred is None else pred
    check_image_pair("mask_miss pred/gt", p, gt)
    n_gt = int(np.count_nonzero(gt))
    if n_gt == 0:
        return MaskMiss(float("nan"), 0, 0.0, 0.0)
    missed = gt & ~p
    n = int(np.count_nonzero(missed))
    edge = int(np.count_nonzero(missed & edge_band(*gt.shape))) / n if n else 0.0
    return MaskMiss(1.0 - n / n_gt, n, edge, n / max(int(np.count_nonzero(~p)), 1))


def explain(miss: MaskMiss, static_fraction: float, worst: str, name: str) -> str:
    """One line: why a frame is far off, from its window's mask figures (miss: of frame
    `worst`; static_fraction: of frame `name`)."""
    if np.isnan(miss.recall):
        return "no dynamic pixel in view: tracking drift, not a mask miss"
    where = "at the image edge" if miss.edge_fraction >= 0.5 else "inside the image"
    at = "" if worst == name else f" (frame {worst}, before it)"
    if miss.recall < MISS_RECALL or miss.left_fraction >= MISS_LEFT:
        return (f"mask missed {100 * (1 - miss.recall):.0f} % of the dynamic pixels{at}: {miss.missed_px} px, "
                f"{100 * miss.left_fraction:.0f} % of what it left the tracker, "
                f"{100 * miss.edge_fraction:.0f} % of them {where}")
    if static_fraction > STARVED_STATIC:
        return f"mask covers {100 * static_fraction:.0f} % of the static image: the tracker starved of features"
    return (f"masks near ground truth (recall {miss.recall:.2f}, {100 * miss.left_fraction:.0f} % of what "
            f"they left the tracker dynamic{at}): tracking error, not a mask miss")


def picture(rgb: np.ndarray, pred: np.ndarray | None, gt: np.ndarray) -> np.ndarray:
    """(H,3W,3) uint8 RGB: frame | the run's mask over the frame (masked blue, missed dynamic
    pixels red) | ground-truth mask over the frame (green)."""
    check_array("picture rgb", rgb, (None, None, 3), np.uint8)
    check_image_pair("picture rgb/gt", rgb, gt)
    p = np.zeros_like(gt) if pred is None else pred
    check_image_pair("picture pred/gt", p, gt)
    dim = (rgb.astype(np.float32) * 0.5).astype(np.uint8)
    own = dim.copy()
    own[p] = (0.5 * own[p] + (0, 0, 127)).astype(np.uint8)
    own[gt & ~p] = (255, 0, 0)
    gtp = dim.copy()
    gtp[gt] = (0.5 * gtp[gt] + (0, 127, 0)).astype(np.uint8)
    return np.concatenate([rgb, own, gtp], axis=1)


def frame_names(seq: Path) -> tuple[list[str], np.ndarray, list[str]]:
    """The sequence's frames in order (rgb.txt): (names = rgb timestamps as written, timestamps
    s (N,), rgb file paths relative to seq)."""
    names, files = [], []
    for line in (Path(seq) / "rgb.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            ts, rel = line.split()[:2]
            names.append(ts)
            files.append(rel)
    return names, np.array([float(n) for n in names], np.float64), files


def far_frames(seq: Path, run: Path, t_s: np.ndarray, err_cm: np.ndarray, thr_cm: float,
               pictures: Path | None, window: int = WINDOW_FRAMES) -> list[FarFrame]:
    """The poses of run (t_s (N,), err_cm (N,), from trajectory_metrics.frame_errors_cm) above
    thr_cm, each explained from run/masks/ against seq/masks_gt/; with `pictures`, one PNG per
    frame there (<run folder name>_<frame>.png). Empty when seq has no masks_gt/."""
    from rgs_edge.io.atomic import atomic_write_bytes
    from rgs_edge.io.masks import read_mask_png

    seq, run = Path(seq), Path(run)
    if not (seq / "masks_gt").is_dir():
        return []
    names, ts, files = frame_names(seq)

    def masks(name: str) -> tuple[np.ndarray | None, np.ndarray | None]:
        g, p = seq / "masks_gt" / f"{name}.png", run / "masks" / f"{name}.png"
        return (read_mask_png(p) if p.is_file() else None), (read_mask_png(g) if g.is_file() else None)

    out = []
    for t, e in zip(np.asarray(t_s), np.asarray(err_cm)):
        if not e > thr_cm:
            continue
        i = int(np.argmin(np.abs(ts - t)))
        name = names[i]
        worst, worst_fig = name, MaskMiss(float("nan"), 0, 0.0, 0.0)
        for j in range(i, max(0, i - window) - 1, -1):  # ties: the nearest frame
            p, g = masks(names[j])
            if g is None:
                continue
            fig = mask_miss(p, g)
            if not np.isnan(fig.recall) and (np.isnan(worst_fig.recall) or fig.left_fraction > worst_fig.left_fraction):
                worst, worst_fig = names[j], fig
        p, g = masks(name)
        static = float(np.count_nonzero(p & ~g)) / g.size if p is not None and g is not None else 0.0
        png = None
        if pictures is not None and g is not None:
            from rgs_edge.io.images import read_rgb

            rgb = read_rgb(seq / files[i])
            ok, buf = cv2.imencode(".png", cv2.cvtColor(picture(rgb, p, g), cv2.COLOR_RGB2BGR))
            if ok:
                Path(pictures).mkdir(parents=True, exist_ok=True)
                png = Path(pictures) / f"{run.name}_{name}.png"
                atomic_write_bytes(png, buf.tobytes())
                png = str(png)
        out.append(FarFrame(name, i, float(e), worst, worst_fig.recall, worst_fig.missed_px, worst_fig.edge_fraction,
                            worst_fig.left_fraction, static, explain(worst_fig, static, worst, name), png))
    return out
