"""sources.base.frames_of: a source's frames in order, at most a limit, timeouts skipped."""

from __future__ import annotations

from rgs_edge.errors import EndOfStream
from rgs_edge.sources.base import frames_of


class _Scripted:
    """read() returns the script's items in turn (None = a timeout), then raises EndOfStream."""

    def __init__(self, items):
        self.items = list(items)
        self.reads = 0

    def read(self, timeout_s=None):
        self.reads += 1
        if not self.items:
            raise EndOfStream("end")
        return self.items.pop(0)


def test_frames_in_order_timeouts_skipped_until_the_end():
    src = _Scripted(["a", None, "b", None, None, "c"])
    assert list(frames_of(src, 10)) == ["a", "b", "c"]
    assert src.reads == 7  # the last read met the end


def test_at_most_limit_frames_and_no_read_past_them():
    src = _Scripted(["a", None, "b", "c", "d"])
    assert list(frames_of(src, 2)) == ["a", "b"]
    assert src.reads == 3 and src.items == ["c", "d"]
    assert list(frames_of(_Scripted([]), 5)) == []
