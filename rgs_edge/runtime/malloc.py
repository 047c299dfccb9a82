"""Set glibc malloc's mmap and trim thresholds from `runtime.malloc` (runtime/config.py
MallocConfig says why). mallopt applies to every arena and to allocations made after the call,
so calling it once when a run starts is enough; with another C library it does nothing."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import platform

from rgs_edge.runtime.config import MallocConfig

log = logging.getLogger(__name__)

# mallopt parameters of glibc's <malloc.h>
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3


def _glibc():
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None


def apply_malloc_tuning(cfg: MallocConfig) -> dict[str, int]:
    """-> the thresholds set, in MB (empty when both keys are 0 or the C library is not glibc)."""
    keys = {"mmap_threshold": (M_MMAP_THRESHOLD, cfg.mmap_threshold_mb),
            "trim_threshold": (M_TRIM_THRESHOLD, cfg.trim_threshold_mb)}
    if all(mb == 0 for _, mb in keys.values()):
        return {}
    libc = _glibc()
    if libc is None:
        log.debug("runtime.malloc: not glibc, thresholds left as they are")
        return {}
    done: dict[str, int] = {}
    for name, (param, mb) in keys.items():
        if mb > 0 and libc.mallopt(ctypes.c_int(param), ctypes.c_int(mb * 2**20)) == 1:
            done[name] = mb
    if done:
        log.info("malloc thresholds: %s", ", ".join(f"{k} {v} MB" for k, v in done.items()))
    return done
