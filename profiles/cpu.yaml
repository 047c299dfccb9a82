# CPU profile: this machine, CI, and the fallback on any device without CUDA.
# Everything not set here is the documented default of rgs_edge/<stage>/config.py.
runtime:
  mode: offline             # recorded sequences: every frame processed, rings block
  # One thread per stage and no library pools on top (runtime/config.py ThreadsConfig): on two
  # cores a pool per stage oversubscribes them, and idle OpenBLAS workers spin.
  threads:
    opencv: 1
    blas: 1
    # The tracker first when its frame is ready (its latency is the pose's); decoding ahead,
    # mask writing and perception yield to it (runtime/config.py StageNiceConfig).
    nice:
      source: 10
      writer: 15
      perception: 6
    # ... and, offline, the tracker under SCHED_RR: nice values only weight the cores' shares,
    # and with three busy stages on two cores the tracker still waited for a core between its
    # own steps (`rgs-edge bench pipeline` prints its p50 against its p50 alone). Not on paced
    # input, where perception's deadlines come first (runtime/config.py StageRealtimeConfig).
    # Refused without CAP_SYS_NICE or RLIMIT_RTPRIO: logged, normal scheduling.
    realtime:
      tracker: 1
      modes: [offline]
perception:
  detector: selfie          # MediaPipe selfie segmentation (ONNX, committed in models/), CPU
  # General model letterboxed, threshold 0.2 (perception/config.py defaults), 8 px dilation and
  # its blobs grown to the body surfaces they cover (below), and the background seen past an
  # outline trimmed from every mask (config.py defaults).
  # The segmenter is cheap on a CPU, so it runs every 2nd frame, more often than YOLOv8 on the
  # Orin: at every 5th the masks fall behind people walking close to the camera
  # (`rgs-edge bench perception` prints recall per cadence).
  schedule:
    every_n: 2
  # The previous detection, carried, joins a new one only where the new one missed a person
  # altogether: its copy of a person found again lies beside the person, and with people close
  # to a fast camera the union masked most of the static view and starved the tracker.
  detect:
    memory_max_overlap: 0.3
    # ... or, of a carried region it found in part, what lies over 24 px from it: two people
    # close together are one carried region, and finding one of them dropped the other (at
    # 16 px a fast camera's person, shifted farther over a period, also left bands beside them).
    memory_apart_px: 24
    # The segmenter also fires on posters and other pictures of people: a part of its mask
    # flush with its surroundings (no depth step along its outline) is a picture, not a body.
    flush_min_fraction: 0.15
    # Its outline (256 px across) falls short of a person's edge and cuts off limbs and a second
    # person half behind the first: each blob grows to the smooth depth surfaces it covers for
    # at least half (perception/surfaces.py), and the margin left around it is narrower than
    # the default 10 px (`rgs-edge bench tracker` prints recall and static pixels masked).
    dilate_px: 8
    selfie:
      snap_fraction: 0.5
  session:
    cpu_threads: 1          # ONNX Runtime intra-op threads: the model runs on the perception thread
  # Masks move with their own flow as well as the camera, and a person cut by the image edge
  # goes on past it (walking into view between detections).
  # Propagation on 4x4 pixel cells, the masks' own motion one shift per region measured there,
  # and the motion check on every 3rd pixel: the masks are dilated by 10 px anyway, and every
  # full-resolution step costs 9-16 times as much (every 4th pixel missed more of what moves).
  propagate:
    flow: true
    border_px: 32
    scale: 4
    # A region goes where its own flow shift takes it (measured in the image, the shift holds the
    # camera's motion too): the union with the depth warp also masked the floor a walking person
    # had just left.
    flow_mode: shift
  # The selfie model knows people, not what they carry (a helmet, a bag, a pushed box) and
  # misses people cut by the image edge: the motion check adds what moves, by depth and by
  # optical flow. The flow's forward-backward check keeps DIS's wrong matches on fine texture
  # (gravel floor beside people) and in disocclusions out of the flow test.
  combine: class_or_motion
  motion:
    flow_px: 2.0
    flow_fb_px: 0.5
    # ... its tolerance grown by 3 % of the pixel's own motion: a pushed box's face comes back
    # less exactly than the static scene and failed the fixed round trip in part.
    flow_fb_rel: 0.03
    downscale: 3
    # People filling most of the view leave little static scene, and a small pose error flags
    # all of it: motion regions over half of what the class mask leaves are a pose error.
    max_free_fraction: 0.5
    # The check's regions, carried by the camera from a frame 2-3 frames back, give up the
    # background a walking person has uncovered since (nothing nearer than 0.3 m x max(1, z)
    # behind the carried region).
    left_behind_m: 0.3
  # ... and what neither sees (a close torso without a head, in a plaid shirt that defeats
  # the flow's round trip) the tracker does: matches its pose rejects, clustered and moving
  # alike, mask their region for the next frames (perception/residual_regions.py).
  residual:
    enabled: true
  # The segmenter's blobs on static things (a box on the table, a coat) that it scores low and
  # that never move are taken out of the class mask after a second (perception/still_blobs.py);
  # a person it scores high stays masked however long they stand.
  still:
    enabled: true
    min_s: 1.0
  # `rgs-edge bench tracker` prints the ATE and dynamic-pixel recall of these masks beside
  # ground-truth masks and no removal.
tracker:
  pose:
    motion_prior_m: 0.02    # the constant-velocity prediction as a weak prior (pose_opt.MotionPrior)
    motion_prior_deg: 1.0
  local_ba:
    # Offline on the CPU: local BA inline in the tracker thread, so a run is reproducible (same
    # sequence, same trajectory) and the ablation rows compare like with like. Only keyframe
    # frames take longer (they pay for the BA). Real-time profiles keep the BA thread.
    mode: inline
restoration:
  enabled: true             # restored keyframes feed the mapper (dynamic pixels filled, low weight)
mapper:
  enabled: true             # the cpu rasterizer backend (mapper.backend auto), kernel threads 1
  resolution_scale: 0.5     # 640x480 -> 320x240
  seed_points:
    # Depth-grid spacing in mapping pixels: 4 at 320x240 seeds as densely per degree of view as
    # the default 2 does at 160x120, so a keyframe does not take most of the Gaussian cap.
    stride: 4
    cell_colour: true
  budget:
    # Time-based on the mapper thread's CPU time: each keyframe gets the same work however
    # loaded the shared CPU is (a wall-time budget gave a keyframe as many iterations as the
    # load allowed), and more iterations as steps get cheaper. iterations = min_iterations:
    # offline, a keyframe keeps its whole budget before the next queued one is taken (the
    # tracker waits for the capped keyframe queue); the iteration count only caps it.
    # Benchmarks of tracking or throughput alone add
    # `--set mapper.enabled=false restoration.enabled=false`.
    clock: thread
    time_s: 2.0
    # ... and at most 2.5 s of mapper CPU per second of input: a fast camera's keyframes come
    # more often, and at 2 s each the offline pipeline slowed down with the camera's speed.
    share_s_per_s: 2.5
    iterations: 200
    min_iterations: 200
    # After the last keyframe, a pass over all keyframes alike (before the final save).
    final_time_s: 5.0
    # An iteration's cost grows with the Gaussian count: the cap bounds it (`rgs-edge bench
    # mapper` prints the time per keyframe). At the cap a keyframe evicts the least opaque
    # Gaussians to seed the parts of the scene the map has not seen.
    max_gaussians: 30000
    evict_fraction: 0.1
    # The stored keyframes (re-trained at random beside the window) at most 64 MiB, ~75 at
    # 320x240: a long run's memory stays bounded (the count cap alone allows 400).
    max_keyframes_mb: 64
  # The tracker's keyframes come a few centimetres apart; the mapper (and restoration) take one
  # only when the camera has moved 10 cm or turned 8 degrees since the last one they took, or
  # 1.5 s passed: each costs the whole per-keyframe budget, and nearby views add little. With
  # the budget above this keeps the offline pipeline with mapping near the throughput of the
  # tracker's input (`rgs-edge bench pipeline` prints both).
  keyframes:
    min_translation_m: 0.1
    min_rotation_deg: 8.0
    max_interval_s: 1.5
