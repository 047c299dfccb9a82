"""`rgs-edge service`: the pipeline as a systemd service (Type=notify) on a robot.

    start ─▶ new session dir ─▶ build stages ─▶ warm models (EXTEND_TIMEOUT_USEC while it takes)
          ─▶ start pipeline ─▶ READY=1 ─▶ heartbeat: WATCHDOG=1 only while frames flow,
             STATUS= fps/state, trajectory checkpoint every interval (map: in the mapper thread)
    SIGTERM ─▶ STOPPING=1 ─▶ the pipeline drains and writes its outputs ─▶ final checkpoint ─▶ exit 0

Built on the runtime (`build.build_parts`, `supervisor.run_parts`): a FlowMonitor observes
each tracked frame (the watchdog's evidence that frames flow end to end, not merely that the
sensor delivers), and the mapper is wrapped so its map is checkpointed from its own thread
(never saved concurrently with refinement).

A stalled sensor (no tracked frame for `service.stall_s`) stops the heartbeat: systemd kills and
restarts the service after WatchdogSec, and the restart opens a new session. Logs go to stderr
(journald under systemd). Exit codes: 0 stopped/finished, 2 RgsEdgeError, 1 anything else.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from collections import deque
from dataclasses import replace
from pathlib import Path

from rgs_edge.core.clock import now_ns
from rgs_edge.core.types import Keyframe, MapStats, TrackResult
from rgs_edge.errors import RgsEdgeError, StageError
from rgs_edge.mapping.base import Mapper
from rgs_edge.runtime.config import ServiceConfig  # re-exported: callers import it from here
from rgs_edge.runtime.build import PipelineParts, build_parts
from rgs_edge.runtime.supervisor import run_parts
from rgs_edge.runtime.sdnotify import Notifier, watchdog_interval_s
from rgs_edge.runtime.service_state import (Checkpointer, mark_interrupted_sessions, new_session_dir,
                                            utc_now, write_session)

log = logging.getLogger(__name__)


# -- evidence that frames flow -----------------------------------------------------------------
class FlowMonitor:
    """Tracked frames as seen by the tracker thread; read by the heartbeat thread (lock)."""

    def __init__(self, window: int = 60):
        self._lock = threading.Lock()
        self._times: deque[int] = deque(maxlen=window)
        self.frames = 0
        self.last_state = "-"
        self.last_ns: int | None = None

    def observe(self, res: TrackResult) -> None:
        """A pipeline track observer (tracker thread)."""
        self.frame_tracked(res.state.value)

    def frame_tracked(self, state: str, t_ns: int | None = None) -> None:
        t = now_ns() if t_ns is None else t_ns
        with self._lock:
            self._times.append(t)
            self.frames += 1
            self.last_state = state
            self.last_ns = t

    def age_s(self, t_ns: int | None = None) -> float | None:
        """Seconds since the last tracked frame (None before the first)."""
        with self._lock:
            last = self.last_ns
        return None if last is None else ((now_ns() if t_ns is None else t_ns) - last) / 1e9

    def fps(self) -> float:
        with self._lock:
            if len(self._times) < 2:
                return 0.0
            return (len(self._times) - 1) / ((self._times[-1] - self._times[0]) / 1e9 or float("inf"))


def frames_flowing(monitor: FlowMonitor, cfg: ServiceConfig, t_ready_ns: int, t_ns: int) -> bool:
    """The watchdog rule: a frame within stall_s, or still in the first-frame grace period."""
    age = monitor.age_s(t_ns)
    if age is None:
        return (t_ns - t_ready_ns) / 1e9 <= cfg.first_frame_grace_s
    return age <= cfg.stall_s


class CheckpointingMapper:
    """A Mapper whose map is checkpointed every interval, in the mapper thread (its owner);
    every other call goes to the inner mapper."""

    def __init__(self, inner: Mapper, checkpointer: Checkpointer, interval_s: float):
        self._inner = inner
        self._ckpt = checkpointer
        self._interval_ns = int(interval_s * 1e9)
        self._last_ns = now_ns()
        self._inserted = 0
        self.checkpoints = 0

    def warmup(self) -> None:
        self._inner.warmup()

    def accepts_keyframes(self) -> bool:
        return self._inner.accepts_keyframes()

    def insert_keyframe(self, kf: Keyframe) -> None:
        self._inner.insert_keyframe(kf)
        self._inserted += 1

    def refine(self, budget_s: float) -> MapStats:
        stats = self._inner.refine(budget_s)
        # After a refinement slice the map is consistent; an empty map (e.g. only held-out
        # keyframes so far) is not worth a checkpoint.
        n = stats.n_gaussians
        t = now_ns()
        if self._inserted and n > 0 and t - self._last_ns >= self._interval_ns:
            self._last_ns = t
            self._ckpt.map(self._inner.save, keyframes=self._inserted, n_gaussians=int(n))
            self.checkpoints += 1
        return stats

    def interrupt(self) -> None:
        self._inner.interrupt()

    def finish(self) -> None:
        self._inner.finish()

    def save(self, path: Path) -> None:
        self._inner.save(path)


# -- the heartbeat -----------------------------------------------------------------------------
class Heartbeat(threading.Thread):
    """WATCHDOG=1 while frames flow, STATUS=, and the trajectory checkpoint, on one clock."""

    def __init__(self, notifier: Notifier, monitor: FlowMonitor, cfg: ServiceConfig,
                 checkpointer: Checkpointer, trajectory_txt: Path, session_name: str,
                 watchdog_s: float | None, on_error: threading.Event | None = None):
        super().__init__(name="rgs-heartbeat", daemon=True)
        self.notifier, self.monitor, self.cfg = notifier, monitor, cfg
        self.ckpt, self.trajectory_txt, self.session_name = checkpointer, trajectory_txt, session_name
        # sd_watchdog_enabled(3): ping at half the interval
        self.period_s = min(cfg.status_period_s, watchdog_s / 2) if watchdog_s else cfg.status_period_s
        self.stop_event = threading.Event()
        self.t_ready_ns = now_ns()
        self.pings = 0
        self.stalled = False
        self.error: BaseException | None = None
        self.on_error = on_error  # set when the heartbeat fails: the service stops and exits 1

    def run(self) -> None:
        next_ckpt = now_ns() + int(self.cfg.checkpoint_interval_s * 1e9)
        try:
            while not self.stop_event.wait(self.period_s):
                t = now_ns()
                flowing = frames_flowing(self.monitor, self.cfg, self.t_ready_ns, t)
                if flowing:
                    self.notifier.watchdog()
                    self.pings += 1
                if flowing == self.stalled:  # state change: say it once in the log
                    self.stalled = not flowing
                    (log.error if self.stalled else log.info)(
                        "frames %s (last tracked frame %s s ago)", "stalled: heartbeat stopped" if self.stalled
                        else "flowing again", f"{self.monitor.age_s(t):.1f}" if self.monitor.age_s(t) is not None else "-")
                self.notifier.status(self.status_text(flowing))
                if t >= next_ckpt:
                    next_ckpt = t + int(self.cfg.checkpoint_interval_s * 1e9)
                    self.ckpt.trajectory(self.trajectory_txt)
        except Exception as e:  # never swallowed: run_service raises it after the pipeline stops
            self.error = e
            log.exception("heartbeat failed (checkpoint disk full?): stopping the service")
            if self.on_error is not None:
                self.on_error.set()

    def status_text(self, flowing: bool) -> str:
        m = self.monitor
        state = "streaming" if flowing and m.frames else "waiting-for-frames" if flowing else "STALLED"
        return (f"state={state} fps={m.fps():.1f} frames={m.frames} tracking={m.last_state} "
                f"session={self.session_name}")


# -- the service -------------------------------------------------------------------------------
def load_service_config(profile: str | Path, overrides: list[str] | None):
    """-> (RunConfig, its `service:` section), from the profile and `--set service.key=value`."""
    from rgs_edge.config import load_config

    cfg = load_config(profile, list(overrides or []))
    return cfg, cfg.service


def _warm_up(parts: PipelineParts, notifier: Notifier) -> None:
    """Warm the models and the mapper's rasterizer before READY (first start on a Jetson builds
    TensorRT engines and compiles gsplat's kernels: minutes)."""
    stop = threading.Event()

    def extend() -> None:  # keep systemd's start timeout ahead of a long engine build
        while not stop.wait(20.0):
            notifier.extend_timeout(60_000_000)

    helper = threading.Thread(target=extend, name="rgs-warmup-extend", daemon=True)
    helper.start()
    try:
        for name, part in (("detector", parts.detector), ("restorer", parts.restorer), ("mapper", parts.mapper)):
            if part is not None:
                notifier.status(f"state=warming-up model={name}")
                t0 = now_ns()
                part.warmup()
                log.info("%s warm in %.1f s", name, (now_ns() - t0) / 1e9)
    finally:
        stop.set()
        helper.join(timeout=1.0)


def run_service(profile_path: str | Path, data_dir: str | Path, source_spec: str | None = None,
                overrides: list[str] | None = None, max_frames: int | None = None,
                stop_event: threading.Event | None = None, service_cfg: ServiceConfig | None = None) -> int:
    """Run one service session; returns the process exit code (0 = stopped cleanly).

    `profile_path`: profile name or YAML path; `data_dir`: sessions go to DATA/sessions/<UTC>-<n>;
    `source_spec`: overrides the service's source (default ServiceConfig.source, "oakd");
    `stop_event`: stop from another thread (tests); SIGTERM/SIGINT stop it from the main thread.
    """
    notifier = Notifier()
    try:
        cfg, svc = load_service_config(profile_path, overrides)
    except RgsEdgeError as e:
        log.error("%s", e)
        notifier.stopping(f"state=failed error={str(e)[:200]!r}")
        return 2
    svc = service_cfg or svc
    if svc.force_realtime and cfg.runtime.mode != "realtime":
        cfg = replace(cfg, runtime=replace(cfg.runtime, mode="realtime"))
    spec = source_spec or svc.source
    data_dir = Path(data_dir)
    session = None
    stop = stop_event or threading.Event()
    heartbeat: Heartbeat | None = None
    previous_handlers = {}

    def on_signal(signum, _frame) -> None:
        if not stop.is_set():
            log.info("%s: stopping (outputs are flushed before exit)", signal.Signals(signum).name)
            notifier.stopping("state=stopping")
        stop.set()

    try:
        mark_interrupted_sessions(data_dir, os.getpid())
        session = new_session_dir(data_dir)
        write_session(session, state="starting", pid=os.getpid(), started_at=utc_now().isoformat(timespec="seconds"),
                      profile=str(profile_path), source=spec, mode=cfg.runtime.mode)
        log.info("session %s: profile %s, source %s, %s mode", session, profile_path, spec, cfg.runtime.mode)
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                previous_handlers[sig] = signal.signal(sig, on_signal)

        notifier.status("state=building-stages")
        parts = build_parts(cfg, spec, out_dir=session)
        monitor = FlowMonitor()
        parts.track_observers.append(monitor.observe)
        checkpointer = Checkpointer(session, keep=svc.keep_checkpoints)
        if parts.mapper is not None:
            parts.mapper = CheckpointingMapper(parts.mapper, checkpointer, svc.checkpoint_interval_s)
        from rgs_edge.observe.factory import make_observers

        # Prometheus (service.metrics_port, 127.0.0.1) answers from here on, warm-up included.
        parts.observers = make_observers(cfg.observe, session, svc.metrics_port)
        _warm_up(parts, notifier)
        if stop.is_set():
            write_session(session, state="stopped", stopped_at=utc_now().isoformat(timespec="seconds"))
            return 0

        heartbeat = Heartbeat(notifier, monitor, svc, checkpointer, session / "trajectory.txt", session.name,
                              watchdog_interval_s(), on_error=stop)
        write_session(session, state="running")
        heartbeat.start()
        notifier.ready(f"state=ready session={session.name}")
        log.info("ready: models warm, pipeline starting (watchdog %s)",
                 f"{watchdog_interval_s():.1f} s" if watchdog_interval_s() else "off")
        summary = run_parts(cfg, parts, session, max_frames=max_frames, progress=False, stop=stop,
                            handle_signals=False)
        heartbeat.stop_event.set()
        heartbeat.join(timeout=5.0)
        checkpointer.trajectory(session / "trajectory.txt")  # the final (refined) trajectory
        if heartbeat.error is not None:
            raise heartbeat.error
        state = "stopped" if summary.status == "stopped" else "finished"
        write_session(session, state=state, stopped_at=utc_now().isoformat(timespec="seconds"),
                      summary=summary.describe(), frames_processed=summary.frames_processed,
                      frames_dropped=summary.frames_dropped, fps=round(summary.fps, 2))
        log.info("session %s %s: %s", session.name, state, summary.describe())
        notifier.stopping(f"state={state} {summary.describe()[:180]}")
        return 0
    except RgsEdgeError as e:
        log.error("%s", e)
        notifier.stopping(f"state=failed error={str(e)[:200]!r}")
        _mark_failed(session, e)
        # a stage's unexpected exception is a bug (its traceback is logged and in run.json): 1
        return 1 if isinstance(e, StageError) and e.is_bug else 2
    except Exception as e:
        log.exception("service failed")
        notifier.stopping(f"state=failed error={str(e)[:200]!r}")
        _mark_failed(session, e)
        return 1
    finally:
        if heartbeat is not None:
            heartbeat.stop_event.set()
        for sig, handler in previous_handlers.items():
            signal.signal(sig, handler)
        notifier.close()


def _mark_failed(session: Path | None, err: BaseException) -> None:
    if session is None:
        return
    try:
        write_session(session, state="failed", error=f"{type(err).__name__}: {err}",
                      stopped_at=utc_now().isoformat(timespec="seconds"))
    except OSError as e:  # the disk is the problem: the journal still has the error
        log.error("%s: cannot record the failure: %s", session, e)


def configure_logging(verbose: bool = False) -> None:
    """stderr logging; under journald (JOURNAL_STREAM set) without our own timestamps."""
    fmt = "%(levelname)s %(name)s: %(message)s" if os.environ.get("JOURNAL_STREAM") else \
        "%(asctime)s %(levelname)s %(name)s: %(message)s"
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, format=fmt, stream=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """`python -m rgs_edge.runtime.service` (same options as `rgs-edge service`)."""
    import argparse

    p = argparse.ArgumentParser(prog="rgs-edge service", description=__doc__.split("\n")[0])
    p.add_argument("--profile", required=True)
    p.add_argument("--data-dir", type=Path, default=Path("/var/lib/rgs-edge"))
    p.add_argument("--source", default=None)
    p.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)
    configure_logging(args.verbose)
    return run_service(args.profile, args.data_dir, source_spec=args.source, overrides=args.overrides,
                       max_frames=args.max_frames)


if __name__ == "__main__":
    sys.exit(main())
