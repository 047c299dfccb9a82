"""One-off, reproducible script that cuts the person assets out of real photographs.

Run once (needs ../shared and scikit-image); its outputs are committed in `assets/` so the
generator itself never needs ../shared:

    .venv/bin/python -m rgs_edge.sources.synth.make_assets --shared ../shared

* `person_tum_walking_xyz.png`: the standing man of TUM fr3/walking_xyz frame 1341846313.553992,
  cut out with the YOLACT person mask that ships beside that frame in ../shared (CC BY 4.0, TUM CVG).
* `person_astronaut.png`: scikit-image's astronaut photo (public domain, NASA), cut out with
  GrabCut started from hand-placed sure-foreground / sure-background regions (below).

Both photos end above the knee / at the waist. A walker needs legs down to the floor, so each
cutout is extended downwards by mirroring its lowest rows into a hip-wide band (the "synthetic
rows", recorded in people.json): visibly a completion, not a photo, and said so in ATTRIBUTION.md.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import cv2
import numpy as np

from rgs_edge.errors import SourceError
from rgs_edge.io.atomic import atomic_write_json
from rgs_edge.io.images import write_png

log = logging.getLogger(__name__)

ASSETS = Path(__file__).resolve().parent / "assets"
TUM_FRAME = "tum_rgbd/rgbd_dataset_freiburg3_walking_xyz/rgb/1341846313.553992.png"
TUM_MASK = "tum_rgbd/rgbd_dataset_freiburg3_walking_xyz/masks/yolact_person/1341846313.553992.png"


def feathered_alpha(fg: np.ndarray, sigma_px: float) -> np.ndarray:
    """(H,W) bool foreground -> (H,W) uint8 alpha, eroded 1 px then blurred (soft matte edge)."""
    m = cv2.erode(fg.astype(np.uint8) * 255, np.ones((3, 3), np.uint8))
    a = cv2.GaussianBlur(m.astype(np.float32), (0, 0), sigma_px)
    return np.clip(a, 0, 255).astype(np.uint8)


def extend_legs(rgba: np.ndarray, extra_px: int, band_px: int, src_box: tuple[int, int, int, int],
                centre: int | None = None) -> np.ndarray:
    """Append `extra_px` rows below an RGBA cutout, filled by mirror-tiling the patch
    `src_box` = (x0, y0, x1, y1) (crop pixels, e.g. trousers), kept only inside a `band_px`-wide
    band centred on `centre` (default: the body's bottom row); legs are narrower than shoulders."""
    h, w = rgba.shape[:2]
    x0, y0, x1, y1 = src_box
    patch = rgba[y0:y1, x0:x1, :3]
    row = np.concatenate([patch] * (w // (x1 - x0) + 1), axis=1)[:, :w]
    reps = int(np.ceil(extra_px / (y1 - y0)))
    tiles = [row[::-1] if i % 2 == 0 else row for i in range(reps)]
    ext_rgb = np.concatenate(tiles, axis=0)[:extra_px]
    ext = np.dstack([ext_rgb, np.full(ext_rgb.shape[:2], 255, np.uint8)])
    if centre is None:
        cols = np.nonzero(rgba[h - 1, :, 3] > 128)[0]
        centre = int(cols.mean()) if cols.size else w // 2
    row = np.roll(row, centre - (x1 - x0) // 2, axis=1)  # patch centred on the legs
    band = np.zeros(w, np.float32)
    band[max(0, centre - band_px // 2): centre + band_px // 2] = 1.0
    band = cv2.GaussianBlur(band[None, :], (0, 0), 3.0)[0]
    # Taper the band slightly towards the feet.
    taper = np.linspace(1.0, 0.8, extra_px, dtype=np.float32)[:, None]
    xs = (np.arange(w, dtype=np.float32)[None, :] - centre) / np.maximum(taper, 1e-3) + centre
    band2d = np.interp(xs, np.arange(w), band)
    ext[..., 3] = (ext[..., 3].astype(np.float32) * band2d).astype(np.uint8)
    return np.concatenate([rgba, ext], axis=0)


def cut_tum_person(shared: Path) -> tuple[np.ndarray, dict]:
    """The standing man (largest mask component) of fr3/walking_xyz frame #0."""
    bgr = cv2.imread(str(shared / "data" / TUM_FRAME), cv2.IMREAD_COLOR)
    mask = cv2.imread(str(shared / "data" / TUM_MASK), cv2.IMREAD_GRAYSCALE)
    if bgr is None or mask is None:
        raise SourceError(f"cannot read {shared / 'data' / TUM_FRAME} or its mask; pass --shared DIR")
    n, lab, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8))
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = stats[k, :4]
    fg = lab == k
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    alpha = feathered_alpha(fg, 1.2)
    rgba = np.dstack([rgb, alpha])[y:y + h, x:x + w]
    # Metric scale: head top at 1.80 m, belt (row ~330 of the frame) at 1.00 m above the floor.
    px_per_m = (330 - y) / 0.80
    bottom_m = 1.80 - h / px_per_m
    extra = int(round(bottom_m * px_per_m))
    out = extend_legs(rgba, extra, band_px=int(0.36 * px_per_m), src_box=(10, h - 60, 75, h))
    meta = dict(file="person_tum_walking_xyz.png", height_m=1.80, px_per_m=px_per_m,
                synthetic_from_row=int(h), source=TUM_FRAME, licence="CC BY 4.0")
    return out, meta


def cut_astronaut() -> tuple[np.ndarray, dict]:
    """skimage's astronaut (Eileen Collins), GrabCut from hand-placed seeds."""
    from skimage import data

    rgb = data.astronaut()
    cv2.setRNGSeed(0)
    m = np.full(rgb.shape[:2], cv2.GC_PR_BGD, np.uint8)
    # Sure background: image border, flag, shuttle model, table, wall beside the neck.
    m[:, :12] = 0
    m[:8, :] = 0
    m[:, 505:] = 0
    for (x0, y0, x1, y1) in [(360, 0, 511, 265), (300, 0, 511, 40), (0, 0, 150, 120), (0, 0, 95, 200),
                             (370, 275, 511, 330)]:
        cv2.rectangle(m, (x0, y0), (x1, y1), cv2.GC_BGD, -1)
    cv2.fillPoly(m, [np.array([(272, 118), (360, 118), (360, 200), (306, 200), (290, 172), (272, 160)])],
                 cv2.GC_BGD)
    # Sure foreground: head, neck ring, torso and arms, the helmet she holds.
    cv2.ellipse(m, (228, 95), (55, 70), 0, 0, 360, cv2.GC_FGD, -1)
    cv2.rectangle(m, (140, 160), (268, 290), cv2.GC_FGD, -1)
    cv2.fillPoly(m, [np.array([(60, 300), (340, 300), (350, 512), (40, 512)])], cv2.GC_FGD)
    cv2.rectangle(m, (28, 290), (70, 420), cv2.GC_FGD, -1)
    cv2.ellipse(m, (395, 440), (100, 80), 0, 0, 360, cv2.GC_FGD, -1)
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.grabCut(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), m, None, bgd, fgd, 8, cv2.GC_INIT_WITH_MASK)
    fg = (m == cv2.GC_FGD) | (m == cv2.GC_PR_FGD)
    ys, xs = np.nonzero(fg)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    rgba = np.dstack([rgb, feathered_alpha(fg, 1.2)])[y0:y1, x0:x1]
    # Metric scale: head (hair top to chin, ~140 px) is ~0.24 m; she is ~1.66 m tall.
    px_per_m = 140 / 0.24
    h = y1 - y0
    bottom_m = 1.66 - h / px_per_m
    extra = int(round(bottom_m * px_per_m))
    # Trousers: the plain orange suit below the neck ring (original pixels x 50..230, y 300..345).
    out = extend_legs(rgba, extra, band_px=int(0.34 * px_per_m),
                      src_box=(50 - x0, 300 - y0, 230 - x0, 345 - y0), centre=int(200 - x0))
    meta = dict(file="person_astronaut.png", height_m=1.66, px_per_m=px_per_m,
                synthetic_from_row=int(h), source="skimage.data.astronaut", licence="public domain")
    return out, meta


def downscale(rgba: np.ndarray, meta: dict, max_h: int) -> tuple[np.ndarray, dict]:
    """Keep the committed PNGs small: at most `max_h` rows."""
    s = min(1.0, max_h / rgba.shape[0])
    if s < 1.0:
        rgba = cv2.resize(rgba, (int(round(rgba.shape[1] * s)), int(round(rgba.shape[0] * s))),
                          interpolation=cv2.INTER_AREA)
        meta = dict(meta, px_per_m=meta["px_per_m"] * s,
                    synthetic_from_row=int(round(meta["synthetic_from_row"] * s)))
    return rgba, meta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[4] / "shared")
    ap.add_argument("--out", type=Path, default=ASSETS)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    metas = []
    for rgba, meta in (cut_tum_person(args.shared), cut_astronaut()):
        rgba, meta = downscale(rgba, meta, max_h=720)
        meta["px_per_m"] = round(float(meta["px_per_m"]), 3)
        bgra = cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA)
        write_png(args.out / meta["file"], bgra)
        metas.append(meta)
        logging.info("wrote %s (%dx%d)", meta["file"], rgba.shape[1], rgba.shape[0])
    atomic_write_json(args.out / "people.json", metas, indent=2)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    main()
