"""Dynamic regions from the tracker's residuals: matched keypoints the camera pose cannot explain.

A keypoint that matched a map point but whose reprojection the frame's pose rejects is either a
mismatch (scattered over the image, one here and one there) or sits on something that moved on
its own since the map point was made: a person the segmenter missed at one keyframe, whose
features entered the map and now move with the person. Those outliers come in clusters. Each
cluster (points with enough outlier neighbours within a radius) becomes a region: discs around
its points, closed. The mask scheduler (perception/cadence.py) carries the regions of the newest
tracked frames to the frame being masked, as it carries detections. Pure functions.
"""

from __future__ import annotations

import cv2
import numpy as np

from rgs_edge.core.checks import check_array


def clustered(outliers_px: np.ndarray, radius_px: float, min_points: int,
              residual_tol_px: float) -> np.ndarray:
    """(N,) bool: the outlier has at least min_points - 1 others within radius_px whose residual
    differs from its own by at most max(residual_tol_px, 30 % of its length): moving together.

    outliers_px (N,4) float px (u, v, du, dv) as TrackResult.outliers_px. Pairwise (N is one
    frame's outliers: tens to a few hundred)."""
    check_array("residual outliers_px", outliers_px, (None, 4))
    n = outliers_px.shape[0]
    if n < max(1, min_points):
        return np.zeros(n, bool)
    uv, r = outliers_px[:, :2], outliers_px[:, 2:]
    near = ((uv[:, None, :] - uv[None, :, :]) ** 2).sum(-1) <= float(radius_px) ** 2
    tol = np.maximum(float(residual_tol_px), 0.3 * np.linalg.norm(r, axis=1))
    alike = np.linalg.norm(r[:, None, :] - r[None, :, :], axis=-1) <= tol[:, None]
    return (near & alike).sum(1) >= int(min_points)  # counts the point itself


def residual_region(outliers_px: np.ndarray, height: int, width: int, radius_px: int,
                    min_points: int, residual_tol_px: float) -> np.ndarray:
    """(height,width) bool: discs of radius_px around the clustered outliers (see `clustered`),
    closed with a disc of the same size so a cluster's discs join into one region."""
    out = np.zeros((height, width), bool)
    keep = clustered(outliers_px, radius_px, min_points, residual_tol_px)
    if not keep.any():
        return out
    r = max(1, int(radius_px))
    uv = np.rint(outliers_px[keep, :2]).astype(np.int64)
    # The closing only inside the discs' box grown by 2r + 1 (a full-frame closing with a disc
    # of 49 px cost tens of ms): the dilation stays within r of the discs, and the erosion of
    # those pixels never reaches the crop's edge, so the crop gives the full frame's result.
    m = 2 * r + 1
    x0, y0 = max(0, int(uv[:, 0].min()) - r - m), max(0, int(uv[:, 1].min()) - r - m)
    x1, y1 = min(width, int(uv[:, 0].max()) + r + m + 1), min(height, int(uv[:, 1].max()) + r + m + 1)
    if x0 >= x1 or y0 >= y1:
        return out  # every cluster outside the image
    crop = np.zeros((y1 - y0, x1 - x0), np.uint8)
    for u, v in uv:
        cv2.circle(crop, (int(u) - x0, int(v) - y0), r, 1, -1)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    out[y0:y1, x0:x1] = cv2.morphologyEx(crop, cv2.MORPH_CLOSE, k).view(bool)
    return out
