"""The tracker's background "local mapping" thread (ORB-SLAM3's local mapping, reduced to local
BA, plus the two costly halves of its loop closing: the descriptor scoring of loop candidates
and the pose-graph solve of a verified loop).

Local BA costs ~100 ms per keyframe on this CPU, loop scoring up to ~0.5 s (40 brute-force
matches) and a loop's pose graph ~150 ms per 100 keyframes: inline, they land on the
keyframe's frame and the few after it queue behind; on this thread they overlap the next
frames' tracking.

Thread ownership (who touches what):
  * tracker thread (the caller of OrbTracker.track): builds every job from the map, calls
    submit / poll / wait / close, and applies results to the map. The map (keyframes, points)
    is therefore never shared: the worker gets copies (LocalBAJob, LoopScoreJob, PoseGraphJob)
    and returns new arrays, so no lock around the map is needed and the tracker never waits
    for one.
  * worker thread: solve_local_ba / score_loop_candidates / solve_pose_graph on the job it
    took; reads nothing else.
  * shared, only under self._cv: _job, _busy, _done, _error, _closed.
Errors raised on the worker are kept and re-raised on the tracker thread (poll / wait) as a
StageError: a failed BA never goes unnoticed and never kills the worker silently.
"""

from __future__ import annotations

import logging
import os
import threading

import numpy as np

from rgs_edge.errors import StageError
from rgs_edge.core.scheduling import use_normal_scheduling
from rgs_edge.tracking.local_ba import LocalBAJob, LocalBAResult, solve_local_ba
from rgs_edge.tracking.loop_closing import (LoopScoreJob, PoseGraphJob, PoseGraphResult, score_loop_candidates,
                                            solve_pose_graph)

log = logging.getLogger(__name__)


Job = LocalBAJob | LoopScoreJob | PoseGraphJob
Result = LocalBAResult | np.ndarray | PoseGraphResult


def run_job(job: Job, K: np.ndarray) -> Result:
    """Pure: LocalBAJob -> LocalBAResult, LoopScoreJob -> candidate scores (C,), PoseGraphJob ->
    PoseGraphResult."""
    if isinstance(job, LocalBAJob):
        return solve_local_ba(job, K)
    if isinstance(job, LoopScoreJob):
        return score_loop_candidates(job)
    if isinstance(job, PoseGraphJob):
        return solve_pose_graph(job)
    raise TypeError(f"local mapping thread: unknown job {type(job).__name__}")


class LocalBAWorker:
    """One background thread running one job (any of Job) at a time. Tag: any
    value handed back with the result (the tracker passes its pose epoch, to drop BA results
    made stale by a loop correction)."""

    def __init__(self, K: np.ndarray, name: str = "rgs-local-ba", nice: int = 0):
        self.K = np.array(K, dtype=np.float64)
        self._name = name
        # The worker lowers its own scheduling priority by `nice` (Linux: per thread), so where it
        # shares a core with the tracker (one core, or a loaded machine) the tracker runs first.
        self._nice = nice
        self._cv = threading.Condition()
        self._job: tuple[Job, object] | None = None  # submitted, not yet taken
        self._done: tuple[Job, Result, object] | None = None  # solved, not collected
        self._busy = False  # a job is submitted and its result not yet collected
        self._error: BaseException | None = None
        self._closed = False
        self._thread: threading.Thread | None = None  # started on the first submit
        self.n_solved = 0

    @property
    def busy(self) -> bool:
        with self._cv:
            return self._busy

    def submit(self, job: Job, tag: object = None) -> None:
        """Hand a job to the worker. Tracker thread only; the worker must not be busy."""
        with self._cv:
            if self._closed:
                raise StageError("tracker local mapping", RuntimeError("submit() after close()"))
            if self._busy:
                raise StageError("tracker local mapping", RuntimeError("submit() while a job is in flight"))
            self._job, self._busy = (job, tag), True
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()
            self._cv.notify_all()

    def poll(self) -> tuple[Job, Result, object] | None:
        """The finished (job, result, tag), or None if nothing is finished; re-raises a worker error."""
        with self._cv:
            return self._collect()

    def wait(self, timeout_s: float | None = None) -> tuple[Job, Result, object] | None:
        """Block until the job in flight is solved (None at once if nothing is in flight)."""
        with self._cv:
            self._cv.wait_for(lambda: not self._busy or self._done is not None or self._error is not None,
                              timeout_s)
            return self._collect()

    @property
    def closed(self) -> bool:
        with self._cv:
            return self._closed

    def close(self) -> None:
        """Stop the thread after its current job (its result and any job not started are
        dropped; nothing is in flight afterwards). Idempotent."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join()
        with self._cv:
            self._job, self._done, self._busy = None, None, False

    def _collect(self):  # under self._cv
        if self._error is not None:
            err, self._error, self._busy = self._error, None, False
            raise StageError("tracker local mapping", err) from err
        if self._done is None:
            return None
        done, self._done, self._busy = self._done, None, False
        return done

    def _run(self) -> None:
        # Started by the tracker's thread, whose scheduler it inherits: never real-time (BA is
        # long and would hold a core against perception; runtime.threads.realtime).
        use_normal_scheduling()
        if self._nice > 0:
            try:
                tid = threading.get_native_id()
                os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + self._nice)
            except OSError as e:  # not fatal: the worker runs at the tracker's priority
                log.warning("local mapping thread: cannot lower its priority by %d: %s", self._nice, e)
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._job is not None or self._closed)
                if self._closed:
                    return
                (job, tag), self._job = self._job, None
            try:
                res = run_job(job, self.K)
            except Exception as e:  # noqa: BLE001 - handed to the tracker thread, re-raised there
                log.error("local BA thread: %s: %s", type(e).__name__, e)
                with self._cv:
                    self._error = e
                    self._cv.notify_all()
                continue
            with self._cv:
                self._done = (job, res, tag)
                self.n_solved += 1
                self._cv.notify_all()
