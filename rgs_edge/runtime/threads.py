"""Set the numeric libraries' process-wide worker pools from `runtime.threads` (see
runtime/config.py ThreadsConfig for the scheme). Called once per run, before the stage threads
start and after the stages' libraries are imported (a pool loaded later keeps its default)."""

from __future__ import annotations

import logging
import os
import sys
import threading

import cv2

from rgs_edge.runtime.config import ThreadsConfig

log = logging.getLogger(__name__)


def apply_thread_limits(cfg: ThreadsConfig) -> dict[str, int]:
    """-> the pools set and their sizes, and the GIL switch interval in us when set (empty when
    every key is 0)."""
    done: dict[str, int] = {}
    if cfg.opencv > 0:
        cv2.setNumThreads(cfg.opencv)
        done["opencv"] = cfg.opencv
    if cfg.blas > 0:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=cfg.blas, user_api="blas")  # every BLAS library loaded so far
        done["blas"] = cfg.blas
    if cfg.gil_switch_interval_ms > 0:
        sys.setswitchinterval(cfg.gil_switch_interval_ms / 1000.0)
        done["gil_switch_us"] = int(round(cfg.gil_switch_interval_ms * 1000))
    if done:
        log.info("library thread pools: %s", ", ".join(f"{k} {v}" for k, v in done.items()))
    return done


def lower_this_thread_priority(increment: int) -> int:
    """Add `increment` (>= 0) to the calling thread's nice value (Linux: per thread) -> the
    new nice value (the old one where the platform has no per-thread priority or 0 is asked)."""
    if increment < 0:
        raise ValueError(f"lower_this_thread_priority: the increment must be >= 0, got {increment}")
    if not hasattr(os, "setpriority"):
        return 0
    tid = threading.get_native_id()
    nice = os.getpriority(os.PRIO_PROCESS, tid)
    if increment == 0:
        return nice
    os.setpriority(os.PRIO_PROCESS, tid, min(nice + increment, 19))
    return os.getpriority(os.PRIO_PROCESS, tid)

