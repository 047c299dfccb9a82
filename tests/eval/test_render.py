"""render_run / eval_render / map_with_gt_poses on a tiny TUM-layout sequence written by the test."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from rgs_edge.config.loader import load_config
from rgs_edge.core.types import Intrinsics
from rgs_edge.eval.bench.mapper import map_with_gt_poses
from rgs_edge.eval.render import eval_render, format_eval, render_run
from tests.mapping.scenes import orbit_poses, render_frames, wall_scene

INTR = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)


@pytest.fixture(scope="module")
def tiny_seq(tmp_path_factory):
    """12 frames of the wall scene in the TUM layout, a dynamic box in frames 6.. (masks_gt/)."""
    d = tmp_path_factory.mktemp("seq")
    for sub in ("rgb", "depth", "masks_gt"):
        (d / sub).mkdir()
    poses = orbit_poses(12)
    clean = render_frames(wall_scene(400), poses, INTR)
    boxed = render_frames(wall_scene(400), poses, INTR, dynamic_box=(4, 4, 12, 12))
    rgb_l, dep_l, gt_l = ["# rgb"], ["# depth"], ["# timestamp tx ty tz qx qy qz qw"]
    for i, (a, b) in enumerate(zip(clean, boxed)):
        kf = b if i >= 6 else a
        ts = f"{1000.0 + i / 30.0:.6f}"
        cv2.imwrite(str(d / "rgb" / f"{ts}.png"), cv2.cvtColor(kf.frame.rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(d / "depth" / f"{ts}.png"), (kf.frame.depth_m * 5000).astype(np.uint16))
        cv2.imwrite(str(d / "masks_gt" / f"{ts}.png"), kf.mask.dynamic.astype(np.uint8) * 255)
        rgb_l.append(f"{ts} rgb/{ts}.png")
        dep_l.append(f"{ts} depth/{ts}.png")
        t, q = kf.pose.to_tum()
        gt_l.append(f"{ts} " + " ".join(f"{x:.9f}" for x in (*t, *q)))
    (d / "rgb.txt").write_text("\n".join(rgb_l) + "\n")
    (d / "depth.txt").write_text("\n".join(dep_l) + "\n")
    (d / "groundtruth.txt").write_text("\n".join(gt_l) + "\n")
    (d / "calibration.yaml").write_text("fx: 40.0\nfy: 40.0\ncx: 15.5\ncy: 11.5\nwidth: 32\nheight: 24\n"
                                        "dist: []\ndepth_scale: 5000\n")
    return d


def _cfg():
    # 30 iterations a keyframe whatever the machine's speed: the cpu profile's share cap (2.5 s
    # of mapper CPU per second of input, 83 ms a keyframe at 30 Hz) would make the map, and the
    # PSNR asserted below, depend on how fast this machine runs (21.1 dB in a full CI run).
    return load_config("cpu", ["mapper.resolution_scale=1.0", "mapper.budget.iterations=30",
                               "mapper.budget.time_s=60.0", "mapper.budget.min_iterations=5",
                               "mapper.budget.share_s_per_s=0", "mapper.budget.final_time_s=0"])


def test_bench_then_render_and_eval(tiny_seq, tmp_path):
    cfg = _cfg()
    res = map_with_gt_poses(f"tum:{tiny_seq}", tmp_path, cfg, keyframe_every=1)
    # frames 0, 5, 10 are held out; the rest are keyframes.
    assert res.keyframes == 9 and res.frames == 12
    assert res.n_gaussians > 0 and res.n_gaussians <= cfg.mapper.budget.max_gaussians
    assert (tmp_path / "map.ply").is_file() and (tmp_path / "trajectory.txt").is_file()
    ev = res.eval
    assert ev["train"]["n"] == 9 and ev["heldout"]["n"] == 3
    assert ev["heldout"]["psnr_db"] > 22.0
    # Frame 10 has the box; the static-only figure excludes it.
    assert ev["heldout"]["psnr_static_db"] is not None
    assert ev["lpips"] is None and "offline" in ev["lpips_note"]
    sheet = cv2.imread(str(tmp_path / "contact_sheet.png"))
    assert sheet.shape == (72, 96, 3)  # 3 held-out frames: rendered, real, difference
    assert "heldout" in format_eval(ev)
    saved = json.loads((tmp_path / "bench_mapper.json").read_text())
    assert saved["keyframes"] == 9 and len(saved["kf_time_s"]) == 9

    renders = render_run(tmp_path, f"tum:{tiny_seq}", tmp_path / "r", cfg)
    names = sorted(p.stem for p in renders.iterdir())
    assert len(names) == 12 and names[0] == "1000.000000"
    img = cv2.imread(str(renders / f"{names[3]}.png"))
    assert img.shape == (24, 32, 3)

    again = eval_render(tmp_path, f"tum:{tiny_seq}", cfg, out_dir=tmp_path / "e")
    assert again["heldout"]["psnr_db"] == pytest.approx(ev["heldout"]["psnr_db"])


def test_difference_image_is_the_scaled_mean_absolute_error():
    from rgs_edge.errors import ShapeError
    from rgs_edge.eval.render import difference_image

    a = np.zeros((2, 3, 3), np.uint8)
    b = a.copy()
    b[0, 0] = (8, 16, 24)  # mean 16
    d = difference_image(a, b)
    assert d.shape == (2, 3, 3) and d.dtype == np.uint8
    assert d[0, 0].tolist() == [64, 64, 64] and int(d[1:].max()) == 0
    with pytest.raises(ShapeError):
        difference_image(a, b[:1])
