"""bench pipeline: decode floor, pipeline runs and the tracker alone on one small sequence."""

from __future__ import annotations

import logging

import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.errors import ConfigError
from rgs_edge.eval.bench.pipeline import bench_pipeline, format_pipeline, run_config
from rgs_edge.eval.sequences import Generated


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from rgs_edge.sources.synth import generate

    return generate("people", tmp_path_factory.mktemp("seq") / "people", n_frames=16, seed=3,
                    width=160, height=120)


def test_one_run_measures_decode_pipeline_and_tracker_alone(seq, tmp_path):
    cfg = load_config("cpu", ["profiling.plots=false", "perception.detector=none",
                              "perception.combine=class"])
    res = bench_pipeline(cfg, tmp_path, source=f"tum:{seq}", gen=Generated("people", 12, 3), runs=("off",))
    assert res.decode_before.frames == res.decode_after.frames == 12
    assert res.decode_fps > 0 and res.decode_cpu_ms > 0
    (off,) = res.runs
    assert off.kind == "off" and off.frames == 12 and off.dropped == 0
    assert off.stage_cpu_ms["tracker"] > 0 and "source" in off.stage_cpu_ms
    assert any(name.startswith("tracker.") for name in off.span_cpu_ms)
    assert off.ate_rmse_cm is not None
    assert res.tracker_alone.frames == 12 and res.tracker_alone.p50_ms > 0
    text = format_pipeline(res)
    assert "decode only" in text and "tracker alone" in text and "tracker.features" in text
    assert (tmp_path / "bench_pipeline.json").is_file()


def test_perception_alone_does_the_runs_work_again(seq, tmp_path):
    """Fed the run's poses and keyframes, the scheduler alone makes the masks the run made (its
    CPU per frame then compares like with like)."""
    from rgs_edge.eval.bench.perception_alone import perception_alone
    from rgs_edge.io.masks import read_mask_png

    cfg = load_config("cpu", ["profiling.plots=false", "perception.residual.enabled=false"])
    res = bench_pipeline(cfg, tmp_path, source=f"tum:{seq}", gen=Generated("people", 12, 3), runs=("off",))
    pa = res.perception_alone
    assert pa.frames == 12 and pa.cpu_ms_per_frame > 0 and pa.p50_ms > 0
    assert "perception alone" in format_pipeline(res)
    off_dir = tmp_path / "off"
    differ, masked = [], []

    def compare(frame, mask):
        saved = read_mask_png(off_dir / "masks" / f"{frame.name}.png")
        differ.append(int((saved != mask.dynamic).sum()))
        masked.append(int(saved.sum()))

    run_cfg = run_config(cfg, "off")
    assert perception_alone(run_cfg, f"tum:{seq}", off_dir, 12, on_mask=compare).frames == 12
    assert min(masked) > 0 and differ == [0] * 12  # the same masks, pixel for pixel


def test_realtime_run_says_where_latency_accumulates_and_counts_drops(seq, tmp_path):
    cfg = load_config("cpu", ["profiling.plots=false", "perception.detector=none",
                              "perception.combine=class"])
    res = bench_pipeline(cfg, tmp_path, source=f"tum:{seq}", gen=Generated("people", 12, 3), runs=("realtime",))
    (rt,) = res.runs
    assert rt.kind == "realtime" and rt.frames + rt.dropped == 12
    assert sum(rt.drops.values()) == rt.dropped
    assert "tracker" in rt.stage_wait_ms and set(rt.stage_wait_ms) <= set(rt.stage_run_ms)
    assert all(v["p99"] >= v["p50"] >= 0 for v in rt.stage_wait_ms.values())
    text = format_pipeline(res)
    assert "where end-to-end latency accumulates" in text and f"frames dropped ({rt.dropped} of 12" in text


def test_camera_run_delivers_frames_decoded_before_the_run(seq, tmp_path, caplog):
    cfg = load_config("cpu", ["profiling.plots=false", "perception.detector=none",
                              "perception.combine=class"])
    with caplog.at_level(logging.INFO, logger="rgs_edge.sources.recorded"):
        res = bench_pipeline(cfg, tmp_path, source=f"tum:{seq}", gen=Generated("people", 12, 3), runs=("camera",))
    (cam,) = res.runs
    assert cam.kind == "camera" and cam.frames + cam.dropped == 12 and sum(cam.drops.values()) == cam.dropped
    assert "12 of 16 frames decoded before the first read" in caplog.text  # the frames it runs
    assert "where end-to-end latency accumulates" in format_pipeline(res)


def test_repeats_run_the_whole_bench_again_and_print_each_and_the_median(seq, tmp_path):
    import json

    import numpy as np

    from rgs_edge.errors import BenchError
    from rgs_edge.eval.bench.pipeline_repeats import median_figures, tracker_ratio

    cfg = load_config("cpu", ["profiling.plots=false", "perception.detector=none",
                              "perception.combine=class"])
    rep = bench_pipeline(cfg, tmp_path, source=f"tum:{seq}", gen=Generated("people", 12, 3), runs=("off",),
                         repeat=2)
    assert len(rep.results) == 2
    for i, res in enumerate(rep.results, 1):
        # each repeat is a whole bench: its own decode floor, run and tracker alone
        assert res.decode_before.frames == res.decode_after.frames == 12
        assert res.run("off").frames == 12 and res.tracker_alone.frames == 12
        assert (tmp_path / f"rep{i}" / "off" / "trajectory.txt").is_file()
    fps = [r.run("off").fps for r in rep.results]
    med = median_figures(rep.results, "off")
    assert med["fps"] == pytest.approx(float(np.median(fps)))
    ratios = [r.run("off").fps / r.decode_fps for r in rep.results]
    assert med["/decode"] == pytest.approx(float(np.median(ratios)))
    assert all(tracker_ratio(r) > 0 for r in rep.results)
    text = format_pipeline(rep)
    assert "2 repeats" in text and "median" in text and "range" in text
    assert f"{min(fps):.2f}-{max(fps):.2f}" in text
    saved = json.loads((tmp_path / "bench_pipeline.json").read_text())
    assert len(saved["repeats"]) == 2 and saved["median"]["off"]["fps"] == pytest.approx(med["fps"])
    with pytest.raises(BenchError, match="repeat"):
        bench_pipeline(cfg, tmp_path / "none", source=f"tum:{seq}", gen=Generated("people", 12, 3), repeat=0)


def test_run_kinds_set_what_they_say():
    cfg = load_config("cpu")
    rt = run_config(cfg, "realtime")
    assert rt.runtime.mode == "realtime" and rt.tracker.local_ba.mode == "thread" and not rt.mapper.enabled
    assert rt.source.preload_max_mb == 0  # the replay decodes its frames during the run
    cam = run_config(cfg, "camera")
    assert cam.runtime == rt.runtime and cam.tracker == rt.tracker and cam.source.preload_max_mb > 0
    on = run_config(cfg, "on")
    assert on.mapper.enabled and on.restoration.enabled and on.runtime.mode == "offline"
    with pytest.raises(ConfigError, match="unknown run"):
        run_config(cfg, "fast")


# eval.bench.pipeline.bench_pipeline's deterministic figures (the benchmark is from 4f5affd) on the
# people sequence of conftest.GEN, golden_cpu.yaml with profiling.plots=false: (frames, dropped,
# ATE cm, recall pooled) per run; timings not compared. Recorded at 45a46e8 (ATE 2.070 cm, the
# own-perception tracker row's figure then); the ATE is the own-perception row's at af25a8d
# (perception changed in between; test_tracker.py), and again at de7a6dd (the mask regions' flow
# on the whole grid box), the rest unchanged.
GOLDEN_RUNS = {"off": (30, 0, 1.3447381659960753, 1.0)}


def test_bench_pipeline_matches_golden(golden_root, tmp_path):
    from tests.eval.bench.conftest import GEN, GOLDEN_PROFILE

    cfg = load_config(GOLDEN_PROFILE, ["profiling.plots=false"])
    res = bench_pipeline(cfg, tmp_path, gen=GEN, seq_root=golden_root, runs=("off",))
    got = {r.kind: (r.frames, r.dropped, r.ate_rmse_cm, r.recall_pooled) for r in res.runs}
    assert got.keys() == GOLDEN_RUNS.keys()
    assert got["off"] == pytest.approx(GOLDEN_RUNS["off"], rel=1e-9)
    assert res.decode_before.frames == 30 and res.tracker_alone.frames == 30
