"""The Source protocol: where frames come from (recorded, generated, live)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Protocol, runtime_checkable

from rgs_edge.core.types import Frame, Intrinsics
from rgs_edge.errors import EndOfStream


@runtime_checkable
class Source(Protocol):
    """A stream of RGB-D frames.

    Thread ownership: one Source is opened, read and closed by the source stage thread only;
    `counts` is written there and read by the main thread (run.json).
    `read` returns None on a timeout (live sensors), raises EndOfStream when there are no more
    frames, and SourceError for bad input that the configured policy does not skip.
    """

    @property
    def intrinsics(self) -> Intrinsics: ...

    @property
    def name(self) -> str: ...

    @property
    def counts(self) -> Mapping:
        """Counters for run.json ("skipped": frames skipped as unreadable, when it skips)."""
        ...

    @property
    def frame_names(self) -> list[str] | None:
        """Names of the frames a recorded sequence holds (its length), None for a live sensor."""
        ...

    def open(self) -> None: ...

    def read(self, timeout_s: float | None = None) -> Frame | None: ...

    def close(self) -> None: ...


def frames_of(source: Source, limit: int) -> Iterator[Frame]:
    """The frames of an open source in order, at most `limit`, until its end (EndOfStream);
    timeouts (None) are skipped. For benchmarks and tools that read a sequence on their own
    thread; the source stage has its own loop (pacing, drops, stop requests)."""
    n = 0
    while n < limit:
        try:
            frame = source.read()
        except EndOfStream:
            return
        if frame is not None:
            n += 1
            yield frame
