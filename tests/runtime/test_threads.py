"""runtime.threads: the libraries' process-wide pools, set at run start."""

from __future__ import annotations

import cv2
import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.errors import ConfigError
from rgs_edge.runtime.config import ThreadsConfig
from rgs_edge.runtime.threads import apply_thread_limits


def test_limits_are_applied_and_reported():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    before_cv = cv2.getNumThreads()
    before = threadpoolctl.threadpool_info()
    try:
        assert apply_thread_limits(ThreadsConfig()) == {}
        assert apply_thread_limits(ThreadsConfig(opencv=1, blas=1)) == {"opencv": 1, "blas": 1}
        assert cv2.getNumThreads() == 1
        blas = [p for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
        assert blas and all(p["num_threads"] == 1 for p in blas)
    finally:
        cv2.setNumThreads(before_cv)
        for p in before:
            if p["user_api"] == "blas":
                threadpoolctl.threadpool_limits(p["num_threads"], user_api="blas")


def test_the_cpu_profile_runs_every_pool_on_its_stage_thread():
    cfg = load_config("cpu")
    assert (cfg.runtime.threads.opencv, cfg.runtime.threads.blas) == (1, 1)
    assert cfg.perception.session.cpu_threads == 1 and cfg.mapper.torch_threads == 1


def test_negative_counts_are_refused_naming_the_key():
    with pytest.raises(ConfigError, match="runtime.threads.blas"):
        load_config("cpu", ["runtime.threads.blas=-1"])


def test_the_gil_switch_interval_is_set_and_reported():
    import sys

    before = sys.getswitchinterval()
    try:
        assert apply_thread_limits(ThreadsConfig(gil_switch_interval_ms=0.5)) == {"gil_switch_us": 500}
        assert sys.getswitchinterval() == pytest.approx(0.0005)
    finally:
        sys.setswitchinterval(before)
    with pytest.raises(ConfigError, match="runtime.threads.gil_switch_interval_ms"):
        load_config("cpu", ["runtime.threads.gil_switch_interval_ms=-1"])
