"""Which of the tracker's keyframes the mapper trains on.

The tracker makes a keyframe whenever its own map needs one (every few frames of a hand-held
camera, a couple of centimetres apart); a Gaussian map learns little from a view that close to
the last one it was given, and each view costs the mapper its whole per-keyframe budget (and
restoration an inpainting). A keyframe goes to the mapper when the camera has moved or turned
enough since the last one that did, or enough time has passed (people walk away and uncover
background worth learning). Pure: the caller keeps the last mapped pose and time.
"""

from __future__ import annotations

import numpy as np

from rgs_edge.core.checks import check_array
from rgs_edge.core.geometry import rotation_angle_deg
from rgs_edge.mapping.config import MapKeyframeConfig


def mapping_keyframe_due(T_wc: np.ndarray, t_s: float, last_T_wc: np.ndarray | None, last_t_s: float | None,
                         cfg: MapKeyframeConfig) -> bool:
    """T_wc (4,4) of the new keyframe at sensor time t_s; last_*: the last keyframe handed to
    the mapper (None: none yet). True when any enabled rule (value > 0) fires or none is enabled."""
    check_array("T_wc", T_wc, (4, 4))
    if last_T_wc is None or last_t_s is None:
        return True
    check_array("last_T_wc", last_T_wc, (4, 4))
    rules = (cfg.min_translation_m, cfg.min_rotation_deg, cfg.max_interval_s)
    if not any(v > 0 for v in rules):
        return True
    moved_m = float(np.linalg.norm(T_wc[:3, 3] - last_T_wc[:3, 3]))
    turned_deg = rotation_angle_deg(last_T_wc[:3, :3].T @ T_wc[:3, :3])
    return bool((cfg.min_translation_m > 0 and moved_m >= cfg.min_translation_m)
                or (cfg.min_rotation_deg > 0 and turned_deg >= cfg.min_rotation_deg)
                or (cfg.max_interval_s > 0 and t_s - last_t_s >= cfg.max_interval_s))
