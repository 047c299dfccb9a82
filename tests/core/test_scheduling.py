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


def test_the_cpu_profile_runs_the_tracker_real_time_offline_only():
    rt = load_config("cpu").runtime.threads.realtime
    assert rt.tracker == 1 and rt.perception == 0
    assert rt.in_mode("offline") and not rt.in_mode("realtime")
    with pytest.raises(ConfigError, match="runtime.threads.realtime.modes"):
        load_config("cpu", ["runtime.threads.realtime.modes=[live]"])


def test_the_graph_gives_the_priority_to_stage_threads_in_its_modes_only(tmp_path):
    from rgs_edge.runtime.build import build_parts
    from rgs_edge.runtime.graph import Graph
    from rgs_edge.sources.synth import generate

    seq = generate("static", tmp_path / "seq", n_frames=3, seed=1, width=64, height=48)
    for mode, want in (("offline", 1), ("realtime", 0)):
        cfg = load_config("cpu", ["mapper.enabled=false", "restoration.enabled=false", f"runtime.mode={mode}"])
        parts = build_parts(cfg, f"tum:{seq}", None, tmp_path / f"out-{mode}")
        (tmp_path / f"out-{mode}").mkdir()
        graph = Graph(cfg, parts, tmp_path / f"out-{mode}")
        assert graph.tracker_thread.rt_priority == want
