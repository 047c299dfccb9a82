# The cpu profile as it was at 45a46e8 (main just before the benchmarks moved), frozen for the
# golden-figure tests of tests/eval/bench: the figures recorded there must not move when the cpu
# profile is tuned. Not a profile to run.
runtime:
  mode: offline
  threads:
    opencv: 1
    blas: 1
perception:
  detector: selfie
  detect:
    selfie:
      # the clean-up at full resolution, as the golden commits ran it
      post_step: 1
  schedule:
    every_n: 2
  session:
    cpu_threads: 1
  propagate:
    flow: true
    border_px: 32
    scale: 4
  combine: class_or_motion
  motion:
    flow_px: 0.0
    downscale: 4
    # the flow test (on in some rows) started from zero flow, as the golden commits ran it
    flow_from_prediction: false
  # masks untrimmed, as the golden commits made them
  trim:
    behind_m: 0.0
tracker:
  local_ba:
    mode: inline
    # every LM step, as the BA of the golden commits ran (no early stop): the figures pin the
    # solver's arithmetic; the early stop's effect on ATE is bench tracker's / pipeline's to show
    converged_rel: 0.0
restoration:
  enabled: false
mapper:
  enabled: false
  budget:
    iterations: 40
    min_iterations: 40
    time_s: 30.0
    max_gaussians: 30000
