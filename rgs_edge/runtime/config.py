"""Runtime (pipeline wiring) section of the config."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from rgs_edge.errors import ConfigError


@dataclass(frozen=True, slots=True)
class StageNiceConfig:
    """Scheduling priority of each stage thread, as a nice increment over the process's (0-19;
    raising it needs no privilege). With more busy stage threads than cores the kernel shares
    the cores alike, so the tracker, whose latency is the pose's, waits behind frames being
    decoded ahead, masks being written and the mapper's refinement; giving those threads a
    higher nice value lets the tracker run as soon as its frame is ready. Throughput is
    unchanged while every stage still gets a core's share in turn (`rgs-edge bench pipeline`
    prints the tracker's p50 against its p50 alone)."""

    source: int = 0
    perception: int = 0
    tracker: int = 0
    writer: int = 0
    restoration: int = 0
    mapper: int = 0

    def for_stage(self, stage: str) -> int:
        return int(getattr(self, stage, 0))


@dataclass(frozen=True, slots=True)
class StageRealtimeConfig:
    """SCHED_RR priority (1-99) of a stage thread, 0 = the normal scheduler with its nice value.
    Nice values only weight the cores' shares: with three busy stages on two cores the tracker
    still waited for a core a few ms per frame (`rgs-edge bench pipeline`: its wall time above
    its CPU time), and its latency is the pose's. A real-time thread runs as soon as it is
    ready; the tracker blocks on its ring between frames, so it never holds a core idle-busy.
    Threads the stage starts (the tracker's local BA worker) go back to the normal scheduler.
    Needs CAP_SYS_NICE or RLIMIT_RTPRIO >= the priority (the systemd unit sets LimitRTPRIO);
    without it the stage logs that once and keeps the normal scheduler. The frame stages and
    restoration only: the source decodes ahead and the mapper spends a budget, neither is late.
    `modes`: the runtime.mode values it applies in. Paced (realtime) input has deadlines at
    perception, whose ring drops frames when it falls behind; a real-time tracker there only
    moves the waiting onto perception and costs frames (`rgs-edge bench pipeline` prints the
    realtime run's p99 and drops)."""

    perception: int = 0
    tracker: int = 0
    writer: int = 0
    restoration: int = 0
    modes: tuple[str, ...] = ("offline", "realtime")

    def in_mode(self, mode: str) -> bool:
        return mode in self.modes

    def for_stage(self, stage: str) -> int:
        return int(getattr(self, stage, 0))


@dataclass(frozen=True, slots=True)
class ThreadsConfig:
    """Worker pools of the numeric libraries, process-wide, set when a run starts.

    Every stage already runs on its own thread; a library pool on top of that (OpenCV's
    parallel_for, OpenBLAS) puts more busy threads than cores on a small CPU, and OpenBLAS's
    spinning workers then cost several times the work itself. One scheme, one key per pool:
    `runtime.threads.opencv` and `runtime.threads.blas` here (process-wide pools), ONNX Runtime's
    intra-op threads per session in `perception.session.cpu_threads`, torch's in
    `mapper.torch_threads` (the mapper sets them when it is built). 0 = the library's default."""

    # cv2.setNumThreads: 1 = every OpenCV call runs on the stage thread that makes it.
    opencv: int = 0
    # OpenBLAS / MKL threads (numpy's matrix products, through threadpoolctl).
    blas: int = 0
    # Nice increments of the stage threads (StageNiceConfig).
    nice: StageNiceConfig = field(default_factory=StageNiceConfig)
    # Real-time (SCHED_RR) priorities of the stage threads (StageRealtimeConfig).
    realtime: StageRealtimeConfig = field(default_factory=StageRealtimeConfig)
    # sys.setswitchinterval in ms (0 = Python's 5 ms): how long a stage thread running Python
    # code may keep the GIL while another stage waits for it. The tracker's Python parts wait
    # up to this long behind perception's at every hand-over.
    gil_switch_interval_ms: float = 0.0


@dataclass(frozen=True, slots=True)
class MallocConfig:
    """glibc malloc's thresholds, process-wide, set when a run starts (runtime/malloc.py).

    The mapper and the SSIM loss allocate image-sized numpy and torch buffers (1-16 MB) every
    optimisation step. Under glibc's defaults the largest are mmap'd, or trimmed from the heap
    top when freed, so every step page-faults them in again and spends kernel time zeroing
    pages (tests/runtime/test_malloc.py counts the faults; `rgs-edge bench mapper` prints step
    times). Buffers
    below mmap_threshold_mb come from the heap and are reused; at most trim_threshold_mb of free
    heap top is kept per arena before it goes back to the system. 0 = glibc's default (its
    dynamic thresholds). Ignored where the C library is not glibc."""

    mmap_threshold_mb: int = 32
    trim_threshold_mb: int = 32


@dataclass(frozen=True, slots=True)
class RuntimeConfig:
    # offline: recorded sequence, every frame processed (rings block); realtime: paced at the
    # source's timestamps (or live), rings drop the oldest frame and count it.
    mode: Literal["offline", "realtime"] = "offline"
    # Capacity of each frame ring in offline mode (block policy): the pipeline's slack.
    ring_capacity: int = 4
    # Capacity of the frame rings in real-time mode (drop_oldest): 1 = a stage always takes the
    # newest frame, so a frame waits at most one period before the stage that is slowest.
    realtime_ring_capacity: int = 1
    # Real-time mode on a recorded sequence: release frames at their own timestamps (false =
    # as fast as the source reads, still with drop_oldest rings). Live sources pace themselves.
    pace: bool = True
    # Real-time mode: a stage drops a frame older than this when it dequeues it (ms since the
    # frame arrived; 0 = off, the rings alone bound the latency). Counted as a drop.
    max_frame_age_ms: float = 0.0
    # ... but at most this many in a row; the next one is processed however old it is. The
    # tracker predicts a frame's pose from the last two and searches its matches near there: a
    # run of dropped frames as long as the overload (a burst of stale frames after the host
    # stalled) left a gap it tracked across with a pose centimetres off, and the map kept it.
    max_stale_in_row: int = 1
    # Keyframes queued for restoration/mapping; offline blocks the tracker when full (every
    # keyframe mapped), realtime drops the oldest (counted).
    keyframe_queue_capacity: int = 2
    # The mapper refines in slices of at most this long (s) between looks at the keyframe queue;
    # a new keyframe also interrupts the current slice.
    refine_slice_s: float = 0.05
    # A mapper that refuses keyframes (accepts_keyframes() false) while its refine slices do no
    # work for this long (s) is stalled: the runtime inserts the next keyframe anyway, counted
    # as keyframes_forced in run.json, instead of letting the run hang.
    mapper_stall_s: float = 5.0
    # On SIGINT/SIGTERM the source stops and queued frames drain for at most this long (s);
    # then queues are discarded. Everything processed by then is written.
    stop_drain_s: float = 1.0
    # run.json is rewritten (atomically) this often (s) during a run, and at the end.
    run_json_period_s: float = 2.0
    # Without a terminal, a progress log line this often (s).
    progress_log_period_s: float = 5.0

    threads: ThreadsConfig = field(default_factory=ThreadsConfig)
    malloc: MallocConfig = field(default_factory=MallocConfig)
    # Freeze the objects alive when the stage threads start out of the cyclic garbage
    # collector's passes (runtime/gc_pauses.py): a full pass over them held the GIL for up to
    # ~100 ms, stalling every stage at once.
    gc_freeze: bool = True

    def validate(self, path: str = "runtime") -> None:
        for key in ("ring_capacity", "realtime_ring_capacity", "keyframe_queue_capacity", "max_stale_in_row"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{path}.{key}: must be >= 1, got {getattr(self, key)}")
        for key in ("refine_slice_s", "mapper_stall_s", "stop_drain_s", "run_json_period_s",
                    "progress_log_period_s"):
            if getattr(self, key) <= 0:
                raise ConfigError(f"{path}.{key}: must be > 0, got {getattr(self, key)}")
        if self.max_frame_age_ms < 0:
            raise ConfigError(f"{path}.max_frame_age_ms: must be >= 0, got {self.max_frame_age_ms}")
        bad = [m for m in self.threads.realtime.modes if m not in ("offline", "realtime")]
        if bad:
            raise ConfigError(f"{path}.threads.realtime.modes: offline and/or realtime, got {bad}")


@dataclass(frozen=True, slots=True)
class ServiceConfig:
    """`service:` section: how `rgs-edge service` runs on the robot (sd_notify, checkpoints)."""

    # Source spec when the command line gives none (live sensor on the robot).
    source: str = "oakd"
    # Trajectory and map are checkpointed this often (s): a crash loses at most this much.
    checkpoint_interval_s: float = 10.0
    # No frame tracked for this long (s) = stalled: the heartbeat (WATCHDOG=1) stops.
    stall_s: float = 3.0
    # After READY, before the first frame, the heartbeat continues this long (s): an OAK-D boots
    # its firmware and a RealSense starts its streams in a few seconds.
    first_frame_grace_s: float = 20.0
    # STATUS= is updated this often (s) (and the heartbeat runs at least this often).
    status_period_s: float = 1.0
    # Checkpoint files of each kind kept in checkpoint/ (the newest).
    keep_checkpoints: int = 2
    # Run the pipeline in real-time mode (drop_oldest rings, recorded sequences paced) whatever
    # the profile's runtime.mode: the service always behaves as on a live sensor.
    force_realtime: bool = True
    # Prometheus /metrics on http://127.0.0.1:PORT (0 = off). Loopback only: scrape it through a
    # local agent or an SSH tunnel. The systemd unit opens IP to localhost only when this is set.
    metrics_port: int = 0

    def validate(self, path: str = "service") -> None:
        for key in ("checkpoint_interval_s", "stall_s", "status_period_s"):
            if getattr(self, key) <= 0:
                raise ConfigError(f"{path}.{key}: must be > 0, got {getattr(self, key)}")
        if not 0 <= self.metrics_port <= 65535:
            raise ConfigError(f"{path}.metrics_port: must be 0 (off) or a TCP port, got {self.metrics_port}")
        if self.first_frame_grace_s < 0 or self.keep_checkpoints < 1:
            raise ConfigError(f"{path}: first_frame_grace_s must be >= 0 and keep_checkpoints >= 1")
