"""runtime.threads.nice: each stage thread lowers its own priority, the others keep theirs."""

from __future__ import annotations

import os
import threading

import pytest

from rgs_edge.config import load_config
from rgs_edge.errors import ConfigError
from rgs_edge.runtime.threads import lower_this_thread_priority

linux_only = pytest.mark.skipif(not hasattr(os, "setpriority"), reason="per-thread nice is Linux's")


def _nice_of(tid: int) -> int:
    return os.getpriority(os.PRIO_PROCESS, tid)


@linux_only
def test_only_the_calling_thread_is_lowered():
    main_nice = _nice_of(threading.get_native_id())
    seen = {}

    def worker():
        seen["new"] = lower_this_thread_priority(3)
        seen["read"] = _nice_of(threading.get_native_id())

    th = threading.Thread(target=worker)
    th.start()
    th.join()
    assert seen["new"] == seen["read"] == min(main_nice + 3, 19)
    assert _nice_of(threading.get_native_id()) == main_nice


def test_a_negative_increment_is_refused():
    with pytest.raises(ValueError, match=">= 0"):
        lower_this_thread_priority(-1)


def test_config_range_and_lookup():
    cfg = load_config("cpu", ["runtime.threads.nice.writer=7"])
    assert cfg.runtime.threads.nice.for_stage("writer") == 7
    assert cfg.runtime.threads.nice.for_stage("tracker") == 0
    assert cfg.runtime.threads.nice.for_stage("not-a-stage") == 0
    with pytest.raises(ConfigError, match="runtime.threads.nice.source"):
        load_config("cpu", ["runtime.threads.nice.source=20"])


@linux_only
def test_a_pipeline_run_gives_each_stage_thread_its_nice(tmp_path, monkeypatch):
    from rgs_edge.runtime import source_stage, stage
    from rgs_edge.runtime.supervisor import run_pipeline
    from rgs_edge.runtime.threads import lower_this_thread_priority as real
    from rgs_edge.sources.synth import generate

    seen: dict[str, int] = {}

    def record(increment: int) -> int:
        seen[threading.current_thread().name] = real(increment)
        return seen[threading.current_thread().name]

    for mod in (stage, source_stage):
        monkeypatch.setattr(mod, "lower_this_thread_priority", record)
    seq = generate("static", tmp_path / "seq", n_frames=12, seed=5, width=160, height=120)
    cfg = load_config("cpu", ["profiling.plots=false", "mapper.enabled=false", "restoration.enabled=false",
                              "runtime.threads.nice.source=4", "runtime.threads.nice.writer=6",
                              "runtime.threads.nice.perception=0"])
    base = _nice_of(threading.get_native_id())
    s = run_pipeline(cfg, f"tum:{seq}", tmp_path / "run", progress=False, handle_signals=False)
    assert s.status == "finished"
    # threads asked for 0 never call it; the tracker keeps the process's priority
    assert seen == {"rgs-source": min(base + 4, 19), "rgs-writer": min(base + 6, 19)}
