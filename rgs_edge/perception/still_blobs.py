"""Class blobs that never move: a segmenter's false positive on a static object is spared.

The person segmenter also fires on things that are no person (a table top of skin-like colour, a
coat over a chair). The flush check drops the flat ones (pictures on a wall); these stand in the
room like a person, and class_or_motion masks them for the whole run: static scene the tracker
loses.

Each detection's blobs are followed in world coordinates: a blob's front points (the nearer half
of its back-projected depth, placed with the tracked pose) continue the track whose last place
is nearest. A track keeps the voxels (voxel_m) its blob filled when first seen. A detection
whose blob fills (or neighbours) less than min_overlap of them, and lies outside them for more
than min_overlap of its own voxels, finds it off its first place; after off_detections of
those, or once the motion check flags motion_share of the blob, the track has moved, for good.
A walking person leaves the place they were first seen empty; the segmenter's blob on a static
object flickers over its parts, and a part fills little of the first place but lies in it.
Neither a centroid nor either share alone tells them apart: the part of a large object that the
view shows shifts by decimetres as the camera moves, and a blob first seen small grows, while
what it filled stays filled.

A blob whose track has been seen for min_s and never moved is spared (taken out of the class
mask) when the detector is unsure of it: its detections score max_score or less. The segmenter's
mean person probability over a blob is far lower on such objects than on a person, so a person
standing still stays masked, however long they stand; one who walked in and stopped has moved
anyway. A spared blob that starts to move is masked again. The motion check, which runs on
every mask, still flags whatever a spared blob does.

Pure functions (blob_points_w, associate, without_blobs) inside a small stateful shell
(StillBlobs), owned by the perception thread.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.core.types import Detection, Mask
from rgs_edge.perception.config import StillConfig
from rgs_edge.perception.masks import components


@dataclass(frozen=True, slots=True)
class StillTrack:
    """A blob followed over detections: the voxels it filled when first seen (sorted int64 keys,
    voxel_keys), where it was last seen (world centroid, m), when (sensor time, s), how many
    detections found it off its first voxels, and whether it moved (that many reached
    off_detections; for good)."""

    anchor_keys: np.ndarray
    last_w: np.ndarray
    t_first_s: float
    t_last_s: float
    n_off: int
    moved: bool


_KEY_BITS = 21  # per axis: +-1 million voxels (100 km at 0.1 m) around the origin
_OFFSET = 1 << (_KEY_BITS - 1)
_NEIGHBOURS = np.array([[dx, dy, dz] for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)], np.int64)


def _pack(ijk: np.ndarray) -> np.ndarray:
    ijk = ijk + _OFFSET
    return (ijk[:, 0] << (2 * _KEY_BITS)) | (ijk[:, 1] << _KEY_BITS) | ijk[:, 2]


def _unpack(keys: np.ndarray) -> np.ndarray:
    mask = (1 << _KEY_BITS) - 1
    return np.stack([keys >> (2 * _KEY_BITS), (keys >> _KEY_BITS) & mask, keys & mask], axis=1) - _OFFSET


def voxel_keys(p_w: np.ndarray, voxel_m: float, neighbours: bool = False) -> np.ndarray:
    """Points (N,3) world m -> the sorted unique int64 keys of the voxel_m voxels they fall in
    (with neighbours: and of the 26 voxels around each)."""
    check_array("still points", p_w, (None, 3))
    keys = np.unique(_pack(np.floor(p_w / voxel_m).astype(np.int64)))  # first: points share voxels
    return with_neighbours(keys) if neighbours else keys


def with_neighbours(keys: np.ndarray) -> np.ndarray:
    """Sorted unique voxel keys -> those voxels and the 26 around each (sorted, unique)."""
    return np.unique(_pack((_unpack(keys)[:, None, :] + _NEIGHBOURS[None]).reshape(-1, 3)))


def still_filled(anchor_keys: np.ndarray, p_w: np.ndarray, voxel_m: float) -> float:
    """Share of the voxels anchor_keys (sorted, voxel_keys) that the points (N,3) fill or
    neighbour; 0 without points."""
    if p_w.shape[0] == 0:
        return 0.0
    return _filled(anchor_keys, voxel_keys(p_w, voxel_m))


def _filled(anchor_keys: np.ndarray, keys: np.ndarray) -> float:
    """still_filled on the blob's own voxel keys (sorted, unique; none: 0): the share of
    anchor_keys in or next to keys (either may be the first place)."""
    if keys.size == 0 or anchor_keys.size == 0:
        return 0.0
    return float(np.isin(anchor_keys, with_neighbours(keys), assume_unique=True).mean())


def blob_points_w(dynamic: np.ndarray, depth_m: np.ndarray, K: np.ndarray, T_wc: np.ndarray,
                  step: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Blobs of a class mask and where they stand, on the grid of every step-th pixel (a blob's
    place needs no finer sampling, and labelling the full image costs several times more).

    dynamic (H,W) bool, depth_m (H,W) float32 (0 = none), K (3,3), T_wc (4,4) -> (labels
    (ceil(H/step), ceil(W/step)) int32 of the 8-connected blobs of the grid, 0 = outside; their
    boxes in frame px and grid areas (n+1, 5) int (x, y, w, h, samples; row 0 the background);
    per blob its front points (M,3) world m: the nearer half of its back-projected depth, (0,3)
    for a blob without depth)."""
    check_array("still dynamic", dynamic, (None, None), np.bool_)
    check_array("still depth_m", depth_m, dynamic.shape, np.float32)
    check_array("still T_wc", T_wc, (4, 4))
    s = max(1, int(step))
    n, lab, stats = components(np.ascontiguousarray(dynamic[::s, ::s]))
    boxes = stats[:, :5].astype(np.int64)
    boxes[:, :4] *= s
    pts = [np.zeros((0, 3))] * (n - 1)
    if n <= 1:
        return lab, boxes, pts
    d = depth_m[::s, ::s]
    v, u = np.nonzero((lab > 0) & (d > 0))
    z = d[v, u].astype(np.float64)
    ids = lab[v, u]
    p_c = np.stack([(u * s - K[0, 2]) / K[0, 0] * z, (v * s - K[1, 2]) / K[1, 1] * z, z], axis=1)
    p_w = p_c @ T_wc[:3, :3].T + T_wc[:3, 3]
    order = np.argsort(ids, kind="stable")
    ids, p_w, z = ids[order], p_w[order], z[order]
    starts = np.searchsorted(ids, np.arange(1, n))
    ends = np.searchsorted(ids, np.arange(1, n), side="right")
    for i, (a, b) in enumerate(zip(starts, ends)):
        if b > a:
            # The blob's front: the mask's margin spills onto the floor and the wall behind it,
            # farther away, and as much of it as the view shows; the object itself is nearest.
            pts[i] = p_w[a:b][z[a:b] <= np.median(z[a:b])]
    return lab, boxes, pts


def without_blobs(dynamic: np.ndarray, grid_labels: np.ndarray, drop: np.ndarray, step: int) -> np.ndarray:
    """dynamic (H,W) bool without its 8-connected blobs that hold a grid sample (every step-th
    pixel, labelled grid_labels) of a blob with drop[label] (n+1,) bool set."""
    n, lab, _ = components(dynamic)
    s = max(1, int(step))
    sampled = lab[::s, ::s]
    gone = np.zeros(n, bool)
    gone[sampled[drop[grid_labels]]] = True
    gone[0] = False
    return dynamic & ~gone[lab]


def associate(tracks: list[StillTrack], points_w: list[np.ndarray], t_s: float,
              cfg: StillConfig, moving: np.ndarray | None = None) -> tuple[list[StillTrack], list[int | None]]:
    """Blobs of one detection (their front points, blob_points_w) onto the tracks: nearest last
    place (median of the points) within cfg.assoc_m, each track taken once, nearest pairs first;
    a matched blob that fills (or neighbours) less than cfg.min_overlap of the track's first
    voxels, and has less than cfg.min_overlap of its own in them (or next to them), is off them,
    and the track's cfg.off_detections-th such blob marks it moved (decided only between blobs
    of cfg.min_voxels voxels or more: a track first seen smaller gathers its first voxels over
    its next blobs). moving (n,) bool: blobs the motion check saw move, whose
    tracks are moved at once. Unmatched blobs start tracks; tracks unseen for cfg.forget_s are
    dropped; blobs without points match nothing and start nothing. -> (the new track list, per
    blob its index in that list or None)."""
    n = len(points_w)
    centroids_w = np.array([np.median(p, axis=0) if p.shape[0] else np.full(3, np.nan) for p in points_w]
                           ).reshape(n, 3)
    alive = [t for t in tracks if t_s - t.t_last_s <= cfg.forget_s]
    slot: list[int | None] = [None] * n
    if alive and n:
        last = np.stack([t.last_w for t in alive])
        dist = np.linalg.norm(centroids_w[:, None, :] - last[None, :, :], axis=2)
        dist[~np.isfinite(dist)] = np.inf
        used = set()
        for flat in np.argsort(dist, axis=None):
            b, k = divmod(int(flat), len(alive))
            if dist[b, k] > cfg.assoc_m:
                break
            if slot[b] is None and k not in used:
                slot[b] = k
                used.add(k)
    out = list(alive)
    for b in range(n):
        c = centroids_w[b]
        if not np.isfinite(c).all():
            continue
        seen_moving = bool(moving is not None and moving[b])
        if slot[b] is None:
            out.append(StillTrack(voxel_keys(points_w[b], cfg.voxel_m), c, t_s, t_s, 0, seen_moving))
            slot[b] = len(out) - 1
            continue
        t = out[slot[b]]
        anchor, n_off = t.anchor_keys, t.n_off
        if not t.moved:  # a moved track stays moved: nothing left to decide
            keys = voxel_keys(points_w[b], cfg.voxel_m)
            if anchor.size < cfg.min_voxels:
                # Too few voxels to tell a move from the segmenter's flicker (a blob first seen as
                # a sliver): the first place grows with what the track shows until it has enough.
                anchor = np.union1d(anchor, keys)
            elif keys.size >= cfg.min_voxels:
                # Off: the blob fills little of the first place and lies mostly elsewhere. A
                # part of the first place (the segmenter's blob on a static object flickers over
                # its parts) is not a move.
                n_off += _filled(anchor, keys) < cfg.min_overlap and _filled(keys, anchor) < cfg.min_overlap
        out[slot[b]] = replace(t, anchor_keys=anchor, last_w=c, t_last_s=t_s, n_off=n_off,
                               moved=t.moved or n_off >= cfg.off_detections or seen_moving)
    return out, slot


def blob_scores(boxes: np.ndarray, detections: tuple[Detection, ...]) -> np.ndarray:
    """Per blob, its bounding box in boxes (n+1, 4) int (x, y, w, h; row 0 unused), the best
    score of the detections whose box meets it -> (n+1,); 1.0 for a blob no detection meets
    (nothing says the detector is unsure of it)."""
    best = np.full(boxes.shape[0], -1.0)
    x, y, w, h = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    for d in detections:
        x0, y0, x1, y1 = d.box_xyxy
        meets = (x < x1) & (x + w > x0) & (y < y1) & (y + h > y0)
        best[meets] = np.maximum(best[meets], d.score)
    best[best < 0] = 1.0
    return best


def is_still(track: StillTrack, t_s: float, cfg: StillConfig) -> bool:
    """Seen for at least cfg.min_s and never moved."""
    return not track.moved and t_s - track.t_first_s >= cfg.min_s


class StillBlobs:
    """The tracks of a run's class blobs; spares the still ones from each detection's mask."""

    def __init__(self, cfg: StillConfig):
        self.cfg = cfg
        self.tracks: list[StillTrack] = []

    def spare(self, mask: Mask, depth_m: np.ndarray, K: np.ndarray, T_wc: np.ndarray,
              t_s: float, motion: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """A detection's mask (dynamic (H,W) bool and its detections) at sensor time t_s, its
        frame's depth (H,W) and pose T_wc (4,4), the newest motion check's moving pixels (H,W)
        bool or None -> (dynamic without the still blobs the detector is unsure of, how many
        were spared). A blob with cfg.motion_share of its pixels moving has moved: a large object
        pushed slowly stays on most of its first voxels for a while, its leading edge and its
        texture's flow say it moves."""
        s = max(1, int(self.cfg.step))
        lab, boxes, pts = blob_points_w(mask.dynamic, depth_m, K, T_wc, s)
        moving = None
        if motion is not None and len(pts):
            check_array("still motion", motion, mask.dynamic.shape, np.bool_)
            hits = np.bincount(lab[motion[::s, ::s]], minlength=len(pts) + 1)
            moving = (hits / np.maximum(boxes[:, 4], 1))[1:] >= self.cfg.motion_share
        self.tracks, slot = associate(self.tracks, pts, t_s, self.cfg, moving)
        unsure = blob_scores(boxes[:, :4], mask.detections) <= self.cfg.max_score
        still = np.zeros(len(pts) + 1, bool)
        for b, k in enumerate(slot):
            still[b + 1] = k is not None and unsure[b + 1] and is_still(self.tracks[k], t_s, self.cfg)
        n = int(still.sum())
        if n == 0:
            return mask.dynamic, 0
        return without_blobs(mask.dynamic, lab, still, s), n
