"""OpenCV's DIS optical flow on any image shape.

cv2.DISOpticalFlow takes its pyramid's depth from the image's width; on an image short for its
width (fewer than 16 rows at 40 columns or more, and with the fast preset fewer than 32 rows at
80 or more) a level ends up smaller than a patch and the call crashes the process (SIGSEGV with
OpenCV 5.1) or raises; under 12 px on a side it refuses the image. Such shapes are ordinary
here: the box around a mask region along the image's top or bottom edge, a strip of a person.
DIS is run on them transposed (tall and narrow, a shape it handles: the flow's components
swap back), and images under 12 px are padded (edge pixels replicated) and the flow cropped.
Every other shape goes to DIS as it is, so its flow is exactly OpenCV's.
"""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.checks import check_array, check_image_pair

MIN_SIDE_PX = 12  # DIS refuses smaller images


def dis_transposed(h: int, w: int) -> bool:
    """Whether an h x w image goes to DIS transposed (the shapes it fails on)."""
    return (h < 16 and w >= 40) or (h < 32 and w >= 80)


def dis_calc(dis: cv2.DISOpticalFlow, gray0: np.ndarray, gray1: np.ndarray,
             init: np.ndarray | None = None) -> np.ndarray:
    """gray0, gray1 (H,W) uint8 -> (H,W,2) float32 flow (dx, dy) px: gray0(y, x) ~ gray1(y + dy, x + dx).
    init: (H,W,2) float32 flow DIS starts from (finite; None = zero), e.g. the flow a known
    camera motion predicts: DIS searches around it, so a periodic texture's match is the one
    nearest the prediction, not whichever period the zero start falls closest to."""
    check_array("DIS gray0", gray0, (None, None), np.uint8)
    check_image_pair("DIS gray0/gray1", gray0, gray1)
    h, w = gray0.shape
    if init is not None:
        check_array("DIS init", init, (h, w, 2), np.float32)
    rows, cols = max(h, MIN_SIDE_PX), max(w, MIN_SIDE_PX)
    a, b = np.ascontiguousarray(gray0), np.ascontiguousarray(gray1)
    f0 = None if init is None else np.array(init, np.float32, order="C")  # DIS writes into it
    if (rows, cols) != (h, w):
        a, b = (cv2.copyMakeBorder(g, 0, rows - h, 0, cols - w, cv2.BORDER_REPLICATE) for g in (a, b))
        if f0 is not None:
            f0 = cv2.copyMakeBorder(f0, 0, rows - h, 0, cols - w, cv2.BORDER_REPLICATE)
    if not dis_transposed(rows, cols):
        f = dis.calc(a, b, f0)
    else:
        f0 = None if f0 is None else np.ascontiguousarray(f0.transpose(1, 0, 2)[..., ::-1])
        f = dis.calc(np.ascontiguousarray(a.T), np.ascontiguousarray(b.T), f0).transpose(1, 0, 2)[..., ::-1]
    return f if f.shape[:2] == (h, w) and f.flags.c_contiguous else np.ascontiguousarray(f[:h, :w])
