import cv2
import numpy as np
import pytest

from rgs_edge.errors import ConfigError, EndOfStream, SourceError
from rgs_edge.io.masks import ExternalMasks, write_mask
from rgs_edge.io.replica import load_replica_sequence
from rgs_edge.io.tum import load_tum_sequence
from rgs_edge.sources.base import Source
from rgs_edge.sources.config import SourceConfig
from rgs_edge.sources.recorded import RecordedSource
from tests.io._seq import DEPTH_SCALE, DT, H, T0, W, depth_raw_of, make_tum_sequence, rgb_of, ts_str
from tests.io.test_replica import make_replica


def _read_all(src):
    frames = []
    while True:
        try:
            frames.append(src.read())
        except EndOfStream:
            return frames


def test_reads_every_frame(tmp_path):
    seq = make_tum_sequence(tmp_path, n=5)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig())
    assert isinstance(src, Source)
    src.open()
    frames = _read_all(src)
    assert [f.frame_id for f in frames] == list(range(5))
    assert [f.name for f in frames] == [ts_str(T0 + i * DT) for i in range(5)]
    for i, f in enumerate(frames):
        assert f.t_sensor_s == pytest.approx(T0 + i * DT, abs=1e-6)
        np.testing.assert_array_equal(f.rgb, rgb_of(i))  # RGB order, not BGR
        want = depth_raw_of(i).astype(np.float32) / DEPTH_SCALE
        want[want > 8.0] = 0.0  # the 10 m column is beyond max_depth_m
        np.testing.assert_allclose(f.depth_m, want, atol=1e-6)
        assert f.depth_m.dtype == np.float32 and f.depth_m[0, 0] == 0.0 and f.depth_m[0, -1] == 0.0
        assert f.intrinsics is src.intrinsics and f.intrinsics.width == W
    assert all(b.t_host_ns >= a.t_host_ns for a, b in zip(frames, frames[1:]))
    assert src.counts == {"listed": 5, "read": 5, "skipped": 0, "skip_reasons": {}, "unassociated_rgb": 0}
    assert src.frame_names == [f.name for f in frames] and len(src) == 5
    with pytest.raises(EndOfStream):
        src.read()
    src.open()  # re-open restarts
    assert src.read().frame_id == 0 and src.counts["read"] == 1


def test_max_depth_from_config(tmp_path):
    seq = make_tum_sequence(tmp_path, n=1)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(max_depth_m=12.0))
    assert src.read().depth_m[0, -1] == pytest.approx(10.0)


def _break(seq, i, what):
    """Damage frame i of a tiny sequence."""
    name = ts_str(T0 + i * DT)
    rgb = seq / "rgb" / f"{name}.png"
    depth = seq / "depth" / f"{ts_str(T0 + i * DT + 0.001)}.png"
    if what == "truncated":
        rgb.write_bytes(rgb.read_bytes()[:40])
    elif what == "wrong_bit_depth":
        cv2.imwrite(str(depth), np.full((H, W), 100, np.uint8))
    elif what == "missing_file":
        depth.unlink()
    elif what == "unreadable":
        rgb.write_bytes(b"\x00" * 200)
    elif what == "size_mismatch":
        cv2.imwrite(str(depth), np.zeros((H, W + 2), np.uint16))
    elif what == "both_other_size":  # a frame from another camera: RGB and depth agree, not the calibration
        cv2.imwrite(str(rgb), np.zeros((H + 4, W + 2, 3), np.uint8))
        cv2.imwrite(str(depth), np.zeros((H + 4, W + 2), np.uint16))
    return rgb if what in ("truncated", "unreadable", "both_other_size") else depth


BAD = ["truncated", "wrong_bit_depth", "missing_file", "unreadable", "size_mismatch", "both_other_size"]


@pytest.mark.parametrize("what", BAD)
def test_bad_frame_skipped_and_counted(tmp_path, what):
    seq = make_tum_sequence(tmp_path, n=4)
    _break(seq, 1, what)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(on_bad_frame="skip"))
    frames = _read_all(src)
    assert [f.name for f in frames] == [ts_str(T0 + i * DT) for i in (0, 2, 3)]
    assert [f.frame_id for f in frames] == [0, 1, 2]  # contiguous ids
    assert src.counts["read"] == 3 and src.counts["skipped"] == 1
    assert src.counts["skip_reasons"] == {"size_mismatch" if what == "both_other_size" else what: 1}


@pytest.mark.parametrize("what", BAD)
def test_bad_frame_error_names_file(tmp_path, what):
    seq = make_tum_sequence(tmp_path, n=3)
    bad = _break(seq, 1, what)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(on_bad_frame="error"))
    src.read()
    with pytest.raises(SourceError, match=bad.name.replace(".", r"\.")):
        src.read()


def test_no_readable_frame_is_error(tmp_path):
    seq = make_tum_sequence(tmp_path, n=2)
    for i in range(2):
        _break(seq, i, "missing_file")
    src = RecordedSource(load_tum_sequence(seq), SourceConfig())
    with pytest.raises(SourceError, match="no readable frame.*missing_file"):
        src.read()


def test_calibration_size_mismatch_is_error_even_when_skipping(tmp_path):
    seq = make_tum_sequence(tmp_path, n=2, w=40, h=30)
    (seq / "calibration.yaml").write_text((seq / "calibration.yaml").read_text().replace("width: 40", "width: 64"))
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(on_bad_frame="skip"))
    with pytest.raises(SourceError, match="calibration"):
        src.read()


def test_groundtruth_tum(tmp_path):
    seq = make_tum_sequence(tmp_path, n=3)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig())
    ts, poses = src.groundtruth()
    assert len(poses) == 9 and ts[0] == pytest.approx(T0, abs=1e-4)
    out = src.write_groundtruth_tum(tmp_path / "out" / "gt.txt")
    assert out.read_text() == (seq / "groundtruth.txt").read_text() and src.groundtruth_path == out


def test_no_groundtruth(tmp_path):
    seq = make_tum_sequence(tmp_path, n=1, groundtruth=False)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig())
    assert src.groundtruth_path is None and src.groundtruth() is None
    assert src.write_groundtruth_tum(tmp_path / "gt.txt") is None


def test_replica_source(tmp_path):
    seq, Ts = make_replica(tmp_path, n=3)
    src = RecordedSource(load_replica_sequence(seq), SourceConfig())
    frames = _read_all(src)
    assert [f.name for f in frames] == ["frame000000", "frame000001", "frame000002"]
    assert [f.t_sensor_s for f in frames] == pytest.approx([0, 1 / 30, 2 / 30])
    np.testing.assert_allclose(frames[2].depth_m, 1.7, atol=1e-3)  # 6553.5 per metre
    assert abs(int(frames[1].rgb[0, 0, 0]) - 40) <= 2  # JPEG
    assert src.groundtruth_path is None
    ts, poses = src.groundtruth()
    np.testing.assert_allclose(poses[1].T_wc, Ts[1], atol=1e-12)
    out = src.write_groundtruth_tum(tmp_path / "gt_tum.txt")
    assert src.groundtruth_path == out and out.is_file()


def test_masks_through_source(tmp_path):
    seq = make_tum_sequence(tmp_path, n=3)
    mdir = tmp_path / "masks"
    mdir.mkdir()
    dyn = np.zeros((H, W), bool)
    dyn[:5, :5] = True
    write_mask(mdir / f"{ts_str(T0 + DT)}.png", dyn)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(), ExternalMasks(mdir))
    f0, f1 = src.read(), src.read()
    assert src.mask_for(f0) is None
    m = src.mask_for(f1)
    assert m.frame_id == 1 and m.dynamic.sum() == 25


def test_real_rgb_frames_with_written_depth(shared_dir, tmp_path):
    """The real walking_rpy rgb frames (no depth exists in shared/) through the associations path."""
    real = shared_dir / "data/tum_rgbd/rgbd_dataset_freiburg3_walking_rpy"
    if not (real / "associations.txt").is_file():
        pytest.skip("walking_rpy absent")
    seq = tmp_path / real.name
    (seq / "rgb").mkdir(parents=True)
    (seq / "depth").mkdir()
    lines = []
    for line in (real / "associations.txt").read_text().splitlines():
        t_rgb, f_rgb, t_depth, f_depth = line.split()
        if (real / f_rgb).is_file():
            (seq / f_rgb).write_bytes((real / f_rgb).read_bytes())
            cv2.imwrite(str(seq / f_depth), np.full((480, 640), 10000, np.uint16))
            lines.append(line)
    (seq / "associations.txt").write_text("\n".join(lines) + "\n")
    assert len(lines) >= 10
    src = RecordedSource(load_tum_sequence(seq), SourceConfig())
    frames = _read_all(src)
    assert len(frames) == len(lines) and src.counts["skipped"] == 0
    assert frames[0].intrinsics.fx == 535.4  # fr3 from the name
    assert frames[0].rgb.shape == (480, 640, 3) and frames[0].depth_m[0, 0] == pytest.approx(2.0)
    assert frames[0].name == lines[0].split()[0]



FRAME_MB = (H * W * 3 + H * W * 2) / 2**20  # colour and raw depth of one test frame


def test_preloaded_frames_are_the_decoded_ones_decoded_at_open(tmp_path):
    seq = make_tum_sequence(tmp_path, n=5)
    lazy = _read_all(RecordedSource(load_tum_sequence(seq), SourceConfig()))
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(on_bad_frame="error", preload_max_mb=100.0))
    src.open()
    for p in [*(seq / "rgb").glob("*.png"), *(seq / "depth").glob("*.png")]:
        p.unlink()  # every frame was decoded when the source opened
    frames = _read_all(src)
    assert len(frames) == 5 and src.counts["read"] == 5 and src.counts["skipped"] == 0
    for a, b in zip(lazy, frames):
        assert (a.frame_id, a.name, a.t_sensor_s) == (b.frame_id, b.name, b.t_sensor_s)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)


def test_preload_stops_at_its_cap_and_later_frames_are_decoded_when_read(tmp_path):
    seq = make_tum_sequence(tmp_path, n=5)
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(on_bad_frame="skip", preload_max_mb=2.5 * FRAME_MB))
    src.open()  # the cap is reached with the 3rd frame
    for p in (seq / "rgb").glob("*.png"):
        p.unlink()
    frames = _read_all(src)
    assert [f.name for f in frames] == [ts_str(T0 + i * DT) for i in range(3)]
    assert src.counts["skip_reasons"] == {"missing_file": 2}


@pytest.mark.parametrize("policy", ["skip", "error"])
def test_bad_preloaded_frame_is_handled_as_when_read(tmp_path, policy):
    seq = make_tum_sequence(tmp_path, n=3)
    bad = _break(seq, 1, "truncated")
    src = RecordedSource(load_tum_sequence(seq), SourceConfig(on_bad_frame=policy, preload_max_mb=100.0))
    src.open()
    bad.unlink()  # what is reported is what the preload found (truncated), not the file now
    if policy == "error":
        src.read()
        with pytest.raises(SourceError, match=bad.name.replace(".", r"\.") + ".*truncated"):
            src.read()
        return
    assert [f.name for f in _read_all(src)] == [ts_str(T0 + i * DT) for i in (0, 2)]
    assert src.counts["skip_reasons"] == {"truncated": 1}


def test_preload_cap_is_checked():
    with pytest.raises(ConfigError, match="preload_max_mb"):
        SourceConfig(preload_max_mb=-1.0).validate()
