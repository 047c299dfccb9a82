from __future__ import annotations

import dataclasses
import logging
import os
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from rgs_edge.core.types import Frame, Intrinsics
from rgs_edge.errors import ModelError
from rgs_edge.io.manifest import REPO_MODELS_DIR, resolve_model
from rgs_edge.perception.config import DetectConfig, PerceptionConfig, SelfieConfig
from rgs_edge.perception.masks import mask_iou
from rgs_edge.perception.selfie import SelfieSegmenter, selfie_postprocess, selfie_preprocess
from tests.perception.helpers import nan_model, register, save

log = logging.getLogger(__name__)
TUM = "data/tum_rgbd/rgbd_dataset_freiburg3_walking_xyz"
FRAME = "1341846313.553992"
# The landscape model with the settings that suit it (stretch, threshold 0.4, 5 px).
LANDSCAPE = PerceptionConfig(detector="selfie", detect=DetectConfig(
    dilate_px=5, selfie=SelfieConfig(model="selfie_segmentation_landscape", resize="stretch", threshold=0.4)))


def _with_selfie_model(cfg: PerceptionConfig, model: str) -> PerceptionConfig:
    selfie = dataclasses.replace(cfg.detect.selfie, model=model)
    return dataclasses.replace(cfg, detect=dataclasses.replace(cfg.detect, selfie=selfie))


def _rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def _frame(rgb: np.ndarray, fid: int = 0) -> Frame:
    h, w = rgb.shape[:2]
    return Frame(fid, 0.0, 0, rgb, np.zeros((h, w), np.float32), Intrinsics(525, 525, w / 2, h / 2, w, h))


@pytest.mark.parametrize("stem,shape", [("selfie_segmentation", (1, 256, 256, 3)),
                                        ("selfie_segmentation_landscape", (1, 144, 256, 3)),
                                        ("selfie_segmentation_landscape_fp16", (1, 144, 256, 3))])
def test_committed_conversion_matches_reference(shared_dir, stem, shape):
    import onnxruntime as ort

    ref_path = shared_dir / "models" / f"{stem}.onnx"
    if not ref_path.is_file():
        pytest.skip(f"no reference {ref_path}")
    mine, _ = resolve_model(REPO_MODELS_DIR, stem)  # also checks the committed sha256
    rgb = _rgb(shared_dir / TUM / "rgb" / f"{FRAME}.png")  # a real frame with people in it
    x = (cv2.resize(rgb, (shape[2], shape[1]), interpolation=cv2.INTER_AREA) / 255.0)[None]
    dt = np.float16 if stem.endswith("fp16") else np.float32
    outs = []
    for p in (mine, ref_path):
        s = ort.InferenceSession(str(p), providers=["CPUExecutionProvider"])
        outs.append(s.run(None, {s.get_inputs()[0].name: x.astype(dt)})[0].astype(np.float32))
    assert outs[0].shape == (1, shape[1], shape[2], 1)
    assert outs[0].max() > 0.9  # the people are found: not a trivially matching all-zero map
    assert np.abs(outs[0] - outs[1]).max() < 1e-3


def test_landscape_person_iou_on_real_tum_frame(shared_dir):
    rgb = _rgb(shared_dir / TUM / "rgb" / f"{FRAME}.png")
    gt = cv2.imread(str(shared_dir / TUM / "masks/yolact_person" / f"{FRAME}.png"), 0) > 0
    seg = SelfieSegmenter(LANDSCAPE)
    m = seg.detect(_frame(rgb))
    iou = mask_iou(m.dynamic, gt)
    recall = np.count_nonzero(m.dynamic & gt) / np.count_nonzero(gt)
    print(f"selfie landscape on TUM {FRAME}: IoU {iou:.3f} recall {recall:.3f} vs YOLACT")
    assert m.source == "detector" and all(d.class_name == "person" for d in m.detections)
    assert len(m.detections) >= 1
    assert iou > 0.55 and recall > 0.75


def test_fp16_model_agrees_with_fp32_on_real_frame(shared_dir):
    rgb = _rgb(shared_dir / TUM / "rgb" / f"{FRAME}.png")
    a = SelfieSegmenter(LANDSCAPE).detect(_frame(rgb)).dynamic
    b = SelfieSegmenter(_with_selfie_model(LANDSCAPE, "selfie_segmentation_landscape_fp16")
                        ).detect(_frame(rgb)).dynamic
    assert mask_iou(a, b) > 0.97


def test_default_general_model_letterboxed_finds_the_whole_person_on_real_tum_frame(shared_dir):
    # The CPU default (square model, letterbox, low threshold, 10 px dilation): recall first.
    rgb = _rgb(shared_dir / TUM / "rgb" / f"{FRAME}.png")
    gt = cv2.imread(str(shared_dir / TUM / "masks/yolact_person" / f"{FRAME}.png"), 0) > 0
    cfg = PerceptionConfig(detector="selfie")
    assert cfg.detect.selfie.model == "selfie_segmentation" and cfg.detect.selfie.resize == "letterbox"
    m = SelfieSegmenter(cfg).detect(_frame(rgb))
    recall = np.count_nonzero(m.dynamic & gt) / np.count_nonzero(gt)
    same_dilation = dataclasses.replace(LANDSCAPE, detect=dataclasses.replace(LANDSCAPE.detect,
                                                                             dilate_px=cfg.detect.dilate_px))
    land = SelfieSegmenter(same_dilation).detect(_frame(rgb)).dynamic
    recall_land = np.count_nonzero(land & gt) / np.count_nonzero(gt)
    assert recall > 0.95 and recall > recall_land and mask_iou(m.dynamic, gt) > 0.4


def _post(prob, lb, thr, min_area, dilate_px, step=1, depth=None):
    cfg = DetectConfig(dilate_px=dilate_px, flush_min_fraction=0.15, selfie=SelfieConfig(threshold=thr, min_area_px=min_area, post_step=step))
    return selfie_postprocess(prob, lb, np.zeros((480, 640), np.float32) if depth is None else depth, cfg)


@pytest.mark.parametrize("step", [1, 2])
def test_postprocess_maps_back_threshold_and_dilation(step):
    # A synthetic probability map: a block in the model's input grid maps to the right frame pixels.
    prob = np.zeros((144, 256), np.float32)
    prob[36:108, 64:128] = 1.0  # rows 1/4..3/4, cols 1/4..1/2 of the input
    x, lb = selfie_preprocess(np.zeros((480, 640, 3), np.uint8), 256, 144, "stretch")
    assert x.shape == (1, 144, 256, 3) and x.dtype == np.float32
    dyn, dets, _ = _post(prob, lb, 0.5, 0, 0, step)
    expect = np.zeros((480, 640), bool)
    expect[120:360, 160:320] = True
    assert dyn.shape == (480, 640) and mask_iou(dyn, expect) > 0.97
    assert len(dets) == 1 and np.allclose(dets[0].box_xyxy, (160, 120, 320, 360), atol=step + 1)
    dyn3, _, _ = _post(prob, lb, 0.5, 0, 4, step)
    assert dyn3.sum() > dyn.sum() and (dyn3 | dyn).sum() == dyn3.sum()
    # Letterbox of 640x480 into 256x144: the frame occupies the central 192 columns.
    _, lb2 = selfie_preprocess(np.zeros((480, 640, 3), np.uint8), 256, 144, "letterbox")
    assert (lb2.pad_x, lb2.pad_y, lb2.width, lb2.height) == (32, 0, 192, 144)
    prob2 = np.zeros((144, 256), np.float32)
    prob2[:, 32:128] = 1.0  # left half of the frame
    dyn2, _, _ = _post(prob2, lb2, 0.5, 0, 0, step)
    assert abs(dyn2[:, :320].mean() - 1.0) < 0.02 and dyn2[:, 330:].sum() == 0


def test_postprocess_on_the_coarse_grid_equals_full_resolution():
    # A soft person-like blob, a small speck and a flush poster (depth level with its wall):
    # the step-2 grid gives the full-resolution mask up to its outline, drops the same blobs.
    from rgs_edge.perception.masks import unletterbox

    yy, xx = np.mgrid[0:256, 0:256].astype(np.float32)
    body = np.clip(1.2 - np.hypot((xx - 100) / 30, (yy - 120) / 60), 0, 1)
    poster = np.zeros_like(body)
    poster[150:200, 190:230] = 0.9
    prob = np.maximum(body, poster)
    prob[60:64, 200:204] = 0.9  # 10x10 frame px after the letterbox: under min_area_px
    _, lb = selfie_preprocess(np.zeros((480, 640, 3), np.uint8), 256, 256, "letterbox")
    depth = np.full((480, 640), 3.0, np.float32)  # the wall; the poster is flush with it
    depth[unletterbox(body, lb, 256, 256, 640, 480) > 0.3] = 1.5  # the person stands in front
    full, dets1, drop1 = _post(prob, lb, 0.3, 200, 10, 1, depth)
    grid, dets2, drop2 = _post(prob, lb, 0.3, 200, 10, 2, depth)
    poster_px = unletterbox(poster, lb, 256, 256, 640, 480) > 0.5
    for m, dropped in ((full, drop1), (grid, drop2)):
        assert dropped >= 1 and not (m & poster_px).any() and not m[:100, 480:540].any()  # poster, speck
    assert len(dets1) == len(dets2) == 1  # the person
    assert mask_iou(full, grid) > 0.98
    assert np.allclose(dets1[0].box_xyxy, dets2[0].box_xyxy, atol=3)


def test_nan_output_is_model_error(tmp_path):
    p = save(nan_model([1, 144, 256, 3], reduce_last=True), tmp_path / "nan.onnx")
    register(tmp_path, "selfie_nan", p, {"x": [1, 144, 256, 3]}, layout="NHWC")
    seg = SelfieSegmenter(PerceptionConfig(models_dir=str(tmp_path),
                                           detect=DetectConfig(selfie=SelfieConfig(model="selfie_nan"))))
    with pytest.raises(ModelError, match="non-finite"):
        seg.detect(_frame(np.zeros((48, 64, 3), np.uint8)))
    # A model whose output has the wrong size is a ModelError too, not a reshape crash.
    p = save(nan_model([1, 144, 256, 3]), tmp_path / "wide.onnx")
    register(tmp_path, "selfie_wide", p, {"x": [1, 144, 256, 3]}, layout="NHWC")
    seg = SelfieSegmenter(PerceptionConfig(models_dir=str(tmp_path),
                                           detect=DetectConfig(selfie=SelfieConfig(model="selfie_wide"))))
    with pytest.raises(ModelError, match="output"):
        seg.detect(_frame(np.zeros((48, 64, 3), np.uint8)))


@pytest.mark.models
def test_converter_reproduces_committed_files(tmp_path):
    """Needs the mediapipe==0.10.21 wheel: set RGS_MEDIAPIPE_WHEEL to its path."""
    wheel = os.environ.get("RGS_MEDIAPIPE_WHEEL")
    if not wheel or not Path(wheel).is_file():
        pytest.skip("set RGS_MEDIAPIPE_WHEEL to a mediapipe-0.10.21 wheel to run the converter")
    pytest.importorskip("tflite")
    import importlib.util

    from rgs_edge.io.manifest import load_manifest, sha256_file
    spec = importlib.util.spec_from_file_location("convert_selfie", REPO_MODELS_DIR.parent / "deploy/convert_selfie.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["convert_selfie"] = mod  # dataclasses look their module up while being defined
    spec.loader.exec_module(mod)
    written = mod.convert_all(mod.read_sources(Path(wheel)), tmp_path)
    manifest = {e.file: e.sha256 for e in load_manifest(REPO_MODELS_DIR).values()}
    assert len(written) == 4
    for name, sha in written.items():
        assert sha == manifest[name] == sha256_file(tmp_path / name)


def test_blobs_kept_removes_small_blobs_and_boxes_the_rest_from_one_labelling():
    from rgs_edge.perception.masks import blobs_kept, dilate, remove_small

    m = np.zeros((60, 80), bool)
    m[10:30, 10:20] = True  # 200 px: kept
    m[40:43, 60:63] = True  # 9 px: removed
    m[5:15, 50:70] = True  # 200 px: kept
    prob = np.where(m, 0.8, 0.1).astype(np.float32)
    prob[10:20, 10:20] = 0.6
    out, dets = blobs_kept(m, prob, 100, 2, "person")
    np.testing.assert_array_equal(out, dilate(remove_small(m, 100), 2))
    assert [d.box_xyxy for d in dets] == [(48.0, 3.0, 72.0, 17.0), (8.0, 8.0, 22.0, 32.0)]
    assert [round(d.score, 3) for d in dets] == [0.8, 0.7]
    empty, none = blobs_kept(np.zeros((5, 5), bool), None, 1, 3, "person")
    assert not empty.any() and none == ()
