"""core.scheduling: a stage thread under SCHED_RR, and the threads it starts back to normal."""

from __future__ import annotations

import os
import threading

import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.core.scheduling import use_normal_scheduling, use_realtime_scheduling
from rgs_edge.errors import ConfigError

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling API")


def _in_thread(fn):
    out = {}

    def run():
        out["value"] = fn()

    th = threading.Thread(target=run)
    th.start()
    th.join()
    return out["value"]


def test_realtime_then_normal_in_one_thread_and_its_children():
    def body():
        granted = use_realtime_scheduling(1)
        policy = os.sched_getscheduler(0)
        # a thread started now inherits the policy; use_normal_scheduling takes it back
        child = _in_thread(lambda: (os.sched_getscheduler(0), use_normal_scheduling(), os.sched_getscheduler(0)))
        use_normal_scheduling()
        return granted, policy, child, os.sched_getscheduler(0)

    granted, policy, (child_before, _, child_after), after = _in_thread(body)
    if granted:
        assert policy == os.SCHED_RR and child_before == os.SCHED_RR
    else:  # no CAP_SYS_NICE / RLIMIT_RTPRIO: refused, nothing changed
        assert policy == os.SCHED_OTHER and child_before == os.SCHED_OTHER
    assert child_after == os.SCHED_OTHER and after == os.SCHED_OTHER
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the test's own thread was never touched


def test_priorities_outside_1_99_are_refused():
    with pytest.raises(ValueError, match="1-99"):
        use_realtime_scheduling(0)
    with pytest.raises(ConfigError, match="runtime.threads.realtime.tracker"):
        load_config("cpu", ["runtime.threads.realtime.tracker=100"])


def test_the_cpu_profile_runs_the_tracker_real_time():
    cfg = load_config("cpu")
    assert cfg.runtime.threads.realtime.tracker == 1 and cfg.runtime.threads.realtime.perception == 0
