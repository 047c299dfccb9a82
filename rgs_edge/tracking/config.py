"""Tracker section of the config (`tracker:` in a profile). Every key is documented here.

Pixel thresholds are at pyramid level 0 and full resolution; an octave-o keypoint's noise is
taken as scale_factor**o pixels, so the chi-square / Huber thresholds are in whitened units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal


@dataclass(frozen=True, slots=True)
class KeyframePolicyConfig:
    # "rgs": the paper's rule, N_t >= n_min and (M_tk / N_k <= rho or t - k >= t_gap).
    # "orbslam3": ORB-SLAM3's RGB-D rule (ref-keyframe ratio, close points, max frames).
    rule: Literal["rgs", "orbslam3"] = "rgs"
    n_min: int = 50  # N_min: tracked (inlier) features a frame needs to become a keyframe
    rho: float = 0.9  # overlap ratio M_tk / N_k at or below which a keyframe is wanted
    t_gap: int = 20  # T_gap: frames since the last keyframe that force a keyframe
    # How M_tk counts keyframe k's tracked points (its N_k set) in frame t:
    # "visible": those inside t's view at t's refined pose (in front, in depth range, on a static
    #   pixel): a geometric overlap, immune to ORB's frame-to-frame match churn;
    # "matched": those matched as inliers in t. Many of a frame's matches change from one
    #   frame to the next (keypoint repeatability, ratio test), so M_tk / N_k drops below rho
    #   after one frame and a keyframe is made at nearly every frame.
    overlap: Literal["visible", "matched"] = "visible"
    # ORB-SLAM3 RGB-D rule parameters (used only when rule == "orbslam3").
    orb_ref_ratio: float = 0.75  # thRefRatio: inliers below this share of the ref kf's points
    orb_min_frames: int = 0  # mMinFrames: frames after a keyframe before c1b may fire
    orb_max_frames: int = 30  # mMaxFrames (= fps): frames after which c1a fires
    orb_close_depth_m: float = 3.0  # thDepth: "close" points are nearer than this
    orb_tracked_close_max: int = 100  # bNeedToInsertClose: tracked close < this ...
    orb_untracked_close_min: int = 70  # ... and untracked close > this
    orb_min_obs: int = 3  # a ref-kf point counts with >= this many observations (RGB-D ones count 2)


@dataclass(frozen=True, slots=True)
class FeatureConfig:
    n_features: int = 1000  # keypoints kept per frame after the even-distribution retention
    oversample: float = 1.3  # ORB detects oversample * n_features candidates before retention
    # 4 levels x 1.3 span 2.2x in scale (ORB-SLAM's 8 x 1.2: 3.6x) for a good part less
    # extraction time, and track the generator's sequences no worse (`rgs-edge bench tracker`
    # with --set tracker.features.n_levels=8 tracker.features.scale_factor=1.2 compares).
    # Relocalisation and loops tolerate less change of distance; raise n_levels where a robot
    # revisits places from much farther away.
    n_levels: int = 4  # pyramid levels
    scale_factor: float = 1.3  # pyramid scale between levels
    # FAST costs per pixel passing its first test: 40 is much cheaper than 20 on textured frames
    fast_threshold: int = 40
    # a frame with fewer than n_features keypoints at fast_threshold is detected again at this one
    # (= fast_threshold: never)
    min_fast_threshold: int = 10
    # hand the dynamic mask to ORB (its budget goes to static corners, for the cost of a mask
    # pyramid per frame). False: ask ORB for n / (static share) keypoints and drop the dynamic
    # ones by their pixel: a little cheaper, a little worse ATE on the generator's people
    # sequence (`rgs-edge bench tracker`), so not the default.
    mask_to_detector: bool = True
    fast_score: bool = True  # rank candidates by FAST score (cheaper) instead of Harris
    edge_threshold: int = 19  # border without features, px (ORB's patch needs >= 19 at 31 px)
    grid_cell_px: int = 48  # cell size of the even distribution grid, px
    depth_min_m: float = 0.1  # keypoint depths outside [min, max] are treated as invalid
    depth_max_m: float = 8.0


@dataclass(frozen=True, slots=True)
class MatchingConfig:
    window_px: float = 12.0  # projection search radius at level 0 (scaled by the octave scale)
    wide_window_px: float = 36.0  # radius of the retry when the first search finds too few
    min_matches: int = 40  # fewer projection matches than this triggers the wide retry
    max_hamming: int = 64  # ORB descriptor distance accepted for a match (of 256 bits)
    ratio: float = 0.85  # best / second-best distance ratio among the candidates in the window
    octave_tolerance: int = 1  # |predicted octave - keypoint octave| allowed
    fallback_ratio: float = 0.75  # Lowe ratio of the brute-force frame-to-keyframe fallback


@dataclass(frozen=True, slots=True)
class PoseConfig:
    ransac_reproj_px: float = 4.0  # PnP-RANSAC inlier threshold, px
    ransac_iterations: int = 100
    ransac_confidence: float = 0.99
    chi2_mono: float = 5.991  # outlier threshold of a 2-dof (no depth) whitened residual
    chi2_rgbd: float = 7.815  # outlier threshold of a 3-dof (reprojection + depth) residual
    rounds: int = 3  # robust refinement rounds (outliers re-classified after each)
    iterations: int = 5  # Gauss-Newton iterations per round (stops early once converged)
    converged_twist: float = 1e-6  # a step |twist| below this (m / rad) ends a round's iterations
    virtual_baseline_m: float = 0.25  # depth residual as a virtual stereo disparity bf/z (ORB-SLAM: bf);
    # 1 whitened unit = z^2 / (fx * b) m of depth: 0.25 m gives ~3 cm at 2 m, near RGB-D sensor noise
    # (0.08, ORB-SLAM's TUM value, weighs depth ~3x less and tracks the generated scenes worse)
    min_inliers: int = 20  # fewer inliers after refinement: the frame is LOST
    # a RANSAC pose farther than this from the motion prediction (camera centre, m / rotation,
    # deg) is refined from the prediction too and the start with more inliers wins (reprojection-
    # only RANSAC can be pulled cm off by unmasked dynamic matches; costs one refinement then)
    restart_dist_m: float = 0.01
    restart_angle_deg: float = 0.5
    # Motion prior of the frame pose (pose_opt.MotionPrior): the deviation of the camera from the
    # constant-velocity prediction enters the refinement with these standard deviations (per
    # frame; m, deg). 0 = off. Matches spread over the view outweigh it by orders of magnitude;
    # it holds the directions a narrow strip of static scene leaves loose.
    motion_prior_m: float = 0.0
    motion_prior_deg: float = 0.0
    second_pass: bool = False  # re-match the local map at the refined pose and refine again
    # (a second matching and refinement per frame for little ATE on the generated scenes)


@dataclass(frozen=True, slots=True)
class LocalMapConfig:
    n_recent_kfs: int = 4  # the most recent keyframes always belong to the local map
    max_local_kfs: int = 12  # cap on local keyframes (recent + covisible + nearby)
    near_kf_dist_m: float = 1.0  # keyframes nearer than this (and looking alike) are local too
    near_kf_angle_deg: float = 40.0  # optical-axis angle bound of "looking alike"
    min_init_points: int = 100  # keypoints with valid depth needed to initialise the map
    max_new_points: int = 600  # new points created per keyframe from its depth
    fuse_radius_px: float = 3.0  # unmatched keyframe keypoints this near a projected point ...
    fuse_depth_rel: float = 0.03  # ... at this relative depth agreement ...
    fuse_max_hamming: int = 100  # ... and descriptor distance are linked to it, not duplicated
    depth_edge_rel: float = 0.03  # reject a new point if its 3x3 depth spread exceeds this share
    cull_found_ratio: float = 0.25  # found / visible below this (after cull_min_visible) = bad
    cull_min_visible: int = 6
    cull_min_kf_obs: int = 2  # a point not seen by this many keyframes ...
    cull_after_kfs: int = 3  # ... this many keyframes after its creation is bad


@dataclass(frozen=True, slots=True)
class LocalBAConfig:
    enabled: bool = True
    # "thread": solved on the tracker's background thread, applied at a later frame (real time:
    #   the keyframe's frame does not pay for the BA; results depend on thread timing, so two runs
    #   can differ slightly). "inline": solved at the keyframe, in track() (bit-identical re-runs:
    #   use it for offline evaluation where determinism matters more than per-frame latency).
    #   Loop detection follows the same mode (its candidate scoring runs on that thread).
    mode: Literal["inline", "thread"] = "thread"
    # the thread lowers its own priority by this nice increment (Linux, per thread; 0 = keep):
    # where it shares a core with the tracker, the tracker's frame goes first
    thread_nice: int = 10
    window_kfs: int = 6  # keyframes optimised (the newest ones)
    max_fixed_kfs: int = 8  # other keyframes observing the window's points, held fixed
    iterations: int = 6  # Levenberg-Marquardt iterations per run at most (Huber at the chi-square bounds)
    # ... and fewer: a step that lowers the robust cost by less than this share of it ends the
    # run (LM from the tracked poses is at its optimum after a few steps; later ones move the
    # cost by parts per million). 0 = always run `iterations` steps.
    converged_rel: float = 1e-4
    min_point_obs: int = 2  # points seen by fewer keyframes in the problem are left out


@dataclass(frozen=True, slots=True)
class RelocConfig:
    enabled: bool = True
    max_candidates: int = 8  # keyframes tried per lost frame (best descriptor scores first)
    min_inliers: int = 30  # PnP-RANSAC inliers needed to accept a relocalisation


@dataclass(frozen=True, slots=True)
class LoopConfig:
    enabled: bool = True
    min_kf_gap: int = 30  # only keyframes this many kf ids older are loop candidates
    every_n_kfs: int = 3  # run detection at every n-th keyframe (descriptor scoring costs)
    # Which old keyframes are brute-force matched (the ratio-test count below scores them):
    # "index": every old keyframe is ranked by its bag of binary words (loop_index.py, no
    #   trained vocabulary) and the verify_candidates best are matched;
    # "subsample": max_candidates old keyframes, evenly spread, are all matched (a brute-force
    #   match costs about as much as ranking a few hundred keyframes in the index).
    candidates: Literal["index", "subsample"] = "index"
    verify_candidates: int = 4
    max_candidates: int = 40  # "subsample": the cap of evenly spread candidates
    # "index": each descriptor gives index_tables words of index_bits fixed bits each
    index_bits: int = 14
    index_tables: int = 3
    min_score: int = 80  # ratio-test matches for a candidate to be verified
    min_inliers: int = 60  # PnP-RANSAC inliers that accept a loop
    min_correction_m: float = 0.02  # smaller corrections are not worth a pose-graph run
    # A closure is accepted only when the optimised graph meets the loop edge to within this
    # share of its disagreement before (+1 cm / 1 deg) ...
    max_residual_ratio: float = 0.5
    # ... and moves no keyframe more than this many times that disagreement (+5 cm)
    max_shift_ratio: float = 3.0


@dataclass(frozen=True, slots=True)
class CullingConfig:
    """Keyframe culling (ORB-SLAM3's LocalMapping::KeyFrameCulling): at each new keyframe, a
    local keyframe whose map points (those with depth) are nearly all observed by enough other
    keyframes at the same or a finer scale adds nothing and is removed; its frames are
    re-anchored on the keyframe sharing most of its points, its observations erased, and the
    pose graph and loop candidates shrink with it. This is what bounds the map, the pose graph
    and the loop database over a long run in one place."""

    enabled: bool = True
    # share of a keyframe's depth-valid map points that must be redundant for it to be culled
    redundant_ratio: float = 0.9
    # a point is redundant when at least this many other keyframes observe it ...
    min_observers: int = 3
    # ... at an octave no coarser than the keyframe's own + this (ORB-SLAM: 1)
    octave_tolerance: int = 1
    # keyframes this new (kf ids from the newest) are never culled: local BA is still moving them
    min_age_kfs: int = 2
    # a map point left with fewer keyframe observations than this by a culling is culled too
    # (ORB-SLAM erases an RGB-D point seen by one keyframe only)
    min_point_kfs: int = 2
    # the point table is compacted (bad points dropped, ids renumbered) once bad rows outnumber
    # good ones and exceed this count
    compact_min_bad: int = 50000


@dataclass(frozen=True, slots=True)
class PoseGuardConfig:
    """The pose-spike guard: a frame whose pose jumps against the motion model, driven by
    matches crowded in one image region (a moving object the mask missed), is solved again
    without that region; the matched map points there are culled (they moved)."""

    enabled: bool = True
    # A refined pose farther than this from the constant-velocity prediction (camera centre m,
    # rotation deg) is examined. The hand-held motion model errs by a few mm per frame at 30 Hz.
    max_jump_m: float = 0.02
    max_jump_deg: float = 2.0
    # Inliers of the jumped pose that the prediction does not explain (chi-square above this
    # factor times the inlier bound) are the matches that drove the jump.
    driver_chi2_factor: float = 4.0
    min_drivers: int = 8  # fewer drivers: no region to blame
    # Their bounding box (grown by margin_px) must cover at most this share of the image:
    # a real change of motion moves the matches everywhere, a moving object only in one place.
    max_region_fraction: float = 0.35
    margin_px: float = 16.0
    # The re-solved pose is taken when it lies at most this share of the first jump from the
    # prediction (the region really was what pulled the pose away).
    accept_ratio: float = 0.5


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    keyframe: KeyframePolicyConfig = field(default_factory=KeyframePolicyConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    local_map: LocalMapConfig = field(default_factory=LocalMapConfig)
    local_ba: LocalBAConfig = field(default_factory=LocalBAConfig)
    reloc: RelocConfig = field(default_factory=RelocConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    pose_guard: PoseGuardConfig = field(default_factory=PoseGuardConfig)
    culling: CullingConfig = field(default_factory=CullingConfig)
