"""The cyclic garbage collector kept off the run's latency (runtime.gc_freeze).

CPython's full (generation 2) collection walks every container object alive and holds the GIL
meanwhile, so whichever thread triggers it stalls every stage thread at once. At a run's start
the libraries, models and tables already hold ~80 000 such objects: a full pass then took 65-105
ms on two cores (gc.callbacks timed in a paced 800-frame run), a latency spike on every frame in
flight. Frozen (gc.freeze), those objects are left out of every pass, and the passes of a run
walk only what the run itself keeps.
"""

from __future__ import annotations

import gc
import logging
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)


@contextmanager
def frozen_heap(enabled: bool) -> Iterator[int]:
    """Collect once, then freeze every object alive (gc.freeze) for the block; unfrozen after
    it, so a long-lived process (the service) collects what one run left. Yields the number of
    objects frozen (0 when not enabled)."""
    if not enabled:
        yield 0
        return
    gc.collect()  # garbage now would otherwise never be collected while frozen
    gc.freeze()
    n = gc.get_freeze_count()
    log.debug("gc: %d objects frozen for the run", n)
    try:
        yield n
    finally:
        gc.unfreeze()
