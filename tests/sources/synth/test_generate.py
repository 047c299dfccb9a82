"""The generated sequence: TUM layout, headers, ground truth, masks, determinism, directory policy."""

from __future__ import annotations

import filecmp
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rgs_edge.core.geometry import invert_T, make_T, quat_wxyz_to_rotmat
from rgs_edge.errors import ConfigError, SourceError
from rgs_edge.sources.synth import generate
from tests.sources.synth.conftest import H, N, W


def _lines(path: Path) -> tuple[list[str], list[list[str]]]:
    text = path.read_text().splitlines()
    return [t for t in text if t.startswith("#")], [t.split() for t in text if t and not t.startswith("#")]


def _read_gt(seq: Path) -> tuple[np.ndarray, np.ndarray]:
    _, rows = _lines(seq / "groundtruth.txt")
    a = np.array(rows, dtype=np.float64)
    return a[:, 0], a[:, 1:]


def _pose_at(seq: Path, t: float) -> np.ndarray:
    """T_wc from groundtruth.txt at time t (nearest 100 Hz sample)."""
    ts, vals = _read_gt(seq)
    r = vals[int(np.argmin(np.abs(ts - t)))]
    return make_T(quat_wxyz_to_rotmat(np.array([r[6], r[3], r[4], r[5]])), r[:3])


def test_tum_layout_and_headers(seq_dirs):
    seq = seq_dirs["people"]
    hdr, rgb_rows = _lines(seq / "rgb.txt")
    assert hdr == ["# color images", "# file: 'rgs_edge_synth_people_seed3'", "# timestamp filename"]
    hdr_d, depth_rows = _lines(seq / "depth.txt")
    assert hdr_d[0] == "# depth maps" and hdr_d[2] == "# timestamp filename"
    assert len(rgb_rows) == len(depth_rows) == N
    t_rgb = np.array([float(r[0]) for r in rgb_rows])
    t_depth = np.array([float(r[0]) for r in depth_rows])
    assert t_rgb[0] > 1.3e9 and np.all(np.diff(t_rgb) > 0.02) and np.all(np.diff(t_rgb) < 0.05)
    lag = t_depth - t_rgb
    assert np.all(lag > 0) and np.all(lag < 0.02)  # offset so association is exercised, within TUM's 20 ms
    for (ts, name), (dts, dname) in zip(rgb_rows, depth_rows):
        assert name == f"rgb/{ts}.png" and dname == f"depth/{dts}.png"
        assert len(ts.split(".")[1]) == 6  # TUM %.6f
        rgb = cv2.imread(str(seq / name), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(seq / dname), cv2.IMREAD_UNCHANGED)
        mask = cv2.imread(str(seq / "masks_gt" / f"{ts}.png"), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
        assert depth.shape == (H, W) and depth.dtype == np.uint16
        assert mask.shape == (H, W) and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
        valid = depth > 0
        assert 0.5 < valid.mean() < 1.0  # holes exist, most pixels read
        assert 0.4 * 5000 <= depth[valid].min() and depth[valid].max() <= 5.0 * 5000 * 1.01
    assoc = [line.split() for line in (seq / "associations.txt").read_text().splitlines()]
    assert assoc == [r + d for r, d in zip(rgb_rows, depth_rows)]


def test_calibration_and_meta(seq_dirs):
    seq = seq_dirs["box"]
    cal = yaml.safe_load((seq / "calibration.yaml").read_text())
    s = W / 640
    assert cal["width"] == W and cal["height"] == H and cal["dist"] == [] and cal["depth_scale"] == 5000
    assert cal["fx"] == pytest.approx(535.4 * s) and cal["fy"] == pytest.approx(539.2 * H / 480)
    assert cal["cx"] == pytest.approx((320.1 + 0.5) * s - 0.5)
    meta = json.loads((seq / "meta.json").read_text())
    assert meta["variant"] == "box" and meta["seed"] == 3 and meta["complete"] is True
    assert meta["attribution"]["textures"] and "pushed_box" in meta["dynamic_objects"]
    people = json.loads((seq_dirs["people"] / "meta.json").read_text())["attribution"]["people"]
    assert any("CC BY 4.0" in p["licence"] for p in people)
    assert "CC BY 4.0" in (seq_dirs["people"] / "README.md").read_text()


def test_groundtruth_100hz_unit_quaternions_covering_the_frames(seq_dirs):
    seq = seq_dirs["static"]
    hdr, _ = _lines(seq / "groundtruth.txt")
    assert hdr[-1] == "# timestamp tx ty tz qx qy qz qw"
    ts, vals = _read_gt(seq)
    assert np.allclose(np.diff(ts), 0.01, atol=1e-6)
    assert np.allclose(np.linalg.norm(vals[:, 3:], axis=1), 1.0, atol=1e-5)
    _, rgb_rows = _lines(seq / "rgb.txt")
    t_rgb = np.array([float(r[0]) for r in rgb_rows])
    assert ts[0] < t_rgb[0] and ts[-1] > t_rgb[-1]


def _frame(seq: Path, i: int) -> tuple[float, np.ndarray, np.ndarray]:
    _, rgb_rows = _lines(seq / "rgb.txt")
    _, depth_rows = _lines(seq / "depth.txt")
    depth = cv2.imread(str(seq / depth_rows[i][1]), cv2.IMREAD_UNCHANGED).astype(np.float64) / 5000.0
    rgb = cv2.imread(str(seq / rgb_rows[i][1]), cv2.IMREAD_COLOR)
    return float(rgb_rows[i][0]), rgb, depth


def test_groundtruth_poses_explain_the_depth(seq_dirs):
    """Back-project frame 0's depth with its GT pose, project it into the last frame with that
    frame's GT pose: the depth found there must agree (camera axes, T_wc direction, intrinsics)."""
    seq = seq_dirs["static"]
    cal = yaml.safe_load((seq / "calibration.yaml").read_text())
    K = np.array([[cal["fx"], 0, cal["cx"]], [0, cal["fy"], cal["cy"]], [0, 0, 1.0]])
    ta, _, da = _frame(seq, 0)
    tb, _, db = _frame(seq, N - 1)
    T_wa, T_wb = _pose_at(seq, ta), _pose_at(seq, tb)
    assert np.linalg.norm(T_wa[:3, 3] - T_wb[:3, 3]) > 0.01  # the camera did move
    v, u = np.nonzero(da > 0)
    z = da[v, u]
    p_a = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], 1)
    T_ba = invert_T(T_wb) @ T_wa
    p_b = p_a @ T_ba[:3, :3].T + T_ba[:3, 3]
    ub = np.round(K[0, 0] * p_b[:, 0] / p_b[:, 2] + K[0, 2]).astype(int)
    vb = np.round(K[1, 1] * p_b[:, 1] / p_b[:, 2] + K[1, 2]).astype(int)
    inside = (ub >= 0) & (ub < W) & (vb >= 0) & (vb < H)
    zb = db[vb[inside], ub[inside]]
    ok = zb > 0
    z_ref = p_b[inside][ok, 2]
    err = zb[ok] - z_ref
    assert inside.mean() > 0.5 and ok.mean() > 0.8
    # Noise of both readings is ~1.4e-3 z^2 each (plus quantisation and 160x120 pixel rounding);
    # a wrong pose convention gives errors of decimetres.
    assert abs(np.median(err)) < 0.01, np.median(err)
    assert np.median(np.abs(err) / z_ref**2) < 4e-3, np.median(np.abs(err) / z_ref**2)


def test_static_masks_are_empty_and_dynamic_masks_are_where_the_objects_are(seq_dirs):
    """Variants share camera motion, scene and noise streams: outside the (dilated) ground-truth
    mask a dynamic frame equals the static frame; inside it, it differs."""
    static = seq_dirs["static"]
    for name in sorted((static / "masks_gt").iterdir()):
        assert not cv2.imread(str(name), cv2.IMREAD_UNCHANGED).any()
    for variant in ("people", "box"):
        seq = seq_dirs[variant]
        n_dynamic = 0
        for i in range(N):
            ts, rgb_d, depth_d = _frame(seq, i)
            _, rgb_s, depth_s = _frame(static, i)
            mask = cv2.imread(str(seq / "masks_gt" / f"{ts:.6f}.png"), cv2.IMREAD_UNCHANGED) > 0
            n_dynamic += int(mask.any())
            diff = np.abs(rgb_d.astype(int) - rgb_s.astype(int)).max(axis=2) > 0
            # Semi-transparent matte edges (alpha <= 0.5: not in the mask) may change a thin fringe.
            near = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            fringe = cv2.dilate(mask.astype(np.uint8), np.ones((13, 13), np.uint8)) > 0
            assert not diff[~fringe].any(), f"{variant} frame {i}: change far from the mask"
            assert diff[~near].mean() < 0.002, f"{variant} frame {i}: change outside the mask"
            if mask.sum() > 50:
                assert diff[mask].mean() > 0.8, f"{variant} frame {i}: mask where nothing changed"
                closer = (depth_d[mask] > 0) & (depth_s[mask] > 0)
                assert np.mean(depth_d[mask][closer] < depth_s[mask][closer]) > 0.9
        assert n_dynamic >= N // 2, variant


def test_people_cover_up_to_about_half_the_view(tmp_path):
    seq = generate("people", tmp_path / "p", n_frames=90, seed=0, width=64, height=48)
    frac = np.array(json.loads((seq / "meta.json").read_text())["dynamic_fraction"])
    masks = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) > 0 for p in sorted((seq / "masks_gt").iterdir())]
    assert np.allclose(frac, [m.mean() for m in masks], atol=1e-3)
    assert 0.3 <= frac.max() <= 0.75
    assert frac.min() < frac.max() - 0.1  # people move: coverage changes over the sequence


def test_same_seed_identical_files_other_seed_different(tmp_path, seq_dirs):
    again = generate("box", tmp_path / "again", n_frames=N, seed=3, width=W, height=H)
    ref = seq_dirs["box"]
    cmp = filecmp.dircmp(ref, again)
    assert not cmp.left_only and not cmp.right_only
    for sub in ("", "rgb", "depth", "masks_gt"):
        names = sorted(p.name for p in (ref / sub).iterdir() if p.is_file())
        match, mismatch, errors = filecmp.cmpfiles(ref / sub, again / sub, names, shallow=False)
        assert not mismatch and not errors, (sub, mismatch)
    other = generate("box", tmp_path / "other", n_frames=N, seed=4, width=W, height=H)
    assert (other / "groundtruth.txt").read_text() != (ref / "groundtruth.txt").read_text()
    first = sorted((other / "rgb").iterdir())[0].read_bytes()
    assert first != sorted((ref / "rgb").iterdir())[0].read_bytes()


def test_directory_policy(tmp_path):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "rgb.txt").write_text("# a real dataset\n")
    with pytest.raises(SourceError, match="refusing"):
        generate("static", foreign, n_frames=2, width=32, height=24)
    assert (foreign / "rgb.txt").read_text() == "# a real dataset\n"

    seq = generate("static", tmp_path / "s", n_frames=2, width=32, height=24)
    stamp = (seq / "meta.json").stat().st_mtime_ns
    assert generate("static", seq, n_frames=2, width=32, height=24) == seq
    assert (seq / "meta.json").stat().st_mtime_ns == stamp  # reused, not rewritten
    generate("static", seq, n_frames=3, width=32, height=24)  # other arguments: regenerated
    assert len(list((seq / "rgb").iterdir())) == 3
    (seq / "meta.json").unlink()  # an interrupted run
    generate("static", seq, n_frames=3, width=32, height=24)
    assert json.loads((seq / "meta.json").read_text())["complete"] is True


@pytest.mark.parametrize("kwargs", [dict(variant="crowd"), dict(n_frames=0), dict(width=8)])
def test_bad_arguments(tmp_path, kwargs):
    args = dict(variant="static", n_frames=2, width=32, height=24) | kwargs
    with pytest.raises(ConfigError):
        generate(args.pop("variant"), tmp_path / "x", **args)


@pytest.mark.parametrize("fail_at", [1, 3, 8])
def test_full_disk_leaves_an_incomplete_sequence_that_is_regenerated(tmp_path, monkeypatch, fail_at):
    """The generator writes every file through io/atomic.py: a full disk is an OutputError
    naming the file, no partial file stays, meta.json (the completion mark) is absent, and the
    next run regenerates the sequence."""
    from rgs_edge.errors import OutputError
    from rgs_edge.io import atomic
    from tests.io.test_atomic import FailAt

    seq = tmp_path / "s"
    monkeypatch.setattr(atomic, "_write_all", FailAt(fail_at))
    with pytest.raises(OutputError, match=str(seq)):
        generate("static", seq, n_frames=3, width=32, height=24)
    monkeypatch.undo()
    assert not (seq / "meta.json").exists()
    assert not [p for p in seq.rglob("*") if p.name.endswith(".tmp")]
    generate("static", seq, n_frames=3, width=32, height=24)
    ref = generate("static", tmp_path / "ref", n_frames=3, width=32, height=24)
    for p in sorted(ref.rglob("*")):
        if p.is_file():
            assert filecmp.cmp(p, seq / p.relative_to(ref), shallow=False), p
