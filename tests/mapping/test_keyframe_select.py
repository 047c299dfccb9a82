"""Which tracker keyframes reach the mapper: distance, turn and time rules; the sink counts the rest."""

from __future__ import annotations

import numpy as np
import pytest

from rgs_edge.mapping.config import MapKeyframeConfig
from rgs_edge.mapping.keyframe_select import mapping_keyframe_due


def _pose(x_m: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    a = np.radians(yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    T[0, 3] = x_m
    return T


CFG = MapKeyframeConfig(min_translation_m=0.1, min_rotation_deg=8.0, max_interval_s=1.0)


@pytest.mark.parametrize("x_m,yaw_deg,dt_s,due", [
    (0.02, 1.0, 0.2, False),  # a couple of cm, a degree: the tracker's next keyframe
    (0.10, 0.0, 0.2, True),  # moved far enough
    (0.0, 8.5, 0.2, True),  # turned far enough
    (0.0, 0.0, 1.0, True),  # waited long enough
    (0.09, 7.9, 0.99, False),  # every rule just short
])
def test_rules(x_m, yaw_deg, dt_s, due):
    assert mapping_keyframe_due(_pose(x_m, yaw_deg), 10.0 + dt_s, _pose(), 10.0, CFG) is due


def test_first_keyframe_and_rules_off_take_every_keyframe():
    assert mapping_keyframe_due(_pose(), 0.0, None, None, CFG)
    assert mapping_keyframe_due(_pose(0.001), 0.01, _pose(), 0.0, MapKeyframeConfig())


def test_sink_queues_only_the_due_keyframes_and_counts_the_rest(monkeypatch):
    from rgs_edge.core.types import Frame, Intrinsics, Keyframe, Mask, Pose
    from rgs_edge.runtime import mapper_stage
    from rgs_edge.runtime.ring import Ring

    queued = []
    monkeypatch.setattr(mapper_stage, "put_counting_drops", lambda ring, item, prof: queued.append(item) or True)
    sink = mapper_stage.KeyframeSink(Ring("keyframes", 4, "block"), None, None, CFG)
    xs = [0.0, 0.03, 0.06, 0.12, 0.13, 0.30]
    for i, x in enumerate(xs):
        frame = Frame(i, 0.1 * i, 0, np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32),
                      Intrinsics(4, 4, 2, 2, 4, 4))
        sink.offer(Keyframe(i, frame, Pose(_pose(x)), Mask.empty(i, 4, 4)), 0)
    assert [round(float(p.keyframe.pose.T_wc[0, 3]), 2) for p in queued] == [0.0, 0.12, 0.30]
    assert sink.offered == 6 and sink.skipped == 3
