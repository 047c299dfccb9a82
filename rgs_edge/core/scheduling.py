"""Per-thread scheduling policy (Linux): a latency-critical stage thread under SCHED_RR, and
back to the normal scheduler for the threads it starts."""

from __future__ import annotations

import os


def use_realtime_scheduling(priority: int) -> bool:
    """Put the calling thread under SCHED_RR at `priority` (1-99) -> True, or False where the
    platform has no SCHED_RR or the process may not (no CAP_SYS_NICE and RLIMIT_RTPRIO below
    the priority): the thread then keeps its scheduler."""
    if not 1 <= priority <= 99:
        raise ValueError(f"use_realtime_scheduling: a SCHED_RR priority is 1-99, got {priority}")
    if not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))  # 0: this thread (Linux)
    except PermissionError:
        return False
    return True


def use_normal_scheduling() -> None:
    """Put the calling thread back under the normal scheduler (a thread inherits its creator's
    policy: a worker started by a real-time stage would otherwise be real-time too). Lowering
    needs no privilege."""
    if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
