"""runtime.gc_freeze: the objects alive at a run's start are out of the collector's passes."""

from __future__ import annotations

import gc
import weakref

from rgs_edge.config.loader import load_config
from rgs_edge.runtime.build import PipelineParts
from rgs_edge.runtime.gc_pauses import frozen_heap
from rgs_edge.runtime.supervisor import run_parts
from tests.runtime.fakes import FakeSource, FakeTracker


def test_frozen_for_the_block_and_collected_first():
    class Cycle:
        pass

    a, b = Cycle(), Cycle()
    a.other, b.other = b, a
    gone = weakref.ref(a)
    del a, b  # garbage only the cyclic collector frees (frozen, it would live on)
    gc.disable()  # no pass of its own before the block
    try:
        with frozen_heap(True) as n:
            assert n > 1000 and gc.get_freeze_count() > 1000  # this test process's modules at least
            assert gone() is None
            late = []  # allocated inside the block: not frozen, in the collector's generations
            assert any(o is late for o in gc.get_objects())
    finally:
        gc.enable()
    assert gc.get_freeze_count() == 0
    with frozen_heap(False) as n:
        assert n == 0 and gc.get_freeze_count() == 0


def test_a_run_freezes_while_its_stages_run(tmp_path):
    seen = []

    class Tracker(FakeTracker):
        def track(self, frame, mask):
            seen.append(gc.get_freeze_count())
            return super().track(frame, mask)

    for on, out in ((True, tmp_path / "on"), (False, tmp_path / "off")):
        seen.clear()
        cfg = load_config("cpu", ["profiling.plots=false", f"runtime.gc_freeze={str(on).lower()}"])
        run_parts(cfg, PipelineParts(FakeSource(n=4), lambda intr: Tracker(intr)), out, progress=False)
        assert len(seen) == 4 and (min(seen) > 1000 if on else max(seen) == 0)
    assert gc.get_freeze_count() == 0
