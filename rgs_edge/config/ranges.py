"""The allowed range of every numeric config value, checked when a config is built.

Keyed by the config class and field (the field's meaning is documented beside it, in the
stage's config.py; its range is here, in one table, so `tests/config/test_ranges.py` can require
one for every int/float of RunConfig). Specs: ">=0", ">0", ">=1", "[a,b]", "(a,b]", "[a,b)",
"(a,b)", "any". Non-finite floats (.nan, .inf) are refused everywhere. Cross-field rules
(min <= max and the like) stay in each class's validate().
"""

from __future__ import annotations

import math

from rgs_edge.errors import ConfigError

_UNIT = "[0,1]"

RANGES: dict[str, dict[str, str]] = {
    "SourceConfig": {"max_assoc_dt_s": ">0", "max_depth_m": ">0", "synth_frames": ">=2", "synth_seed": ">=0",
                     "preload_max_mb": ">=0"},
    "SessionConfig": {"cpu_threads": ">=0", "warmup_runs": ">=0"},
    "DetectConfig": {"dilate_px": ">=0", "memory_max_overlap": _UNIT, "memory_apart_px": ">=0", "memory_max_s": ">=0", "memory_min_score": _UNIT, "flush_min_fraction": _UNIT, "flush_jump_m": ">0"},
    "StillConfig": {
        "min_s": ">=0", "voxel_m": ">0", "min_overlap": _UNIT, "min_voxels": ">=1", "off_detections": ">=1",
        "motion_share": _UNIT, "assoc_m": ">0", "forget_s": ">0", "step": "[1,16]", "max_score": _UNIT},
    "TrimConfig": {"behind_m": ">=0", "band_px": ">=0", "inner_px": ">=0", "step": "[1,16]"},
    "SelfieConfig": {"threshold": _UNIT, "min_area_px": ">=0", "post_step": "[1,8]", "snap_fraction": _UNIT,
                     "border_tile_px": ">=0", "border_every": ">=1",
                     "border_gap_px": ">=0", "border_max_overlap": _UNIT},
    "YoloConfig": {"score": _UNIT, "iou": _UNIT, "mask_threshold": _UNIT, "max_det": ">=1"},
    "ScheduleConfig": {"every_n": ">=1", "max_mask_age_frames": ">=0", "pose_lag_frames": ">=0", "pose_wait_s": ">0"},
    "PropagateConfig": {"border_px": ">=0", "grow_px_per_frame": ">=0", "scale": "[1,16]"},
    "MotionConfig": {
        "residual_m": ">0", "min_region_px": ">=0", "region_fraction": _UNIT, "downscale": ">=1", "ref_gap": ">=1",
        "every": ">=1", "surface_fraction": _UNIT, "flow_px": ">=0", "flow_min_eig": ">=0", "flow_fb_px": ">=0",
        "flow_surface_fraction": _UNIT, "max_fraction": _UNIT, "max_free_fraction": _UNIT, "dilate_px": ">=0",
        "left_behind_m": ">=0", "flow_fb_rel": "[0,1]", "flow_patch_stride": "[0,16]",
        "flow_refine_iterations": "[-1,100]", "classless_dilate_px": ">=0", "classless_max_overlap": _UNIT},
    "ResidualConfig": {"radius_px": ">=1", "min_points": ">=2", "frames": ">=1", "residual_tol_px": ">=0"},
    "KeyframePolicyConfig": {
        "n_min": ">=0", "rho": _UNIT, "t_gap": ">=1", "orb_ref_ratio": _UNIT, "orb_min_frames": ">=0",
        "orb_max_frames": ">=1", "orb_close_depth_m": ">0", "orb_tracked_close_max": ">=0",
        "orb_untracked_close_min": ">=0", "orb_min_obs": ">=1"},
    "FeatureConfig": {
        "n_features": ">=10", "oversample": "[1,10]", "n_levels": "[1,16]", "scale_factor": "(1,4]",
        "fast_threshold": "[1,255]", "min_fast_threshold": "[1,255]", "edge_threshold": "[0,100]",
        "grid_cell_px": ">=8", "depth_min_m": ">=0", "depth_max_m": ">0"},
    "MatchingConfig": {
        "window_px": ">0", "wide_window_px": ">0", "min_matches": ">=0", "max_hamming": "[0,256]",
        "ratio": "(0,1]", "octave_tolerance": ">=0", "fallback_ratio": "(0,1]"},
    "PoseConfig": {
        "ransac_reproj_px": ">0", "ransac_iterations": ">=1", "ransac_confidence": "(0,1)", "chi2_mono": ">0",
        "chi2_rgbd": ">0", "rounds": ">=1", "iterations": ">=1", "converged_twist": ">0",
        "virtual_baseline_m": ">0", "min_inliers": ">=6", "restart_dist_m": ">=0", "restart_angle_deg": ">=0",
        "motion_prior_m": ">=0", "motion_prior_deg": ">=0"},
    "LocalMapConfig": {
        "n_recent_kfs": ">=1", "max_local_kfs": ">=1", "near_kf_dist_m": ">=0", "near_kf_angle_deg": "[0,180]",
        "min_init_points": ">=6", "max_new_points": ">=0", "fuse_radius_px": ">=0", "fuse_depth_rel": ">=0",
        "fuse_max_hamming": "[0,256]", "depth_edge_rel": ">=0", "cull_found_ratio": _UNIT,
        "cull_min_visible": ">=0", "cull_min_kf_obs": ">=0", "cull_after_kfs": ">=0"},
    "LocalBAConfig": {"thread_nice": "[0,19]", "window_kfs": ">=2", "max_fixed_kfs": ">=0", "iterations": ">=1",
                      "converged_rel": "[0,1)",
                      "min_point_obs": ">=1"},
    "PoseGuardConfig": {
        "max_jump_m": ">0", "max_jump_deg": ">0", "driver_chi2_factor": ">=1", "min_drivers": ">=1",
        "max_region_fraction": "(0,1]", "margin_px": ">=0", "accept_ratio": "(0,1)"},
    "CullingConfig": {
        "redundant_ratio": "(0,1]", "min_observers": ">=1", "octave_tolerance": ">=0", "min_age_kfs": ">=1",
        "min_point_kfs": ">=0", "compact_min_bad": ">=0"},
    "MapKeyframeConfig": {"min_translation_m": ">=0", "min_rotation_deg": "[0,180]", "max_interval_s": ">=0"},
    "RelocConfig": {"max_candidates": ">=1", "min_inliers": ">=6"},
    "LoopConfig": {
        "min_kf_gap": ">=1", "every_n_kfs": ">=1", "max_candidates": ">=1", "verify_candidates": ">=1",
        "index_bits": "[1,16]", "index_tables": "[1,16]", "min_score": ">=0", "min_inliers": ">=6",
        "min_correction_m": ">=0", "max_residual_ratio": _UNIT, "max_shift_ratio": ">0"},
    "RestorationConfig": {
        "tracker_fill_keyframes": ">=0", "crop_margin_px": ">=0", "temporal_keyframes": ">=0",
        "temporal_depth_tol_m": ">0", "telea_radius_px": ">=1", "telea_downscale": ">=1"},
    "MapperConfig": {
        "resolution_scale": "(0,1]", "sh_degree": "[0,3]", "ssim_lambda": _UNIT, "restored_weight": _UNIT,
        "depth_weight": ">=0", "window_size": ">=1", "window_prob": _UNIT, "tile_size": ">=1",
        "checkpoint_every_kf": ">=0", "holdout_every": ">=0", "seed": ">=0", "torch_threads": ">=1",
        "cpu_tile_size": "[1,16]", "threads": ">=0", "min_transmittance": "[0,1)"},
    "LearningRates": {"means": ">=0", "log_scales": ">=0", "quats": ">=0", "logit_opacities": ">=0", "sh_dc": ">=0",
                      "sh_rest": ">=0"},
    "BudgetConfig": {"share_s_per_s": ">=0", "time_s": ">0", "iterations": ">=1", "min_iterations": ">=0", "max_gaussians": ">=1",
                     "max_memory_mb": ">0", "max_keyframes": ">=1", "max_keyframes_mb": ">=0",
                     "evict_fraction": "[0,1]", "final_time_s": ">=0"},
    "DensifyConfig": {
        "every": ">=1", "start_after": ">=0", "grad_threshold": ">=0", "percent_dense": ">=0", "min_opacity": _UNIT,
        "max_world_scale": ">0", "max_screen_fraction": "(0,1]", "opacity_reset_every": ">=0",
        "opacity_reset_value": "(0,1)"},
    "SeedConfig": {
        "stride": ">=1", "alpha_threshold": _UNIT, "depth_rel_threshold": ">=0", "init_opacity": "(0,1)",
        "scale_factor": ">0", "knn": ">=1", "min_scale_px": ">0", "max_scale_px": ">0", "min_depth_m": ">=0",
        "max_depth_m": ">0"},
    "ThreadsConfig": {"opencv": "[0,256]", "blas": "[0,256]", "gil_switch_interval_ms": "[0,1000]"},
    "StageNiceConfig": {k: "[0,19]" for k in ("source", "perception", "tracker", "writer", "restoration", "mapper")},
    "StageRealtimeConfig": {k: "[0,99]" for k in ("perception", "tracker", "writer", "restoration")},
    "MallocConfig": {"mmap_threshold_mb": "[0,1024]", "trim_threshold_mb": "[0,1024]"},
    "RuntimeConfig": {
        "ring_capacity": ">=1", "realtime_ring_capacity": ">=1", "max_frame_age_ms": ">=0", "max_stale_in_row": ">=1",
        "keyframe_queue_capacity": ">=1", "refine_slice_s": ">0", "mapper_stall_s": ">0", "stop_drain_s": ">0",
        "run_json_period_s": ">0", "progress_log_period_s": ">0"},
    "ProfilingConfig": {"sample_period_s": ">0", "trace_max_records": ">=1"},
    "ServiceConfig": {"checkpoint_interval_s": ">0", "stall_s": ">0", "first_frame_grace_s": ">=0",
                      "status_period_s": ">0", "keep_checkpoints": ">=1", "metrics_port": "[0,65535]"},
    "ObserveConfig": {"image_period_s": ">=0", "image_scale": "(0,1]", "map_max_points": ">=1",
                      "map_period_s": ">=0", "queue_frames": ">=1", "queue_timings": ">=1", "queue_other": ">=1",
                      "close_timeout_s": ">=0"},
}


def _parse(spec: str) -> tuple[float, float, bool, bool]:
    """spec -> (lo, hi, lo_open, hi_open)."""
    if spec == "any":
        return -math.inf, math.inf, False, False
    if spec.startswith(">="):
        return float(spec[2:]), math.inf, False, False
    if spec.startswith(">"):
        return float(spec[1:]), math.inf, True, False
    lo, hi = spec[1:-1].split(",")
    return float(lo), float(hi), spec[0] == "(", spec[-1] == ")"


def describe(spec: str) -> str:
    lo, hi, lo_open, hi_open = _parse(spec)
    if hi == math.inf:
        return f"{'>' if lo_open else '>='} {lo:g}"
    return f"within {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def check_value(path: str, spec: str, value) -> None:
    """ConfigError naming path, value and range when value (a number or a list of numbers) is out."""
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            check_value(f"{path}[{i}]", spec, v)
        return
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path}: must be a finite number, got {value!r}")
    lo, hi, lo_open, hi_open = _parse(spec)
    ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        raise ConfigError(f"{path}: must be {describe(spec)}, got {value!r}")


def check_ranges(obj, path: str) -> None:
    """Check every field of a config dataclass instance that has a range here."""
    table = RANGES.get(type(obj).__name__, {})
    for name, spec in table.items():
        if hasattr(obj, name):
            check_value(f"{path}.{name}" if path else name, spec, getattr(obj, name))
