"""`rgs-edge bench soak` against golden figures recorded at commit 09bf4ba (see conftest.py):
its counts (RSS and throughput are measurements, never compared), and its RSS arithmetic."""

from __future__ import annotations

import json

import pytest

from rgs_edge.config.loader import apply_overrides
from rgs_edge.eval.bench.soak import DEFAULT_SETS, bench_soak, format_soak, rss_growth
from tests.eval.bench.conftest import GEN

GOLDEN_FRAMES = 90  # bench_soak(n_frames=90) on the static sequence of conftest.GEN at 09bf4ba


def test_bench_soak_replays_the_golden_frame_count(golden_root, cpu_cfg, tmp_path):
    cfg = apply_overrides(cpu_cfg, DEFAULT_SETS)
    res = bench_soak(cfg, tmp_path, n_frames=90, gen=GEN.with_variant("static"), seq_root=golden_root)
    assert res.frames == GOLDEN_FRAMES and res.source == f"tum:{golden_root / GEN.with_variant('static').slug}"
    assert res.report["frames"]["processed"] == GOLDEN_FRAMES
    saved = json.loads((tmp_path / "soak.json").read_text())
    assert saved["frames"] == GOLDEN_FRAMES and "growth_after_warmup_mb" in saved
    assert saved["keyframes"] >= 1 and saved["keyframes_culled"] >= 0  # the tracker's counts reach soak.json
    assert "soak: 90 frames" in format_soak(res)


def test_rss_growth_after_warmup(tmp_path):
    mb = 2**20
    recs = [{"k": "sys", "t": 0, "rss": 100 * mb}, {"k": "frame", "p": 1}, {"k": "frame", "p": 2},
            {"k": "sys", "t": 3, "rss": 110 * mb}, {"k": "sys", "t": 4, "rss": 125 * mb},
            {"k": "sys", "t": 5, "rss": 120 * mb}]
    p = tmp_path / "timings.jsonl"
    p.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    r = rss_growth(p, warmup_frames=2)
    assert r["rss_start_mb"] == 100 and r["rss_after_warmup_mb"] == 110 and r["rss_end_mb"] == 120
    assert r["growth_after_warmup_mb"] == pytest.approx(15.0)


def test_rss_quarters_and_second_half_growth(tmp_path):
    mb = 2**20
    recs = []
    for i in range(1, 9):  # 8 frames, an RSS sample after each: 100, 110, ..., then a dip
        recs.append({"k": "frame", "p": 10 * i})
        rss = 100 + 10 * i if i != 7 else 150
        recs.append({"k": "sys", "t": 10 * i + 1, "rss": rss * mb})
    p = tmp_path / "timings.jsonl"
    p.write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    r = rss_growth(p, warmup_frames=1, n_frames=8)
    assert r["rss_quarters_mb"] == [120, 140, 160, 180]
    # the second half starts at the 4th frame's sample (140); its largest sample is the last one
    assert r["growth_second_half_mb"] == pytest.approx(40.0)
    assert "rss_quarters_mb" not in rss_growth(p, warmup_frames=1)
