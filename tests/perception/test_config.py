"""Perception config sections: the old flat keys, their new places, and unchanged defaults."""

import pytest

from rgs_edge.config import load_config, to_dict
from rgs_edge.errors import ConfigError
from rgs_edge.perception.config import MOVED_KEYS

# `to_dict(load_config("cpu").perception)` at commit 09bf4ba, the last one with flat keys.
CPU_PERCEPTION_AT_09BF4BA = {
    "cadence": "every_n", "combine": "class_or_motion", "detect_async": False, "detect_memory": True,
    "detector": "selfie", "dilate_px": 10, "every_n": 2, "max_mask_age_frames": 15, "models_dir": "",
    "motion_downscale": 2, "motion_every": 2, "motion_flow_min_eig": 0.001, "motion_flow_px": 0.0,
    "motion_flow_surface_fraction": 0.1, "motion_max_fraction": 0.3, "motion_min_region_px": 400,
    "motion_ref_gap": 3, "motion_region_fraction": 0.15, "motion_residual_m": 0.06,
    "motion_surface_fraction": 0.03, "on_model_error": "stop", "pose_lag_frames": 2, "pose_wait_s": 120.0,
    "propagate": True, "propagate_border_px": 32, "propagate_flow": True, "propagate_grow_px_per_frame": 1.0,
    "selfie_min_area_px": 200, "selfie_model": "selfie_segmentation", "selfie_resize": "letterbox",
    "selfie_threshold": 0.2,
    "session": {"cpu_threads": 0, "io_binding": True, "providers": "auto", "trt_cache_dir": "",
                "trt_fp16": True, "warmup_runs": 2},
    "yolo_classes": ["person"], "yolo_iou": 0.45, "yolo_mask_threshold": 0.5, "yolo_max_det": 50,
    "yolo_model": "yolov8s-seg", "yolo_score": 0.25,
}

# What the cpu profile changed on purpose since (old key or new key -> value now): the grid
# propagation and the reduced-resolution motion check of the throughput work, ORT on one thread;
# the flow motion test on, with its forward-backward check; detect memory joins only missed people;
# the selfie clean-up on every 2nd pixel; the selfie blobs grown to surfaces with an 8 px margin.
CHANGED_SINCE = {"motion_downscale": 3, "session": {**CPU_PERCEPTION_AT_09BF4BA["session"], "cpu_threads": 1},
                 "motion_flow_px": 2.0, "dilate_px": 8}
ADDED_SINCE = {"propagate.scale": 4, "motion.flow_fb_px": 0.5, "detect.memory_max_overlap": 0.3,
               "residual.enabled": True, "residual.radius_px": 24, "residual.min_points": 4,
               "residual.residual_tol_px": 3.0, "residual.frames": 3,
               "detect.flush_min_fraction": 0.15, "detect.flush_jump_m": 0.1, "motion.flow_preset": "medium",
               "detect.flush_keep_border": False, "detect.selfie.post_step": 2,
               "trim.behind_m": 0.15, "trim.band_px": 20, "trim.inner_px": 3, "trim.step": 4,
               "detect.selfie.snap_fraction": 0.5, "propagate.flow_mode": "shift", "motion.max_free_fraction": 0.5,
               "still.enabled": True, "still.min_s": 1.0, "still.voxel_m": 0.1, "still.min_overlap": 0.5,
               "still.off_detections": 3, "still.motion_share": 0.05, "still.min_voxels": 8, "still.assoc_m": 0.5,
               "still.forget_s": 2.0, "still.step": 4, "still.max_score": 0.7,
               "detect.memory_max_s": 0.0, "detect.memory_min_score": 0.7, "motion.flow_from_prediction": True,
               "motion.propagate_flow": False, "motion.dilate_px": 0, "motion.left_behind_m": 0.3,
               "motion.flow_fb_rel": 0.03, "motion.flow_patch_stride": 0, "motion.flow_refine_iterations": -1,
               "detect.selfie.border_tile_px": 0, "detect.selfie.border_every": 1, "detect.selfie.border_gap_px": 32,
               "detect.selfie.border_max_overlap": 0.3, "motion.classless_dilate_px": 0,
               "motion.classless_max_overlap": 0.5, "detect.memory_apart_px": 24}


def _lookup(d: dict, dotted: str):
    for part in dotted.split("."):
        d = d[part]
    return d


def test_cpu_profile_resolves_to_the_values_of_the_flat_layout():
    new = to_dict(load_config("cpu").perception)
    for old_key, old_value in CPU_PERCEPTION_AT_09BF4BA.items():
        want = CHANGED_SINCE.get(old_key, old_value)
        assert _lookup(new, MOVED_KEYS.get(old_key, old_key)) == want, old_key
    for new_key, value in ADDED_SINCE.items():
        assert _lookup(new, new_key) == value, new_key
    # Nothing new and nothing lost: every resolved leaf is one of the old keys.
    def leaves(d: dict, prefix: str = "") -> set[str]:
        out = set()
        for k, v in d.items():
            out |= leaves(v, f"{prefix}{k}.") if isinstance(v, dict) and k != "session" else {prefix + k}
        return out
    moved_back = {new_key: old for old, new_key in MOVED_KEYS.items()}
    assert {moved_back.get(k, k) for k in leaves(new)} == set(CPU_PERCEPTION_AT_09BF4BA) | set(ADDED_SINCE)


@pytest.mark.parametrize("old_key", sorted(MOVED_KEYS))
def test_an_old_flat_key_names_its_new_key(old_key):
    value = {"propagate": "true", "yolo_classes": "[person]"}.get(old_key, "1")
    with pytest.raises(ConfigError, match=rf"^perception\.{old_key} moved to perception\.{MOVED_KEYS[old_key]}$"):
        load_config(None, [f"perception.{old_key}={value}"])


def test_old_flat_key_in_a_profile_file_is_an_error(tmp_path):
    (tmp_path / "old.yaml").write_text("inherit: cpu\nperception:\n  propagate_border_px: 16\n")
    with pytest.raises(ConfigError, match="perception.propagate_border_px moved to perception.propagate.border_px"):
        load_config(tmp_path / "old.yaml")


def test_sections_load_validate_and_keep_the_scalar_selectors():
    cfg = load_config(None, ["perception.detector=yolov8seg", "perception.cadence=keyframe",
                             "perception.propagate.enabled=false", "perception.detect.yolo.classes=[person, chair]",
                             "perception.motion.flow_px=1.5", "perception.schedule.max_mask_age_frames=9"])
    p = cfg.perception
    assert (p.detector, p.cadence, p.propagate.enabled) == ("yolov8seg", "keyframe", False)
    assert p.detect.yolo.classes == ("person", "chair") and p.motion.flow_px == 1.5
    assert p.schedule.max_mask_age_frames == 9
    for bad, where in (("detect.selfie.threshold=1.5", "perception.detect.selfie.threshold"),
                       ("propagate.border_px=-1", "perception.propagate.border_px"),
                       ("motion.ref_gap=0", "perception.motion.ref_gap"),
                       ("detect.yolo.classes=[]", "perception.detect.yolo.classes"),
                       ("schedule.pose_wait_s=0", "perception.schedule"),
                       ("motion.dilate_px=-2", "perception.motion.dilate_px")):
        with pytest.raises(ConfigError, match=where):
            load_config(None, [f"perception.{bad}"])
    with pytest.raises(ConfigError, match="unknown config key 'perception.motion.flow'"):
        load_config(None, ["perception.motion.flow=1"])
    with pytest.raises(ConfigError, match="perception.motion.propagate_flow: needs perception.propagate.flow"):
        load_config(None, ["perception.motion.propagate_flow=true", "perception.propagate.flow=false"])
    with pytest.raises(ConfigError, match=r"perception.motion.flow_fb_rel: .* set perception.motion.flow_fb_px > 0"):
        load_config(None, ["perception.motion.flow_fb_rel=0.05", "perception.motion.flow_fb_px=0"])
    for bad in ("flow_fb_rel=-0.1", "flow_patch_stride=-1", "flow_refine_iterations=-2"):
        with pytest.raises(ConfigError, match=f"perception.motion.{bad.split('=')[0]}"):
            load_config(None, [f"perception.motion.{bad}"])
