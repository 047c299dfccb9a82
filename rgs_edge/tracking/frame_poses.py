"""Every tracked frame's pose, stored relative to its reference keyframe, in flat arrays.

A frame's pose is kept as T_ref_c (its reference keyframe's frame from the camera's), as ORB-SLAM
does, so it follows the keyframe's later corrections (local BA, loop closure) and the refined
trajectory comes out at the end. A service tracks for hours, so the store holds ~120 bytes a
frame in arrays that grow by doubling, not a tuple and a 4x4 array object (~500 bytes) per frame.
"""

from __future__ import annotations

import numpy as np

from rgs_edge.core.checks import check_array

_START = 1024


class FramePoses:
    """(frame_id, t_sensor_s, reference keyframe index, T_ref_c (4,4)) per tracked frame, in
    tracking order. Owned by the tracker's thread."""

    def __init__(self) -> None:
        self.n = 0
        self._ids = np.zeros(_START, np.int64)
        self._t_s = np.zeros(_START, np.float64)
        self._kf = np.zeros(_START, np.int32)
        self._T_ref_c = np.zeros((_START, 3, 4), np.float64)  # the rigid transform's top rows

    def __len__(self) -> int:
        return self.n

    def append(self, frame_id: int, t_sensor_s: float, kf: int, T_ref_c: np.ndarray) -> None:
        check_array("T_ref_c", T_ref_c, (4, 4))
        if self.n == len(self._ids):
            grow = lambda a: np.concatenate([a, np.zeros_like(a)])  # noqa: E731
            self._ids, self._t_s, self._kf, self._T_ref_c = (grow(a) for a in (self._ids, self._t_s, self._kf,
                                                                               self._T_ref_c))
        i = self.n
        self._ids[i], self._t_s[i], self._kf[i] = frame_id, t_sensor_s, kf
        self._T_ref_c[i] = T_ref_c[:3]
        self.n += 1

    def last(self) -> tuple[int, np.ndarray]:
        """(reference keyframe index, T_ref_c (4,4)) of the newest frame; IndexError when empty."""
        if self.n == 0:
            raise IndexError("FramePoses.last: no frame stored")
        return int(self._kf[self.n - 1]), _full(self._T_ref_c[self.n - 1])

    def reanchor(self, kf: int, parent: int, T_parent_kf: np.ndarray) -> int:
        """The frames anchored on keyframe `kf` anchored on `parent` instead, their world poses
        unchanged (T_parent_c = T_parent_kf @ T_kf_c) -> how many moved."""
        check_array("T_parent_kf", T_parent_kf, (4, 4))
        pos = np.flatnonzero(self._kf[: self.n] == kf)
        if pos.size:
            T = self._T_ref_c[pos]
            self._T_ref_c[pos, :, :3] = T_parent_kf[:3, :3] @ T[:, :, :3]
            self._T_ref_c[pos, :, 3] = (T[:, :, 3] @ T_parent_kf[:3, :3].T) + T_parent_kf[:3, 3]
            self._kf[pos] = parent
        return int(pos.size)

    def keyframe_indices(self) -> np.ndarray:
        """(N,) int32 reference keyframe index of every frame (a copy)."""
        return self._kf[: self.n].copy()

    def world_poses(self, T_wc_of_kf: np.ndarray) -> list[tuple[int, float, np.ndarray]]:
        """T_wc_of_kf (K,4,4): every keyframe's current pose (indexed like the keyframe list)
        -> [(frame_id, t_sensor_s, T_wc (4,4))] for every frame in order."""
        check_array("T_wc_of_kf", T_wc_of_kf, (None, 4, 4))
        n = self.n
        T = np.zeros((n, 4, 4))
        T[:, :3] = self._T_ref_c[:n]
        T[:, 3, 3] = 1.0
        T_wc = T_wc_of_kf[self._kf[:n]] @ T
        return [(int(f), float(t), T_wc[i]) for i, (f, t) in enumerate(zip(self._ids[:n], self._t_s[:n]))]


def _full(T34: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3] = T34
    return T
