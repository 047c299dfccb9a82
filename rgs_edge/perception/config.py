"""Perception (dynamic masks) and restoration (keyframe inpainting) sections of the config.

Every key is documented here, once. Model names refer to entries of `<models_dir>/manifest.yaml`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from rgs_edge.errors import ConfigError


@dataclass(frozen=True, slots=True)
class SessionConfig:
    """How ONNX Runtime sessions are created (shared by every model of a run)."""

    # "auto" = TensorRT, then CUDA, then CPU, as far as this onnxruntime build offers them;
    # naming one provider makes it the first choice (CPU is always the last resort).
    providers: Literal["auto", "tensorrt", "cuda", "cpu"] = "auto"
    # Let TensorRT build FP16 engines (the model file itself stays what the manifest says).
    trt_fp16: bool = True
    # Engine and timing caches (TensorRT builds take minutes on an Orin; cache them on disk).
    # "" = ~/.cache/rgs-edge/trt.
    trt_cache_dir: str = ""
    # Intra-op threads for the CPU provider; 0 = onnxruntime's default (all cores).
    cpu_threads: int = 0
    # Runs of each model at start-up so the first real frame does not pay for lazy init.
    warmup_runs: int = 2
    # Bind outputs on the device and reuse buffers (only used with CUDA/TensorRT providers).
    io_binding: bool = True


@dataclass(frozen=True, slots=True)
class SelfieConfig:
    """MediaPipe selfie segmenter (perception.detector = "selfie"; perception/selfie.py)."""

    # Manifest name of the segmenter model. The general (square 256x256) model, letterboxed,
    # finds people the landscape one misses (partial bodies at the image border, people seen
    # from behind); the landscape model is a little cheaper.
    model: str = "selfie_segmentation"
    # How the frame is fitted to the model input: "letterbox" (aspect kept, borders; best with
    # the square model) or "stretch" (resize, uses every input pixel; best with the landscape
    # model on 4:3 frames).
    resize: Literal["stretch", "letterbox"] = "letterbox"
    # Person probability above which a pixel is dynamic (low: recall matters more than precision).
    threshold: float = 0.2
    # Drop connected person blobs smaller than this (px at full resolution); 0 = keep all.
    min_area_px: int = 200
    # The mask is thresholded, cleaned and dilated on every post_step-th frame pixel, then
    # upsampled: the model's 256 px across hold no detail finer than ~2.5 frame px at 640 wide,
    # and the clean-up's labelling and dilation cost a quarter at step 2. 1 = full resolution.
    post_step: int = 2
    # A blob grows to every smooth depth surface (perception/surfaces.py) that it covers for at
    # least this fraction, before the dilation: the model's outline at 256 px across falls short
    # of a person's edge and cuts off limbs and a second person half hidden behind the first,
    # while their body surfaces end at the person's outline (a depth step to the wall, a crease
    # to the floor). 0 = off.
    snap_fraction: float = 0.0
    # A second look at the side edges (perception/border_tiles.py): square tiles of this side
    # (frame px) along the left and right edges go through the model once more, as one mosaic
    # input, and those of their blobs that touch the side edge join the frame's probability.
    # The full view holds a 640 px frame at 0.4x, where a person cut by the edge scores 0 until
    # ~60 px of the body are in view. 0 = off. Off in the CPU profile: on generated sequences
    # it raised recall at the edges but, where a person the full view found stands beside
    # furniture at the edge, a tile's blob over both masked the furniture too, and in crowded
    # views, with little static scene left, that cost pose spikes (`rgs-edge bench tracker`).
    border_tile_px: int = 0
    # ... on every this-many-th detection (the mosaic is a second inference).
    border_every: int = 1
    # ... the two columns of tiles this many model px apart: side by side, a person filling a
    # right tile ran on into the left tile beside it in the model's output.
    border_gap_px: int = 32
    # ... a tile's edge blob joins only where the full view's blobs cover at most this fraction
    # of it: over a person the full view found, it runs on into the furniture beside them.
    border_max_overlap: float = 0.3

    def validate(self, path: str = "perception.detect.selfie") -> None:
        _check_fraction(path, "threshold", self.threshold)
        if 0 < self.border_tile_px < 16:
            raise ConfigError(f"{path}.border_tile_px: 0 (off) or a tile side of at least 16 frame px, "
                              f"got {self.border_tile_px}")


@dataclass(frozen=True, slots=True)
class YoloConfig:
    """YOLOv8-seg (perception.detector = "yolov8seg"; perception/yolo.py)."""

    # Manifest name of the YOLOv8-seg ONNX export (ultralytics contract, see perception/yolo.py).
    model: str = "yolov8s-seg"
    # COCO class names treated as dynamic ("person" first; order only matters for reports).
    classes: tuple[str, ...] = ("person",)
    # Minimum class score of a detection.
    score: float = 0.25
    # IoU above which same-class boxes are suppressed (class-aware NMS).
    iou: float = 0.45
    # Mask probability threshold of prototype x coefficient masks.
    mask_threshold: float = 0.5
    # At most this many detections per frame (after NMS, best first).
    max_det: int = 50

    def validate(self, path: str = "perception.detect.yolo") -> None:
        for key in ("score", "iou", "mask_threshold"):
            _check_fraction(path, key, getattr(self, key))
        if not self.classes:
            raise ConfigError(f"{path}.classes: give at least one COCO class name")


@dataclass(frozen=True, slots=True)
class DetectConfig:
    """What detects (perception.detector picks the model) and how a detection becomes a mask."""

    # Dilation of the dynamic mask (px) before keypoints are dropped. Generous on purpose (as in
    # the paper): a dynamic keypoint costs the tracker more than a static one lost.
    dilate_px: int = 10
    # On a detection frame, also keep the previous detection propagated to it (union): a person
    # the detector misses on one frame but caught on the previous detection stays masked. The
    # carried mask is the raw previous detection (not chained), so a false positive lasts one
    # period.
    memory: bool = True
    # A carried region joins only when at most this fraction of it lies in the new detection
    # (the person was missed, not found again a little shifted: that copy only widens the
    # mask beside the person). 1 = always join (the plain union).
    memory_max_overlap: float = 1.0
    # ... and of a carried region the new detection covers for more, the parts farther than
    # this (px) from it join when one is at least memory_max_overlap of the region: two
    # people close together are one carried region (their dilated masks touch), and the new
    # detection finding one of them dropped the other. A copy of a person found again, shifted
    # by less than this, leaves nothing beside them. 0 = whole regions only.
    memory_apart_px: int = 0
    # A carried region that the new detection does not find again is kept on, chained from
    # detection to detection, while it stands in front of its surroundings in depth (the
    # detector lost a person who is still there: cut by the image edge, bent, half hidden),
    # for this long at most (sensor time, s) since it was last detected. 0 = one period only.
    # Off in the CPU profile: on sequences it was not tuned on it masked a person longer as often
    # as it kept a static object the segmenter was sure of (`rgs-edge bench tracker`, static %).
    memory_max_s: float = 0.0
    # ... only the parts of a detection it scored at least this (the segmenter's mean person
    # probability over a blob, YOLO's confidence): its false positives on static objects score
    # lower, and stand out from a table or a shelf as much as a person does.
    memory_min_score: float = 0.7
    # Pictures are not people: a detected blob whose outline shows a depth step to what lies
    # behind it (more than flush_jump_m, scaled up with depth like the motion check) on less
    # than flush_min_fraction of its outline is flush with its surroundings (a poster on a
    # wall) and dropped before dilation. A person stands in front of the room on nearly all
    # of it, even standing still; the motion check still catches anything flush that moves.
    # 0 = off.
    flush_min_fraction: float = 0.0
    flush_jump_m: float = 0.1
    # Blobs touching the image edge are never dropped as flush: a person cut by the edge shows
    # a limb or a shoulder that the segmenter covers only in part, so its ring can lie on the
    # person's own body (level). Off: more masked pixels at the edge gave no lower ATE on the
    # generated edge sequences, and crowded frames need every static pixel.
    flush_keep_border: bool = False
    selfie: SelfieConfig = SelfieConfig()
    yolo: YoloConfig = YoloConfig()

    def validate(self, path: str = "perception.detect") -> None:
        _check_fraction(path, "memory_max_overlap", self.memory_max_overlap)
        if self.memory_apart_px < 0:
            raise ConfigError(f"{path}.memory_apart_px: must be >= 0, got {self.memory_apart_px}")
        if self.memory_max_s < 0:
            raise ConfigError(f"{path}.memory_max_s: must be >= 0, got {self.memory_max_s}")
        _check_fraction(path, "memory_min_score", self.memory_min_score)
        _check_fraction(path, "flush_min_fraction", self.flush_min_fraction)
        if self.flush_jump_m <= 0:
            raise ConfigError(f"{path}.flush_jump_m: must be > 0, got {self.flush_jump_m}")
        if self.dilate_px < 0:
            raise ConfigError(f"{path}.dilate_px: must be >= 0, got {self.dilate_px}")


@dataclass(frozen=True, slots=True)
class ScheduleConfig:
    """When the detector runs (perception.cadence picks the rule; perception/cadence.py)."""

    # "every_n" cadence: detect every `every_n` frames; frames between get the propagated mask.
    every_n: int = 5
    # "keyframe" cadence: also detect when the newest detection is older than this many frames.
    max_mask_age_frames: int = 15
    # Run the detector on its own worker thread: the perception stage never blocks on it and
    # uses the newest finished detection, propagated (live runs). False = detect inline
    # (offline runs: reproducible, every due frame gets its detection).
    detect_async: bool = False
    # Offline reproducibility: the mask of frame i uses the tracked poses of frames <= i - lag
    # exactly, waiting for the tracker to report them (at most pose_wait_s per frame); without
    # it propagation uses whatever poses happen to have arrived, and masks (and the ATE) vary
    # from run to run with thread timing. 0 = newest available. The pipeline sets 0 in
    # real-time mode (dropped frames are never reported). lag 2 keeps the perception stage two
    # frames ahead of the tracker.
    pose_lag_frames: int = 2
    # The wait must outlast the longest the tracker can be held up offline, which is by the
    # mapper's keyframe queue (a CPU keyframe may take its whole mapper.budget time cap), or
    # masks fall back to older poses. A tracker that stops ends every wait at once
    # (PoseFeedback.tracker_stopped), so a long bound never delays a stop; a timeout is counted
    # (pose_wait_timeouts).
    pose_wait_s: float = 120.0

    def validate(self, path: str = "perception.schedule") -> None:
        if self.every_n < 1:
            raise ConfigError(f"{path}.every_n: must be >= 1, got {self.every_n}")
        if self.pose_lag_frames < 0 or self.pose_wait_s <= 0:
            raise ConfigError(f"{path}: pose_lag_frames must be >= 0 and pose_wait_s > 0")


@dataclass(frozen=True, slots=True)
class PropagateConfig:
    """Carrying the last detected mask to the frames between detections (perception/propagation.py)."""

    # Propagate with tracked motion and depth; False = the last mask as it was detected.
    enabled: bool = True
    # Add the mask's own image motion (dense optical flow inside the mask's box) to propagation.
    flow: bool = False
    # Mask regions cut by the image edge are taken to continue this far (px) beyond it when
    # propagated, so the part of a person that walks or pans into view between detections is
    # masked too (people entering the view are the largest misses between detections). 0 = off.
    border_px: int = 32
    # Propagate on a grid of s x s pixel cells (perception/coarse.py): the mask's own motion is
    # then one median flow shift per region, measured on the grid inside the mask's box, and the
    # motion check's regions are carried the same way. The result comes back to full resolution
    # never smaller than the moved mask (a cell is dynamic when any of its pixels is), within
    # s-1 px of the full-resolution warp at the edges. 1 = full resolution, dense flow.
    scale: int = 1
    # With flow on the grid (scale > 1), where a region goes: "union" = where the camera's motion
    # takes it (the depth warp) and where its own shift takes it, both covered; "shift" = where
    # its own shift takes it (the flow is measured in the image, so the shift holds the camera's
    # motion too; the depth warp is only for regions the flow could not measure). The union of
    # the two also covers the ground between them: a walking person's step of floor.
    flow_mode: Literal["union", "shift"] = "union"
    # Extra dilation (px) per frame of mask age, covering the object's own unmodelled motion.
    grow_px_per_frame: float = 1.0

    def validate(self, path: str = "perception.propagate") -> None:
        if self.border_px < 0:
            raise ConfigError(f"{path}.border_px: must be >= 0, got {self.border_px}")


@dataclass(frozen=True, slots=True)
class MotionConfig:
    """Geometric motion check (perception/motion.py, motion_flow.py); used when perception.combine
    is not "class"."""

    # Depth residual (m) against the reprojected previous frame that marks a pixel as moving,
    # scaled up with depth (residual threshold = residual_m * max(1, z / 1 m)).
    residual_m: float = 0.06
    # Connected moving regions smaller than this (px) are noise.
    min_region_px: int = 400
    # A class region counts as moving when at least this fraction of its valid pixels move.
    region_fraction: float = 0.15
    # Work at this downscale factor (1 = full resolution) to keep the check cheap on CPU.
    downscale: int = 2
    # The reference frame of the check is at least this many tracked frames older (more baseline).
    ref_gap: int = 3
    # Recompute the motion check every this many tracked frames; in between its regions are
    # propagated like the detector's masks (the check costs about a detection on a CPU).
    every: int = 2
    # Grow moving regions to the smooth depth surfaces (faces) in which at least this fraction
    # of pixels moved: the depth test only sees the part of a slowly pushed box that moved onto
    # new ground, its face carries the rest. 0 = off.
    surface_fraction: float = 0.03
    # Optical-flow test (perception/motion_flow.py): a pixel also moves when its dense flow to
    # the reference frame departs from the flow the tracked pose and depth predict by more than
    # this (px at full resolution; the check divides it by downscale). Catches an object
    # sliding sideways, whose depth residual is ~0 but for its leading edge. 0 = depth test only.
    flow_px: float = 2.0
    # Flow is trusted only where the grey image (0..1) has texture: structure tensor's smaller
    # eigenvalue (5x5 window) at least this; flat areas get no flow verdict (surface growth
    # carries a flagged face over them).
    flow_min_eig: float = 1e-3
    # Forward-backward check of the flow (px at full resolution): a pixel whose flow to the
    # reference and back misses its start by more than this gets no flow verdict. DIS locks
    # onto wrong matches on fine repetitive texture (gravel floor) and has no true match in
    # disocclusions; both fail the round trip. 0 = off (one flow per check instead of two).
    flow_fb_px: float = 0.0
    # ... and the tolerance grows by this fraction of the pixel's own motion (its observed minus
    # camera-predicted flow, px): DIS brings a patch of a moving object back less exactly than
    # one of the static scene (the object's motion is not the flow DIS starts from), and at a
    # fixed 0.5 px a third of a pushed box's textured face failed the round trip; a wrong match
    # on fine texture misses by a texture period, far more. 0 = a fixed tolerance.
    flow_fb_rel: float = 0.0
    # DIS optical-flow preset of the flow test: "medium" or "fast" (its finest level half as
    # fine, its patches farther apart: a quarter of the CPU per flow at the check's resolution,
    # and on generated sequences the check found less and flagged more static scene with it).
    flow_preset: Literal["fast", "medium"] = "medium"
    # ... and of it, otherwise than the preset: the distance between patch centres (px at each
    # pyramid level; 0 = the preset's, medium 3 and fast 4) and the variational refinement
    # iterations per level (-1 = the preset's, 5). The patches' search and the refinement are
    # most of the check's cost (two flows per check with the forward-backward test).
    flow_patch_stride: int = 0
    flow_refine_iterations: int = -1
    # The flow starts from the flow the tracked pose predicts for a static world, not from
    # zero: from zero DIS takes a periodic texture's (a brick wall's) match one period off
    # once the camera moves over half a period between the check's frames, consistently both
    # ways, and the wall "moves" (perception/motion_flow.py).
    flow_from_prediction: bool = True
    # surface_fraction for regions found by the flow test: their seeds cover a moving face
    # broadly, and a lower value lets stray seeds beside the object take the floor along.
    flow_surface_fraction: float = 0.1
    # Motion regions adding more than this fraction of the image beyond the class mask are taken
    # for a pose error (the static world "moving") and not used for that frame (counted as
    # motion_rejected): masking them would starve the tracker and make the next pose worse.
    # A pushed box or a carried bag covers far less. 1 = never reject.
    max_fraction: float = 0.3
    # ... or more than this fraction of what the class mask leaves: with people filling most of
    # the view, a small pose error flags most of the little static scene left, under
    # max_fraction of the image but all the tracker has. 1 = never reject.
    max_free_fraction: float = 1.0
    # Margin (px) added around the motion regions, as detect.dilate_px around the class mask's:
    # their surfaces stop short of an object's outline (the segmentation's edge band) and the
    # regions come from the newest tracked frame, behind the object's motion. 0 = none (the
    # CPU profile's: with it dynamic-pixel recall rose, the tracker's ATE did not).
    dilate_px: int = 0
    # ... the same margin, only around the motion regions the class mask covers for at most
    # classless_max_overlap of their area: what moves without a class (a pushed box, a cart)
    # has no class mask and its dilation around it, while a person's motion regions lie
    # inside theirs, where a margin adds only static scene beside the person. 0 = none (the
    # CPU profile's: on a 15 Hz camera the check's false regions on the static scene got the
    # margin too, and the tracker's ATE there doubled; `rgs-edge bench tracker` compares).
    classless_dilate_px: int = 0
    classless_max_overlap: float = 0.5
    # Regions carried from the check's frame to later ones move with their own flow
    # (perception.propagate.flow_mode), not only with the camera: the check runs on the newest
    # tracked frame, schedule.pose_lag_frames and more behind. Needs perception.propagate.flow.
    # Off in the CPU profile, as dilate_px.
    propagate_flow: bool = False
    # Carried by the camera alone, a region stays where its object was at the check's frame:
    # behind a walking person it then masks the background the person has just uncovered (a
    # band as wide as the person's walk over the checks' lag, wide with a 15 Hz camera). A
    # carried cell is dropped where the frame it is carried to sees only surfaces more than
    # this (m, x max(1, z / 1 m)) behind the object's carried depth: the object moved on and
    # what it hid is in view. Larger than a receding object moves over the lag. 0 = off.
    # Needs perception.propagate.scale > 1 (the test runs on that grid).
    left_behind_m: float = 0.0

    def validate(self, path: str = "perception.motion") -> None:
        for key in ("region_fraction", "surface_fraction", "flow_surface_fraction", "max_fraction",
                    "max_free_fraction", "classless_max_overlap"):
            _check_fraction(path, key, getattr(self, key))
        if self.dilate_px < 0 or self.classless_dilate_px < 0:
            raise ConfigError(f"{path}: dilate_px and classless_dilate_px must be >= 0, got "
                              f"{self.dilate_px} and {self.classless_dilate_px}")
        for key in ("every", "ref_gap", "downscale"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{path}.{key}: must be >= 1, got {getattr(self, key)}")
        if self.flow_px < 0 or self.flow_min_eig < 0 or self.flow_fb_px < 0:
            raise ConfigError(f"{path}: flow_px, flow_min_eig and flow_fb_px must be >= 0")
        if self.flow_fb_rel > 0 and self.flow_fb_px <= 0:
            raise ConfigError(f"{path}.flow_fb_rel: {self.flow_fb_rel} widens the forward-backward "
                              f"check's tolerance, which is off (flow_fb_px 0): set {path}.flow_fb_px > 0 "
                              f"or flow_fb_rel 0")


@dataclass(frozen=True, slots=True)
class StillConfig:
    """Class blobs that never move are spared (perception/still_blobs.py): the segmenter's
    false positives on static objects (a table top, a coat over a chair)."""

    enabled: bool = False
    # A blob followed for at least min_s (sensor time) that never moved is taken out of the class
    # mask. Moved: off_detections detections found less than min_overlap of the voxels (voxel_m)
    # it filled when first seen still filled by it (or next to its voxels), and less than
    # min_overlap of the new blob's voxels in the first ones (or next to them): the segmenter's
    # blob on a static object flickers over its parts and is off now and then. A walking person
    # leaves the first voxels for good within a second; one who walked and then stands still
    # stays masked (their track moved).
    min_s: float = 2.0
    voxel_m: float = 0.1
    min_overlap: float = 0.5
    off_detections: int = 3
    # A blob with this share of its pixels in the newest motion check's regions has moved (a box
    # pushed slowly keeps to most of its first voxels for a while).
    motion_share: float = 0.05
    # Fewer voxels than this say nothing about a move (a sliver of a blob flickers by its own
    # size): the first place of a track gathers voxels until it has them, and smaller blobs
    # decide nothing.
    min_voxels: int = 8
    # A blob continues the track whose last place is nearest, within assoc_m (a walking person
    # moves ~0.1 m between two detections); tracks unseen for forget_s are dropped.
    assoc_m: float = 0.5
    forget_s: float = 2.0
    # Where a blob stands: the nearer half of its back-projected depth on every step-th pixel.
    step: int = 4
    # Only blobs the detector is unsure of are spared: their best detection's score (the
    # segmenter's mean person probability over the blob, YOLO's confidence) at most max_score.
    # The segmenter is far less sure of its false positives than of people (partial people at
    # the image edge score lower, and they walk); a person standing still is seen as well as one
    # walking, and stays masked. 1 = any blob.
    max_score: float = 0.7

    def validate(self, path: str = "perception.still") -> None:
        if self.assoc_m < self.voxel_m:
            raise ConfigError(f"{path}.assoc_m ({self.assoc_m}) below voxel_m ({self.voxel_m}): a blob "
                              f"would lose its track before it could count as moved")


@dataclass(frozen=True, slots=True)
class TrimConfig:
    """Class masks (detected and propagated) without the background past their outline
    (perception/masks.py trim_behind): the segmenter's soft edge, the dilation and the
    propagation grid all spill over it, and it is static."""

    # A pixel of a mask's outer band farther than this (m, scaled up with depth: x max(1, z / 1 m))
    # behind the nearest masked depth beside it is background. More than a body's own relief
    # seen at the outline, less than the gap to a wall behind a person. 0 = off.
    behind_m: float = 0.15
    # Width (px) of the outer band (the dilation plus the segmenter's spill) and the search
    # radius of the nearest masked depth.
    band_px: int = 20
    # Pixels within this of what stays are kept: keypoints on an outline straddle it.
    inner_px: int = 3
    # Works on every step-th pixel: a band 20 px wide and the depths beside it need no finer
    # grid (step 4 masked no more static pixels than step 2, at a quarter of the cost).
    step: int = 4


@dataclass(frozen=True, slots=True)
class ResidualConfig:
    """Regions from the tracker's reprojection outliers (perception/residual_regions.py): matched
    keypoints that the pose rejects and that cluster, moving alike, sit on something moving on
    its own."""

    # Add the outlier regions of the newest tracked frames to every mask.
    enabled: bool = False
    # A cluster: outliers with at least min_points within radius_px of each other (the point
    # itself counted); the region is discs of radius_px around them (px at full resolution).
    radius_px: int = 24
    min_points: int = 4
    # Cluster members move together: their residuals (observed - reprojected px) differ by at
    # most this, or 30 % of the residual's length when that is more.
    residual_tol_px: float = 3.0
    # Regions of this many newest tracked frames (each carried to the frame with its pose and
    # depth) join the mask: an object stays masked while it keeps producing outliers.
    frames: int = 3

    def validate(self, path: str = "perception.residual") -> None:
        if self.radius_px < 1 or self.min_points < 2 or self.frames < 1:
            raise ConfigError(f"{path}: radius_px must be >= 1, min_points >= 2 and frames >= 1, got "
                              f"{self.radius_px}, {self.min_points}, {self.frames}")


# Keys of the flat layout -> their key in the sections (relative to `perception.`): the loader
# rejects a flat key with a ConfigError naming its new key (README has the table).
MOVED_KEYS: dict[str, str] = {
    "dilate_px": "detect.dilate_px",
    "detect_memory": "detect.memory",
    **{f"selfie_{k}": f"detect.selfie.{k}" for k in ("model", "resize", "threshold", "min_area_px")},
    **{f"yolo_{k}": f"detect.yolo.{k}" for k in ("model", "classes", "score", "iou", "mask_threshold",
                                                  "max_det")},
    "every_n": "schedule.every_n",
    "max_mask_age_frames": "schedule.max_mask_age_frames",
    "detect_async": "schedule.detect_async",
    "pose_lag_frames": "schedule.pose_lag_frames",
    "pose_wait_s": "schedule.pose_wait_s",
    "propagate": "propagate.enabled",  # a scalar `propagate:` only; the section keeps the name
    "propagate_flow": "propagate.flow",
    "propagate_border_px": "propagate.border_px",
    "propagate_grow_px_per_frame": "propagate.grow_px_per_frame",
    **{f"motion_{k}": f"motion.{k}" for k in ("residual_m", "min_region_px", "region_fraction", "downscale",
                                              "ref_gap", "every", "surface_fraction", "flow_px",
                                              "flow_min_eig", "flow_surface_fraction", "max_fraction")},
}


@dataclass(frozen=True, slots=True)
class PerceptionConfig:
    """Dynamic masks: which detector, at which cadence, propagated how, joined with which motion
    check. The two selectors `detector` and `cadence` stay scalar keys; their parameters live in
    the sections."""

    # "none" = no dynamic removal (unless combine="motion": the motion check alone);
    # "external" = --masks DIR only; "selfie" = MediaPipe person segmenter (CPU default,
    # committed in models/; detect.selfie); "yolov8seg" = YOLOv8-seg (any COCO class; detect.yolo).
    detector: Literal["none", "external", "selfie", "yolov8seg"] = "none"
    # "keyframe" = detect when the tracker asked for a keyframe on the previous frame (or the
    # mask is schedule.max_mask_age_frames old); "every_n" = detect every schedule.every_n frames.
    cadence: Literal["keyframe", "every_n"] = "every_n"
    # How class masks and geometric motion combine: "class" (the paper: detector only),
    # "motion" (geometric only), "class_and_motion" (class regions that also move: spares a
    # person standing still), "class_or_motion" (either: also catches a pushed box or a door).
    combine: Literal["class", "motion", "class_and_motion", "class_or_motion"] = "class"
    # Folder with manifest.yaml and the model files; "" = the repository's models/ folder.
    models_dir: str = ""
    session: SessionConfig = SessionConfig()
    # Bad model output / model errors: "stop" = raise ModelError and stop the run; "fallback" =
    # log once, then carry on with the propagated mask (or an empty mask when none exists) and
    # count the frames affected.
    on_model_error: Literal["stop", "fallback"] = "stop"
    detect: DetectConfig = DetectConfig()
    schedule: ScheduleConfig = ScheduleConfig()
    propagate: PropagateConfig = PropagateConfig()
    motion: MotionConfig = MotionConfig()
    residual: ResidualConfig = ResidualConfig()
    trim: TrimConfig = TrimConfig()
    still: StillConfig = StillConfig()

    MOVED_KEYS: ClassVar[dict[str, str]] = MOVED_KEYS

    def validate(self, path: str = "perception") -> None:
        if self.motion.propagate_flow and not (self.propagate.flow and self.propagate.scale > 1):
            raise ConfigError(f"{path}.motion.propagate_flow: needs {path}.propagate.flow true and "
                              f"{path}.propagate.scale > 1 (the regions' flow is measured on that grid)")
        if self.motion.left_behind_m > 0 and self.propagate.scale <= 1:
            raise ConfigError(f"{path}.motion.left_behind_m: needs {path}.propagate.scale > 1 (the carried "
                              f"regions are tested on that grid)")


def _check_fraction(path: str, key: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"{path}.{key}: must be within 0..1, got {value}")


@dataclass(frozen=True, slots=True)
class RestorationConfig:
    enabled: bool = False
    # "temporal_telea" = background from earlier keyframes reprojected with depth and pose, then
    # cv2.inpaint Telea for what no earlier view saw (CPU default); "temporal_lama" = the same
    # with LaMa for the rest; "telea" = classical only; "lama" = LaMa ONNX (big-lama export
    # contract) on a crop around the mask.
    method: Literal["temporal_telea", "temporal_lama", "telea", "lama"] = "temporal_telea"
    # Which image the tracker sees: "masked" (original frame, keypoints in the dynamic mask
    # dropped) or "restored" (the dynamic region first filled with the background the newest
    # restored keyframes saw there, reprojected to the frame's predicted pose; keypoints on the
    # filled background kept, the unfilled rest still masked; perception/tracker_input.py).
    # "restored" needs restoration.enabled.
    tracker_input: Literal["masked", "restored"] = "masked"
    # Restored keyframes (newest) used as fill sources for the "restored" tracker input.
    tracker_fill_keyframes: int = 2
    # Manifest name of the LaMa export; "fp16" tries an FP16 run first and falls back to FP32
    # (logged once) when the output is non-finite or out of range (LaMa's FFT layers overflow).
    lama_model: str = "big-lama"
    lama_precision: Literal["fp32", "fp16"] = "fp32"
    # Margin (px) around the mask's bounding box in the crop sent to LaMa.
    crop_margin_px: int = 48
    # Earlier keyframes kept as sources for the temporal fill.
    temporal_keyframes: int = 6
    # Reprojected source pixels whose depth disagrees with the target's static depth by more
    # than this (m) are occluded and not used.
    temporal_depth_tol_m: float = 0.05
    # cv2.inpaint radius (px).
    telea_radius_px: int = 5
    # Telea works on the hole's box at 1/telea_downscale resolution (its cost grows with the
    # hole's area; 2 keeps a person-sized hole affordable on one CPU core). 1 = full res.
    telea_downscale: int = 2

    def validate(self, path: str = "restoration") -> None:
        if self.temporal_keyframes < 0:
            raise ConfigError(f"{path}.temporal_keyframes: must be >= 0, got {self.temporal_keyframes}")
        if self.tracker_fill_keyframes < 1:
            raise ConfigError(f"{path}.tracker_fill_keyframes: must be >= 1, got {self.tracker_fill_keyframes}")
        if self.telea_downscale < 1:
            raise ConfigError(f"{path}.telea_downscale: must be >= 1, got {self.telea_downscale}")
        if self.crop_margin_px < 0:
            raise ConfigError(f"{path}.crop_margin_px: must be >= 0, got {self.crop_margin_px}")
