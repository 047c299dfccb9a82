"""A keyframe's time budget: time_s, or the share of the input time since the previous one."""

from __future__ import annotations

import pytest

from rgs_edge.mapping.config import BudgetConfig
from rgs_edge.mapping.mapper import keyframe_budget_s


def test_without_a_share_every_keyframe_gets_time_s():
    b = BudgetConfig(time_s=2.0)
    assert keyframe_budget_s(b, 10.0, 9.9) == 2.0
    assert keyframe_budget_s(b, 10.0, None) == 2.0


def test_the_share_scales_with_the_input_time_and_time_s_caps_it():
    b = BudgetConfig(time_s=2.0, share_s_per_s=2.5)
    assert keyframe_budget_s(b, 10.0, None) == 2.0  # the first keyframe
    assert keyframe_budget_s(b, 10.4, 10.0) == pytest.approx(1.0)
    assert keyframe_budget_s(b, 12.0, 10.0) == 2.0
    assert keyframe_budget_s(b, 10.0, 10.5) == 0.0  # time going back gives nothing, never negative


def test_the_mapper_gives_a_keyframe_no_more_than_its_share():
    from tests.mapping.test_mapper import INTR, _cfg
    from tests.mapping.scenes import orbit_poses, render_frames, wall_scene
    from rgs_edge.mapping.mapper import GaussianMapper
    import dataclasses

    kfs = render_frames(wall_scene(200), orbit_poses(3), INTR)
    at = lambda kf, t: dataclasses.replace(kf, frame=dataclasses.replace(kf.frame, t_sensor_s=t))  # noqa: E731
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=40, min_iterations=5, share_s_per_s=2.0)))
    m.insert_keyframe(at(kfs[0], 1.0))
    assert m.refine(60.0).iterations == 40  # the first keyframe: time_s
    m.insert_keyframe(at(kfs[1], 1.0))  # no input time since the last one: no budget
    assert m.refine(60.0).iterations == 0
    m.insert_keyframe(at(kfs[2], 31.0))  # 30 s of input: 60 s, the iterations bind
    assert m.refine(60.0).iterations == 40
