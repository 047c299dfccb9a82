"""`rgs-edge bench mapper`: the mapper on generated sequences it has never seen.

bench_mapper (the benchmark): the step time of the torch and cpu rasterizers on the same map
and views (mapper_steps); the static sequence mapped twice under the profile's budgets, with
ground-truth poses and keyframes every 3rd frame (map_with_gt_poses: the mapper's own figures)
and by the real pipeline with the tracker's keyframes and poses (map_with_tracker): held-out
PSNR, per-keyframe mapping time, Gaussian count and peak RSS side by side; then the 'no ghosts'
comparison (map_dynamic, ground-truth poses): the people sequence with removal on and off.

map_with_gt_poses: poses are the ground truth from the sequence's groundtruth.txt (nearest
timestamp), so the figures are the mapper's own, independent of tracking error; OUT/trajectory.txt
is written from them so render_run/eval_render read the run like any other. Keyframes: every
`keyframe_every`-th frame, never a held-out one (frame_id % 5 == 0).
map_with_tracker: the real pipeline (run_pipeline's parts: perception, tracker, restoration,
mapper threads) with the tracker's keyframes and poses, then eval_render of that run. Held-out
frames are every 5th frame that is not a keyframe, as GS-SLAM evaluations do (MonoGS renders
every 5th frame and skips the keyframes): no evaluated frame is ever trained on. The mapper
keeps every keyframe the tracker makes by default, because the tracker's max-interval rule
spaces keyframes 20 frames apart, so once one falls on a multiple of 5 the next ones do too:
skipping them (mapper.holdout_every=5, the strict variant, also supported) dropped 40-100 % of
the keyframes in our runs and left whole stretches of the sequence unmapped.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import resource
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psutil

from rgs_edge.config.loader import apply_overrides
from rgs_edge.core.types import Keyframe, Mask, Pose
from rgs_edge.errors import ConfigError, EndOfStream, SourceError
from rgs_edge.eval.render import HOLDOUT_EVERY, MATCH_TOL_S, eval_render, format_eval
from rgs_edge.eval.sequences import Generated, bench_sequence
from rgs_edge.io.masks import read_mask_png
from rgs_edge.io.trajectory import TumTrajectoryWriter
from rgs_edge.mapping.mapper import GaussianMapper
from rgs_edge.sources.factory import open_source
from rgs_edge.io.atomic import atomic_write_json

log = logging.getLogger(__name__)

BENCH_SEED = 2000  # no test generates with this seed: the mapper has never seen these scenes
DEFAULT = Generated("people", frames=150, seed=BENCH_SEED)


@dataclass
class MapperBenchResult:
    sequence: str
    out_dir: str
    removal: bool
    frames: int
    keyframes: int
    resolution: str
    kf_time_p50_s: float
    kf_time_p95_s: float
    kf_time_max_s: float
    budget_time_s: float
    budget_iterations: int
    kf_iterations_p50: float
    n_gaussians: int
    n_gaussians_max: int
    max_gaussians: int
    peak_rss_mb: float
    rss_start_mb: float
    rss_end_mb: float
    mapper_memory_mb: float
    wall_s: float
    rss_quartiles_mb: list
    eval: dict
    poses: str = "ground truth"
    kf_seeded_keypoints: int = 0
    keyframes_held_out: int = 0
    kf_time_capped: int = 0  # keyframes whose time cap ended refinement before budget.iterations

    @property
    def text(self) -> str:
        e = self.eval
        return "\n".join([
            f"mapper bench {self.sequence} ({self.poses} poses, removal {'on' if self.removal else 'off'})"
            f" -> {self.out_dir}",
            f"  {self.frames} frames, {self.keyframes} keyframes trained at {self.resolution}"
            f" ({self.keyframes_held_out} held-out keyframes not trained on), wall {self.wall_s:.1f} s,"
            f" {self.kf_seeded_keypoints} Gaussians seeded at tracked keypoints",
            f"  mapping time per keyframe: p50 {self.kf_time_p50_s:.2f} s  p95 {self.kf_time_p95_s:.2f} s  "
            f"max {self.kf_time_max_s:.2f} s  (budget {self.budget_time_s:.2f} s, "
            f"{self.budget_iterations} it; median {self.kf_iterations_p50:.0f} it, "
            f"{self.kf_time_capped} keyframes cut short by the time cap)",
            f"  Gaussians: {self.n_gaussians} at the end, max {self.n_gaussians_max} (cap {self.max_gaussians})",
            f"  RSS: start {self.rss_start_mb:.0f} MiB, end {self.rss_end_mb:.0f} MiB, peak {self.peak_rss_mb:.0f} MiB;"
            f" mapper estimate {self.mapper_memory_mb:.0f} MiB",
        ] + (["  RSS after 25/50/75/100 % of the keyframes: "
               + " / ".join(f"{x:.0f}" for x in self.rss_quartiles_mb) + " MiB"] if self.rss_quartiles_mb else [])
          + [format_eval(e)])


def _gt_lookup(source):
    gt = source.groundtruth()
    if gt is None:
        raise SourceError(f"{source.sequence_dir}: no groundtruth.txt; the mapper bench maps with "
                          f"ground-truth poses")
    ts, poses = gt
    order = np.argsort(ts)
    ts = ts[order]
    poses = [poses[i] for i in order]

    def find(t: float) -> Pose | None:
        i = int(np.clip(np.searchsorted(ts, t), 1, len(ts) - 1))
        j = i if abs(ts[i] - t) < abs(ts[i - 1] - t) else i - 1
        return poses[j] if abs(ts[j] - t) <= max(MATCH_TOL_S, 0.02) else None

    return find


def _mask(masks_dir: Path | None, frame, removal: bool) -> Mask:
    h, w = frame.rgb.shape[:2]
    if not removal or masks_dir is None:
        return Mask.empty(frame.frame_id, h, w)
    p = masks_dir / f"{frame.name}.png"
    if not p.is_file():
        return Mask.empty(frame.frame_id, h, w, "external")
    return Mask(frame.frame_id, read_mask_png(p), (), "external")


def map_with_gt_poses(sequence: str, out_dir: Path, cfg, *, max_frames: int | None = None,
                 keyframe_every: int = 3, removal: bool = True, masks_dir: Path | None = None) -> MapperBenchResult:
    """Map `sequence` (a source spec: synth:static, tum:DIR, ...) with ground-truth poses under
    cfg.mapper's budgets; write OUT/map.ply, OUT/trajectory.txt, OUT/renders-free eval
    (eval_render.json, contact_sheet.png) and OUT/bench_mapper.json. cfg: RunConfig
    (mapper.enabled is ignored). Returns the figures (`.text`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    proc = psutil.Process()
    rss0 = proc.memory_info().rss / 2**20
    peak = rss0
    t0 = time.perf_counter_ns()
    src = open_source(sequence, cfg)
    seq_dir = Path(getattr(src, "sequence_dir", "."))
    if masks_dir is None and (seq_dir / "masks_gt").is_dir():
        masks_dir = seq_dir / "masks_gt"
    if removal and masks_dir is None:
        log.warning("%s: no ground-truth masks; 'removal' has nothing to remove", sequence)
    find = _gt_lookup(src)
    mapper = GaussianMapper(cfg.mapper, out_dir=out)
    # Compile/load the rasterizer's kernels first (the cpu backend's numba JIT): paid inside the
    # first iteration, it counts against the keyframe budgets and cuts the next keyframes short.
    mapper.warmup()
    counts, rss_kf, n_frames, n_kf = [], [], 0, 0
    res = ""
    with TumTrajectoryWriter(out / "trajectory.txt") as traj:
        src.open()
        try:
            while max_frames is None or n_frames < max_frames:
                try:
                    f = src.read()
                except EndOfStream:
                    break
                if f is None:
                    continue
                n_frames += 1
                pose = find(f.t_sensor_s)
                if pose is None:
                    continue
                traj.write(f.t_sensor_s, pose)
                if f.frame_id % keyframe_every or f.frame_id % HOLDOUT_EVERY == 0:
                    continue
                kf = Keyframe(n_kf, f, pose, _mask(masks_dir, f, removal))
                mapper.insert_keyframe(kf)
                n_kf += 1
                # Zero-length slices: one iteration per call until the keyframe's budget is
                # spent (a longer slice would end with an idle wait for the next keyframe).
                while mapper.refine(0.0).iterations > 0:
                    pass
                counts.append(len(mapper.opt))
                rss_kf.append(proc.memory_info().rss / 2**20)
                peak = max(peak, rss_kf[-1])
                if mapper.intr is not None:
                    res = f"{mapper.intr.width}x{mapper.intr.height}"
        finally:
            src.close()
    mapper.finish()
    mapper.save(out / "map.ply")
    wall = (time.perf_counter_ns() - t0) / 1e9
    rss_end = proc.memory_info().rss / 2**20
    # ru_maxrss (KiB on Linux) also sees peaks between the samples above.
    peak = max(peak, rss_end, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    ev = eval_render(out, open_source(sequence, cfg), cfg, masks_dir=masks_dir, out_dir=out)
    return _result(mapper, cfg, out, sequence=sequence, removal=removal, frames=n_frames, keyframes=n_kf,
                   resolution=res, peak=peak, rss0=rss0, rss_end=rss_end, wall=wall, counts=counts,
                   rss_kf=rss_kf, ev=ev)


def _result(mapper: GaussianMapper, cfg, out: Path, *, sequence: str, removal: bool, frames: int,
            keyframes: int, resolution: str, peak: float, rss0: float, rss_end: float, wall: float,
            counts: list[int], rss_kf: list[float], ev: dict, poses: str = "ground truth") -> MapperBenchResult:
    """The figures of a finished mapping run; also written to OUT/bench_mapper.json."""
    kt = np.array(mapper.kf_time_s) if mapper.kf_time_s else np.zeros(1)
    result = MapperBenchResult(
        sequence=sequence, out_dir=str(out), removal=removal, frames=frames, keyframes=keyframes,
        resolution=resolution,
        kf_time_p50_s=float(np.percentile(kt, 50)), kf_time_p95_s=float(np.percentile(kt, 95)),
        kf_time_max_s=float(kt.max()), budget_time_s=cfg.mapper.budget.time_s,
        budget_iterations=cfg.mapper.budget.iterations,
        kf_iterations_p50=float(np.median(mapper.kf_iterations)) if mapper.kf_iterations else 0.0,
        n_gaussians=len(mapper.opt), n_gaussians_max=max(counts) if counts else 0,
        max_gaussians=cfg.mapper.budget.max_gaussians, peak_rss_mb=peak, rss_start_mb=rss0,
        rss_end_mb=rss_end, mapper_memory_mb=mapper.memory_estimate_mb(), wall_s=wall,
        rss_quartiles_mb=[rss_kf[max(0, int(round(q * len(rss_kf))) - 1)] for q in (0.25, 0.5, 0.75, 1.0)]
        if rss_kf else [], eval=ev, poses=poses, kf_seeded_keypoints=mapper.seeded_keypoints,
        keyframes_held_out=mapper.skipped_holdout,
        kf_time_capped=sum(1 for n in mapper.kf_iterations if n < cfg.mapper.budget.iterations))
    d = dataclasses.asdict(result)
    d["gaussians_per_keyframe"] = counts
    d["kf_time_s"] = mapper.kf_time_s
    d["kf_iterations"] = mapper.kf_iterations
    d["final_iterations"] = mapper.final_iterations
    d["evicted"] = mapper.evicted
    d["rss_per_keyframe_mb"] = rss_kf
    atomic_write_json(out / "bench_mapper.json", d, indent=2)
    return result


def map_with_tracker(sequence: str, out_dir: Path, cfg, *, max_frames: int | None = None,
                         masks_dir: Path | None = None) -> MapperBenchResult:
    """Run the whole pipeline on `sequence` (cfg: a RunConfig with mapper.enabled) into out_dir,
    then eval_render it at the run's own (tracker) trajectory; held-out = frame_id % 5 == 0 and
    not trained on (cfg.mapper.holdout_every=5 also keeps such keyframes out of training).
    masks_dir: ground-truth masks for the static-pixel metrics only (the pipeline uses its own
    detector). Returns the same figures as map_with_gt_poses; RSS figures are of the
    whole process (tracker, perception and mapper threads together)."""
    from rgs_edge.runtime.build import build_parts
    from rgs_edge.runtime.supervisor import run_parts

    if not cfg.mapper.enabled:
        raise ConfigError("map_with_tracker: mapper.enabled is false; set mapper.enabled=true")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    proc = psutil.Process()
    rss0 = proc.memory_info().rss / 2**20
    t0 = time.perf_counter_ns()
    parts = build_parts(cfg, sequence, None, out)
    mapper = parts.mapper
    summary = run_parts(cfg, parts, out, max_frames=max_frames, progress=False, overwrite=True)
    wall = (time.perf_counter_ns() - t0) / 1e9
    rss_end = proc.memory_info().rss / 2**20
    peak = max(rss_end, _report_peak_rss(out))
    res = f"{mapper.intr.width}x{mapper.intr.height}" if mapper.intr is not None else ""
    src = open_source(sequence, cfg)
    seq_dir = getattr(src, "sequence_dir", None)
    if masks_dir is None and seq_dir is not None and (Path(seq_dir) / "masks_gt").is_dir():
        masks_dir = Path(seq_dir) / "masks_gt"
    ev = eval_render(out, src, cfg, masks_dir=masks_dir, out_dir=out)
    return _result(mapper, cfg, out, sequence=sequence, removal=cfg.perception.detector != "none",
                   frames=summary.frames_processed, keyframes=len(mapper.trained), resolution=res,
                   peak=peak, rss0=rss0, rss_end=rss_end, wall=wall, counts=[len(mapper.opt)], rss_kf=[],
                   ev=ev, poses="tracker")


def _report_peak_rss(run_dir: Path) -> float:
    """Peak RSS (MiB) the run's profiler sampled (report.json), 0 when absent."""
    p = run_dir / "report.json"
    if not p.is_file():
        return 0.0
    rss = json.loads(p.read_text()).get("resources", {}).get("rss_mb", {})
    return float(rss.get("max") or 0.0)


def map_dynamic(static_seq: str, people_seq: str, out_dir: Path, cfg, *,
                         max_frames: int | None = None, keyframe_every: int = 3,
                         static_result: MapperBenchResult | None = None) -> tuple[str, list[MapperBenchResult]]:
    """The 'no ghosts' comparison: static sequence, people sequence with removal, and without.

    Returns (the background PSNR lines, the three results). Background PSNR = held-out PSNR over the
    static pixels of the people sequence's ground-truth masks, for the static sequence's map too:
    the generator renders both sequences from one scene and camera path, so the static map over
    those pixels is what the people map would score without ghosts (over the whole image, as
    also printed, the static figure mixes in the parts of the scene people hide, which may be
    easier or harder to map). static_result: the static run, if already done."""
    out = Path(out_dir)
    runs = [static_result or map_with_gt_poses(static_seq, out / "static", cfg, max_frames=max_frames,
                                          keyframe_every=keyframe_every),
            map_with_gt_poses(people_seq, out / "people_removal", cfg, max_frames=max_frames,
                         keyframe_every=keyframe_every, removal=True),
            map_with_gt_poses(people_seq, out / "people_no_removal", cfg, max_frames=max_frames,
                         keyframe_every=keyframe_every, removal=False)]
    people_masks = Path(getattr(open_source(people_seq, cfg), "sequence_dir", ".")) / "masks_gt"
    static_bg = None
    if people_masks.is_dir():
        static_bg = eval_render(Path(runs[0].out_dir), open_source(static_seq, cfg), cfg, masks_dir=people_masks,
                                out_dir=out / "static_on_people_masks")["heldout"]["psnr_static_db"]

    def bg(r: MapperBenchResult) -> float | None:
        h = r.eval["heldout"]
        return h["psnr_static_db"] if h["psnr_static_db"] is not None else h["psnr_db"]

    def db(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.2f} dB"

    on, off = bg(runs[1]), bg(runs[2])
    gap = None if static_bg is None or on is None else static_bg - on
    lines = ["held-out background PSNR (static pixels of the people sequence's ground-truth masks):",
             f"  {'static sequence':28s} {db(static_bg)}   (whole image: {db(bg(runs[0]))})",
             f"  {'people, removal on':28s} {db(on)}",
             f"  {'people, removal off':28s} {db(off)}",
             f"  gap static - people with removal: {db(gap)}"]
    return "\n".join(lines), runs


def side_by_side(gt: MapperBenchResult, tracked: MapperBenchResult) -> str:
    """Two results -> a table (ground-truth poses | tracker poses)."""
    def db(r, group, key="psnr_db"):
        v = r.eval[group][key]
        return "n/a" if v is None else f"{v:.2f}"

    rows = [
        ("held-out PSNR (dB)", db(gt, "heldout"), db(tracked, "heldout")),
        ("held-out SSIM", db(gt, "heldout", "ssim"), db(tracked, "heldout", "ssim")),
        ("held-out frames", str(gt.eval["heldout"]["n"]), str(tracked.eval["heldout"]["n"])),
        ("train PSNR (dB)", db(gt, "train"), db(tracked, "train")),
        ("keyframes trained", str(gt.keyframes), str(tracked.keyframes)),
        ("held-out keyframes skipped", str(gt.keyframes_held_out), str(tracked.keyframes_held_out)),
        ("iterations/keyframe p50", f"{gt.kf_iterations_p50:.0f}", f"{tracked.kf_iterations_p50:.0f}"),
        ("keyframes cut by time cap", str(gt.kf_time_capped), str(tracked.kf_time_capped)),
        ("mapping s/keyframe p50", f"{gt.kf_time_p50_s:.2f}", f"{tracked.kf_time_p50_s:.2f}"),
        ("mapping s/keyframe p95", f"{gt.kf_time_p95_s:.2f}", f"{tracked.kf_time_p95_s:.2f}"),
        ("Gaussians", str(gt.n_gaussians), str(tracked.n_gaussians)),
        ("seeded at keypoints", str(gt.kf_seeded_keypoints), str(tracked.kf_seeded_keypoints)),
        ("peak RSS (MiB)", f"{gt.peak_rss_mb:.0f}", f"{tracked.peak_rss_mb:.0f}"),
    ]
    w = max(len(r[0]) for r in rows)
    lines = [f"{gt.sequence} at {gt.resolution}:", f"  {'':{w}s}  {'GT poses':>10s}  {'tracker poses':>13s}"]
    lines += [f"  {a:{w}s}  {b:>10s}  {c:>13s}" for a, b, c in rows]
    return "\n".join(lines)


@dataclass
class MapperBench:
    gt: MapperBenchResult  # the static (or --source) sequence, ground-truth poses
    tracked: MapperBenchResult  # the same sequence through the pipeline, tracker poses
    dynamic: list[MapperBenchResult]  # people with removal on, off (empty with --source)
    background: str = ""  # map_dynamic's background-PSNR lines
    steps: object = None  # mapper_steps.MapperStepsResult: torch vs cpu step time (None: not run)


def bench_mapper(cfg, out: Path, source: str | None = None,
                 gen: Generated = DEFAULT, seq_root: Path | None = None, steps: bool = True) -> MapperBench:
    """cfg: the profile's RunConfig (mapper.enabled is set here); source: map that sequence only,
    both ways, instead of the generated ones; gen: the generated dynamic sequence (the static one
    has the same frames, seed and size); steps: first time the torch and cpu rasterizers' steps on
    the same map (mapper_steps). Held-out frames (frame_id % 5 == 0) are never trained on."""
    from rgs_edge.eval.bench.mapper_steps import bench_mapper_steps

    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    frames = gen.frames
    cfg_gt = apply_overrides(cfg, ["mapper.enabled=true"])
    # The pipeline run maps restored keyframes, as the CPU profile says to run the mapper.
    cfg_run = apply_overrides(cfg_gt, ["restoration.enabled=true"])
    if source is not None:
        spec = source if ":" in source else f"tum:{source}"
        st = bench_mapper_steps(cfg_gt, spec) if steps else None
        gt = map_with_gt_poses(spec, out / "run", cfg_gt, max_frames=frames)
        tracked = map_with_tracker(spec, out / "run_tracker", cfg_run, max_frames=frames)
        return MapperBench(gt, tracked, [], steps=st)
    static = bench_sequence(None, gen.with_variant("static"), seq_root)
    st = bench_mapper_steps(cfg_gt, f"tum:{static}") if steps else None
    people = bench_sequence(None, gen, seq_root)
    # Static with GT poses first: the later runs' peak RSS includes what the earlier ones left.
    gt = map_with_gt_poses(f"tum:{static}", out / "static", cfg_gt, max_frames=frames)
    tracked = map_with_tracker(f"tum:{static}", out / "static_tracker", cfg_run, max_frames=frames)
    text, runs = map_dynamic(f"tum:{static}", f"tum:{people}", out, cfg_gt, max_frames=frames, static_result=gt)
    return MapperBench(gt, tracked, runs[1:], text, st)


def format_mapper(res: MapperBench) -> str:
    from rgs_edge.eval.bench.mapper_steps import format_mapper_steps

    parts = [format_mapper_steps(res.steps)] if res.steps is not None else []
    parts += [r.text for r in (res.gt, res.tracked, *res.dynamic)]
    parts.append(side_by_side(res.gt, res.tracked))
    if res.background:
        parts.append(res.background)
    return "\n\n".join(parts)
