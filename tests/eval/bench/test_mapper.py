"""map_with_tracker: the pipeline's own keyframes and poses, held-out frames never trained on."""

from __future__ import annotations

import json

import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.errors import ConfigError
from rgs_edge.eval.bench.mapper import map_with_tracker
from rgs_edge.sources.synth import generate

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def small_static(tmp_path_factory):
    return generate("static", tmp_path_factory.mktemp("seq") / "static", n_frames=24, seed=5, width=320, height=240)


def _cfg(*extra: str):
    return load_config("cpu", ["mapper.enabled=true", "perception.detector=none", "mapper.resolution_scale=0.25",
                               "mapper.budget.iterations=4",
                               "mapper.budget.min_iterations=4", "mapper.budget.time_s=30",
                               "mapper.budget.final_time_s=0", *extra])


def _trained_frames(run) -> list[int]:
    return [int(ln.split()[1]) for ln in (run / "map.keyframes.txt").read_text().splitlines()[1:]]


def test_tracked_run_maps_tracker_keyframes_and_evaluates_frames_never_trained_on(small_static, tmp_path):
    res = map_with_tracker(f"tum:{small_static}", tmp_path, _cfg())
    assert res.poses == "tracker" and res.frames == 24
    trained = _trained_frames(tmp_path)
    n_kf = len([ln for ln in (tmp_path / "keyframes.txt").read_text().splitlines() if not ln.startswith("#")])
    assert len(trained) == res.keyframes == n_kf >= 2 and res.keyframes_held_out == 0
    assert 0 in trained  # the tracker's first keyframe; so frame 0 is not a held-out frame
    held = [f for f in range(0, 24, 5) if f not in trained]
    assert res.eval["heldout"]["n"] == len(held) >= 2 and res.eval["heldout"]["psnr_db"] > 10.0
    assert res.kf_seeded_keypoints > 0 and res.n_gaussians > 0
    assert res.resolution == "80x60" and res.peak_rss_mb > 0
    saved = json.loads((tmp_path / "bench_mapper.json").read_text())
    assert saved["kf_iterations"] == [4] * res.keyframes and res.kf_time_capped == 0


def test_strict_variant_never_trains_on_a_held_out_frame(small_static, tmp_path):
    res = map_with_tracker(f"tum:{small_static}", tmp_path, _cfg("mapper.holdout_every=5"))
    assert res.keyframes_held_out >= 1  # frame 0 at least
    assert all(f % 5 for f in _trained_frames(tmp_path))
    assert res.eval["heldout"]["n"] == 5


def test_tracked_run_needs_the_mapper_enabled(small_static, tmp_path):
    with pytest.raises(ConfigError, match="mapper.enabled"):
        map_with_tracker(f"tum:{small_static}", tmp_path, load_config("cpu", ["mapper.enabled=false"]))


# mapping.bench's MapperBenchResult figures for `rgs-edge bench mapper` (bench_mapper with GT
# poses, bench_mapper_tracked, bench_mapper_dynamic) on the static and people sequences of
# conftest.GEN, cpu profile with conftest.MAPPER_SETS and the torch rasterizer, recorded at
# d065697 (main just before the move; at 09bf4ba, see conftest.py, they differ by < 1e-4 dB: the
# torch reference gained the transmittance cut-off in between). The torch rasterizer because the
# cpu backend's first iteration pays its numba compile at d065697, so how many iterations the
# first keyframes got depended on the machine's load there.
# Compared to 1e-4 relative: 0608193 (after d065697, before the move) sums SSIM's window in two
# 1-D passes, which moves these figures by up to 2.3e-5 relative (float order, same maths).
# eval: (n, PSNR dB, SSIM, static-pixel PSNR dB, static-pixel SSIM) of held-out / train frames.
GOLDEN_COMMIT_MAPPER = "d065697"
GOLDEN = {
    "gt": dict(frames=30, keyframes=8, keyframes_held_out=0, kf_iterations_p50=4.0, kf_seeded_keypoints=0,
               kf_time_capped=0, n_gaussians=1171, n_gaussians_max=1171, poses="ground truth", removal=True,
               resolution="80x60",
               heldout=(6, 23.407835609557225, 0.6864062945048014, 23.407835609557225, 0.6864062945048014),
               train=(8, 23.350860447851588, 0.6858336627483368, 23.350860447851588, 0.6858336627483368)),
    # re-recorded at 45a46e8 (main before the move): 4f5affd changed the perception this run uses
    "tracked": dict(frames=30, keyframes=4, keyframes_held_out=0, kf_iterations_p50=4.0, kf_seeded_keypoints=629,
                    kf_time_capped=0, n_gaussians=1333, n_gaussians_max=1333, poses="tracker", removal=True,
                    resolution="80x60",
                    heldout=(4, 16.560840886387776, 0.5308123081922531, 16.560840886387776, 0.5308123081922531),
                    train=(4, 16.575396858147663, 0.5356166958808899, 16.575396858147663, 0.5356166958808899)),
    "people_removal": dict(frames=30, keyframes=8, keyframes_held_out=0, kf_iterations_p50=4.0,
                           kf_seeded_keypoints=0, kf_time_capped=0, n_gaussians=768, n_gaussians_max=768,
                           poses="ground truth", removal=True, resolution="80x60",
                           heldout=(6, 14.10993270078252, 0.48130613068739575, 22.507025256599974, 0.6304231584072113),
                           train=(8, 14.073131831768572, 0.47937774285674095, 22.36459099020736, 0.627447746694088)),
    "people_no_removal": dict(frames=30, keyframes=8, keyframes_held_out=0, kf_iterations_p50=4.0,
                              kf_seeded_keypoints=0, kf_time_capped=0, n_gaussians=1200, n_gaussians_max=1200,
                              poses="ground truth", removal=False, resolution="80x60",
                              heldout=(6, 18.37180976712308, 0.6121541957060496, 19.77512471208836, 0.5928679704666138),
                              train=(8, 18.320143273725726, 0.6075286865234375, 19.587481821399866, 0.5874980464577675)),
}


def test_bench_mapper_matches_golden(golden_root, tmp_path):
    from rgs_edge.eval.bench.mapper import bench_mapper, format_mapper
    from tests.eval.bench.conftest import GEN, GOLDEN_PROFILE, MAPPER_SETS

    cfg = load_config(GOLDEN_PROFILE, MAPPER_SETS + ["mapper.backend=torch"])
    res = bench_mapper(cfg, tmp_path, gen=GEN, seq_root=golden_root)
    got = {"gt": res.gt, "tracked": res.tracked, "people_removal": res.dynamic[0],
           "people_no_removal": res.dynamic[1]}
    for k, r in got.items():
        g = GOLDEN[k]
        for group in ("heldout", "train"):
            ev = r.eval[group]
            assert (ev["n"], ev["psnr_db"], ev["ssim"], ev["psnr_static_db"], ev["ssim_static"]) == \
                pytest.approx(g[group], rel=1e-4), (k, group)
        assert {f: getattr(r, f) for f in g if f not in ("heldout", "train")} == \
            {f: v for f, v in g.items() if f not in ("heldout", "train")}, k
    text = format_mapper(res)
    assert "GT poses" in text and "people, removal off" in text and "23.41" in text
