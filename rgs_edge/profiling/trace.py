"""Chrome trace-event JSON (opens in Perfetto / chrome://tracing): one track per stage thread.

Each stage item is a complete event ("ph": "X") on its stage's track, named after the stage, with
the frame id, the queue wait and the thread CPU time in its args; the named parts of its work
(span records, "perception.flow") are events on the same track, nested inside it; resource samples become counter tracks ("ph": "C");
dropped frames are instant events ("ph": "i") named after the ring that dropped them.
Times are microseconds since the run's start (the profiler's t0).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

PID = 1


def _cpu_arg(rec: dict) -> dict:
    c = rec.get("c")
    return {"cpu_ms": round(c / 1e6, 3)} if c is not None and c >= 0 else {}


def build_trace(records: Iterable[dict], t0_ns: int, stage_order: list[str],
                threads: dict[str, int] | None = None, title: str = "rgs-edge") -> dict:
    """Stage/sys records -> {"traceEvents": [...], "displayTimeUnit": "ms"}.

    Track ids are 1..n in `stage_order` (stages seen only in records are appended), so each
    stage thread gets exactly one track even when a native thread id is unknown or reused;
    a record of stage "a.b" (a second kind of work of thread "a") goes on a's track.
    """
    tids: dict[str, int] = {name: i + 1 for i, name in enumerate(stage_order)}
    events: list[dict] = []
    counters: list[dict] = []

    def us(t_ns: int) -> float:
        return round((t_ns - t0_ns) / 1e3, 3)

    for rec in records:
        if rec.get("k") == "stage":
            # "mapper.refine" runs on the mapper's thread: same track as "mapper"
            tid = tids.setdefault(rec["s"].split(".")[0], len(tids) + 1)
            events.append({"name": rec["s"], "cat": "stage", "ph": "X", "pid": PID, "tid": tid,
                           "ts": us(rec["b"]), "dur": max(0.0, round((rec["e"] - rec["b"]) / 1e3, 3)),
                           "args": {"frame_id": rec["f"],
                                    "wait_ms": round(max(0, rec["b"] - rec["q"]) / 1e6, 3),
                                    **_cpu_arg(rec)}})
        elif rec.get("k") == "span":
            tid = tids.setdefault(rec["s"].split(".")[0], len(tids) + 1)
            events.append({"name": rec["s"], "cat": "span", "ph": "X", "pid": PID, "tid": tid,
                           "ts": us(rec["b"]), "dur": max(0.0, round((rec["e"] - rec["b"]) / 1e3, 3)),
                           "args": {"frame_id": rec["f"], **_cpu_arg(rec)}})
        elif rec.get("k") == "sys":
            args = {}
            if rec.get("cpu") is not None:
                args["cpu_pct"] = rec["cpu"]
            if rec.get("rss") is not None:
                args["rss_mb"] = round(rec["rss"] / 2**20, 1)
            if args:
                counters.append({"name": "process", "ph": "C", "pid": PID, "ts": us(rec["t"]), "args": args})
            if rec.get("occ"):
                counters.append({"name": "ring occupancy", "ph": "C", "pid": PID, "ts": us(rec["t"]),
                                 "args": dict(rec["occ"])})
        elif rec.get("k") == "drop":  # a dropped frame: an instant marker on the process
            counters.append({"name": f"drop {rec['ring']}", "cat": "drop", "ph": "i", "s": "p", "pid": PID,
                             "tid": 0, "ts": us(rec["t"]), "args": {"frame_id": rec["f"]}})
    meta = [{"name": "process_name", "ph": "M", "pid": PID, "tid": 0, "args": {"name": title}}]
    for name, tid in tids.items():
        native = (threads or {}).get(name)
        meta.append({"name": "thread_name", "ph": "M", "pid": PID, "tid": tid,
                     "args": {"name": name if native is None else f"{name} (tid {native})"}})
        meta.append({"name": "thread_sort_index", "ph": "M", "pid": PID, "tid": tid,
                     "args": {"sort_index": tid}})
    # Parents before the parts they contain when both start in the same microsecond.
    events.sort(key=lambda e: (e["ts"], -e["dur"]))
    return {"traceEvents": meta + events + counters, "displayTimeUnit": "ms"}


def write_trace(path: Path, trace: dict) -> None:
    """Write atomically (tmp + os.replace) so a reader never sees half a trace."""
    from rgs_edge.io.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(trace, separators=(",", ":")))
