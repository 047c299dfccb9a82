"""The frames of a run far off the ground truth, and why: which mask missed what.

For each pose whose error (after the SE(3) alignment of the ATE) is above a threshold, the masks
the run used (OUT/masks/, --save-masks) are compared with the ground truth (masks_gt/) on that
frame and the frames just before it (a pose goes wrong when the tracker takes a moving object's
features for the scene, and that error stays a few frames): the worst recall in that window
names the miss, how much of the missed area lies in a band along the image edge says whether it
was a person entering or leaving the view, and the static area masked says whether the mask
starved the tracker instead. A picture per frame (frame | the run's mask | ground-truth mask,
missed dynamic pixels red) goes beside the figures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair

# A band this wide (px) along the image edge holds what "entered or left through the edge".
EDGE_BAND_PX = 32
# Frames before a far-off frame whose masks may have caused it.
WINDOW_FRAMES = 5
# Below this recall, a frame's mask "missed" dynamic pixels; above this static fraction it
# "starved" the tracker.
MISS_RECALL = 0.9
STARVED_STATIC = 0.25


@dataclass(frozen=True, slots=True)
class FarFrame:
    """One frame above the threshold. The mask figures are those of `worst`, the frame of the
    window with the lowest recall (the frame itself when no frame before it missed more)."""

    name: str  # the frame's name (rgb timestamp), as its mask files
    index: int  # position in the sequence
    error_cm: float
    worst: str  # name of the window's frame with the lowest recall
    recall: float  # of `worst` (nan: no dynamic pixel in the whole window)
    missed_px: int
    missed_edge_fraction: float  # of missed_px, the share within EDGE_BAND_PX of the image edge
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


def mask_miss(pred: np.ndarray | None, gt: np.ndarray) -> tuple[float, int, float]:
    """pred (H,W) bool or None (nothing masked), gt (H,W) bool -> (recall (nan without dynamic
    pixels), missed dynamic px, share of them in the edge band)."""
    check_array("mask_miss gt", gt, (None, None), np.bool_)
    p = np.zeros_like(gt) if pred is None else pred
    check_image_pair("mask_miss pred/gt", p, gt)
    n_gt = int(np.count_nonzero(gt))
    if n_gt == 0:
        return float("nan"), 0, 0.0
    missed = gt & ~p
    n = int(np.count_nonzero(missed))
    edge = int(np.count_nonzero(missed & edge_band(*gt.shape))) / n if n else 0.0
    return 1.0 - n / n_gt, n, edge


def explain(recall: float, missed_px: int, edge_fraction: float, static_fraction: float,
            worst: str, name: str) -> str:
    """One line: why a frame is far off, from its window's mask figures."""
    if np.isnan(recall):
        return "no dynamic pixel in view: tracking drift, not a mask miss"
    where = "at the image edge" if edge_fraction >= 0.5 else "inside the image"
    at = "" if worst == name else f" (frame {worst}, before it)"
    if recall < MISS_RECALL:
        return (f"mask missed {100 * (1 - recall):.0f} % of the dynamic pixels{at}: {missed_px} px, "
                f"{100 * edge_fraction:.0f} % of them {where}")
    if static_fraction > STARVED_STATIC:
        return f"mask covers {100 * static_fraction:.0f} % of the static image: the tracker starved of features"
    return f"masks near ground truth (recall {recall:.2f}{at}): tracking error, not a mask miss"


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
        worst, worst_fig = name, (float("nan"), 0, 0.0)
        for j in range(i, max(0, i - window) - 1, -1):  # ties: the nearest frame
            p, g = masks(names[j])
            if g is None:
                continue
            fig = mask_miss(p, g)
            if not np.isnan(fig[0]) and (np.isnan(worst_fig[0]) or fig[0] < worst_fig[0]):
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
        out.append(FarFrame(name, i, float(e), worst, worst_fig[0], worst_fig[1], worst_fig[2], static,
                            explain(worst_fig[0], worst_fig[1], worst_fig[2], static, worst, name), png))
    return out
