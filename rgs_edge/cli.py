"""rgs-edge command line. The only place errors become exit codes.

Exit codes: 0 ok (also after SIGINT/SIGTERM with outputs flushed), 2 RgsEdgeError (one line on
stderr), 1 anything else (traceback: a bug).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

log = logging.getLogger("rgs_edge.cli")

DEFAULT_DEMO_OUT = Path("runs/demo")


def _add_run_args(p: argparse.ArgumentParser, source_required: bool = True) -> None:
    p.add_argument("--source", required=source_required,
                   help="tum:DIR | bonn:DIR | replica:DIR | bag:FILE[?rgb=T&depth=T&info=T] | synth:static|people|box")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--profile", default="cpu", help="profile name in profiles/ or a YAML path")
    p.add_argument("--masks", type=Path, default=None,
                   help="external dynamic masks: DIR/<rgb timestamp>.png, nonzero = dynamic")
    p.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    p.add_argument("--save-masks", action="store_true", help="write OUT/masks/<rgb ts>.png")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set tracker.keyframe.rho=0.8 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress line")
    p.add_argument("--overwrite", action="store_true",
                   help="OUT may hold an earlier run: its files are removed first (else refused)")
    _add_viewer_args(p)


def _add_viewer_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--viewer", choices=("none", "rerun"), default=None,
                   help="live viewer: rerun spawns one (observe.viewer_connect=serve serves it instead)")
    p.add_argument("--rrd", type=Path, default=None, help="record the viewer stream to FILE.rrd")


def _viewer_overrides(args) -> list[str]:
    out = []
    if getattr(args, "viewer", None):
        out.append(f"observe.viewer={args.viewer}")
    if getattr(args, "rrd", None) is not None:
        out.append(f"observe.rrd_path={args.rrd}")
    return out


def _config(args):
    from rgs_edge.config import load_config

    overrides = list(args.overrides) + _viewer_overrides(args)
    if getattr(args, "masks", None) is not None:
        overrides.append("perception.detector=external")
    return load_config(args.profile, overrides)


def cmd_run(args) -> int:
    from rgs_edge.runtime.supervisor import run_pipeline

    cfg = _config(args)
    summary = run_pipeline(cfg, args.source, args.out, masks_dir=args.masks,
                           max_frames=args.max_frames, progress=not args.no_progress,
                           save_masks=args.save_masks, overwrite=args.overwrite)
    print(f"run finished: {summary.describe() if hasattr(summary, 'describe') else summary}")
    print(f"outputs in {args.out}")
    return 0


def cmd_profile(args) -> int:
    args.overrides = list(args.overrides) + ["profiling.detailed=true"]
    return cmd_run(args)


def cmd_report(args) -> int:
    from rgs_edge.profiling.report import render_reports

    paths = render_reports(args.run_dir)
    for p in paths:
        print(p)
    return 0


def cmd_synth(args) -> int:
    from rgs_edge.sources.synth import SynthConfig, generate

    seq = generate(args.variant, args.out, n_frames=args.frames, seed=args.seed, width=args.width,
                   height=args.height, cfg=SynthConfig(motion=args.motion), overwrite=args.overwrite)
    log.info("synthetic sequence ready: %s", seq)
    return 0


def _add_synth_args(p: argparse.ArgumentParser) -> None:
    from rgs_edge.sources.synth.scenario import BASES, MODIFIERS

    p.add_argument("--variant", required=True, metavar="BASE[+MOD...]",
                   help=f"dynamic content of the scene: {'|'.join(BASES)}, each with optional modifiers "
                        f"+{' +'.join(MODIFIERS)} (e.g. people+edges+fast; see rgs_edge/sources/synth/scenario.py)")
    p.add_argument("--out", required=True, type=Path, help="sequence directory (empty, new, or a previous synth output)")
    p.add_argument("--frames", type=int, default=300, help="number of frames (30 Hz; 15 Hz with +fast; default 300)")
    p.add_argument("--seed", type=int, default=0, help="random seed; same seed -> identical files")
    p.add_argument("--width", type=int, default=640, help="image width (intrinsics scale with it)")
    p.add_argument("--height", type=int, default=480, help="image height")
    p.add_argument("--motion", choices=("handheld", "walking_xyz"), default="handheld",
                   help="camera motion: procedural hand-held, or the real fr3/walking_xyz shape (needs ../shared)")
    p.add_argument("--overwrite", action="store_true", help="regenerate even if a matching sequence is there")


def cmd_eval(args) -> int:
    from rgs_edge.eval.trajectory_metrics import format_result

    from rgs_edge.eval.trajectory_metrics import evaluate_aligned, plot_trajectories
    from rgs_edge.io.atomic import atomic_write_json

    # the figures first: a plot or JSON that cannot be written never hides them
    r, ref, est_aligned = evaluate_aligned(args.gt, args.est, t_max_diff_s=args.t_max_diff)
    print(format_result(r), flush=True)
    if args.json:
        _mkdir_out(args.json.parent)
        atomic_write_json(args.json, r.to_dict(), indent=2)
    if args.plot:
        plot_trajectories(ref, est_aligned, args.plot, r.rmse_cm)
        print(f"plot: {args.plot}")
    return 0


def _mkdir_out(folder: Path) -> None:
    from rgs_edge.io.atomic import output_error

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise output_error(folder, e, "cannot create the folder") from e


def cmd_demo(args) -> int:
    from rgs_edge.eval.demo import run_demo

    print(run_demo(args.out, frames=args.frames, seed=args.seed, profile=args.profile,
                   overrides=list(args.overrides) + _viewer_overrides(args)))
    return 0


BENCHES = ("tracker", "pipeline", "soak", "perception", "box", "mapper", "ablation", "device", "viewer")


def cmd_bench(args) -> int:
    """`rgs-edge bench NAME`: rgs_edge.eval.bench.NAME's bench_NAME(cfg, out, ...) -> format_NAME."""
    if args.what == "device":
        from rgs_edge.eval.bench.device import bench_device, format_device

        res = bench_device(None, args.out / "device", source=args.source,
                           dry_run=True if args.dry_run else None)
        print(format_device(res))
        return 0
    if args.what == "viewer":
        from rgs_edge.eval.bench.viewer import bench_viewer, format_viewer

        kw = {"frames": args.frames} if args.frames else {}
        print(format_viewer(bench_viewer(args.overrides, args.out / "viewer", source=args.source,
                                         profile=args.profile, **kw)))
        return 0
    import importlib

    from rgs_edge.config import load_config
    from rgs_edge.eval.sequences import Generated
    from rgs_edge.sources.config import SourceConfig

    from rgs_edge.runtime.malloc import apply_malloc_tuning

    mod = importlib.import_module(f"rgs_edge.eval.bench.{args.what}")
    cfg = load_config(args.profile, list(getattr(mod, "DEFAULT_SETS", [])) + list(args.overrides))
    apply_malloc_tuning(cfg.runtime.malloc)  # benches that run no pipeline allocate like one
    out = args.out / args.what
    out.mkdir(parents=True, exist_ok=True)
    d = mod.DEFAULT_SEQUENCE if args.what == "soak" else mod.DEFAULT
    pick = lambda v, default: default if v is None else v  # noqa: E731
    # a generated sequence's seed: --seed, else `--set source.synth_seed=S` (the key a synth:
    # source of `rgs-edge run` reads), else the benchmark's own
    seed = pick(args.seed, cfg.source.synth_seed if cfg.source.synth_seed != SourceConfig().synth_seed else d.seed)
    gen = Generated(pick(args.variant, d.variant), d.frames if args.what == "soak" else pick(args.frames, d.frames),
                    seed, pick(args.width, d.width), pick(args.height, d.height))
    kw = {"n_frames": pick(args.frames, mod.SOAK_FRAMES)} if args.what == "soak" else {}
    if args.against is not None:
        if args.what != "tracker":
            from rgs_edge.errors import BenchError

            raise BenchError(f"bench {args.what}: --against is an option of bench tracker only")
        kw["against"] = args.against
    if args.what == "pipeline" and args.runs:
        kw["runs"] = tuple(k.strip() for k in args.runs.split(",") if k.strip())
    if args.repeat is not None:
        if args.what != "pipeline":
            from rgs_edge.errors import BenchError

            raise BenchError(f"bench {args.what}: --repeat is an option of bench pipeline only")
        kw["repeat"] = args.repeat
    res = getattr(mod, f"bench_{args.what}")(cfg, out, source=args.source, gen=gen, **kw)
    print(getattr(mod, f"format_{args.what}")(res))
    return 0


def cmd_models(args) -> int:
    from rgs_edge.perception.manifest_cli import models_report

    lines, problems = models_report("", verify=args.action == "verify")
    print("\n".join(lines))
    return 2 if problems else 0


def cmd_service(args) -> int:
    from rgs_edge.runtime.service import run_service

    return run_service(args.profile, args.data_dir, source_spec=args.source,
                       overrides=list(args.overrides) + _viewer_overrides(args), max_frames=args.max_frames)


def cmd_view(args) -> int:
    from rgs_edge.config import load_config
    from rgs_edge.observe.replay import replay_run
    from rgs_edge.observe.viewer import RerunSink

    overrides = list(args.overrides) + ["observe.viewer=rerun"]
    if args.rrd is not None:
        overrides.append(f"observe.rrd_path={args.rrd}")
    cfg = load_config(args.profile, overrides)
    sink = RerunSink(cfg.observe, recording_id=Path(args.run_dir).name or "run")
    try:
        r = replay_run(args.run_dir, cfg, sink, with_frames=not args.no_frames)
    finally:
        sink.close()
    print(f"replayed {args.run_dir}: {r.poses} poses, {r.keyframes} keyframes, {r.frames} frames with images, "
          f"{r.timings} timings, map {'yes' if r.map_points else 'none'}"
          + (f"; recording in {args.rrd}" if args.rrd is not None else ""))
    return 0


def cmd_record(args) -> int:
    from rgs_edge.record import record_from_spec

    summary = record_from_spec(args.source, args.out, profile=args.profile, max_frames=args.max_frames,
                               overrides=args.overrides, fmt=args.format)
    kind = "bag" if args.format == "mcap" else "tum"
    log.info("record: %d frames in %.1f s (%s), replay with: rgs-edge run --source %s:%s",
             summary.frames_written, summary.duration_s, summary.stop_reason, kind, summary.out_dir)
    return 0 if summary.frames_written > 0 else 2


def cmd_doctor(args) -> int:
    from rgs_edge.doctor import run_doctor

    return run_doctor()


def cmd_render(args) -> int:
    from rgs_edge.config import load_config
    from rgs_edge.eval.render import render_run

    from rgs_edge.io.outdir import OutDir

    cfg = load_config(args.profile, args.overrides)
    with OutDir(args.run, mode="add"):  # into a finished run, never beside a run still writing
        out = render_run(args.run, args.source, cfg=cfg)
    print(f"renders written to {out}")
    return 0


def cmd_eval_render(args) -> int:
    from rgs_edge.config import load_config
    from rgs_edge.eval.render import eval_render, format_eval

    from rgs_edge.io.outdir import OutDir

    cfg = load_config(args.profile, args.overrides)
    with OutDir(args.run, mode="add"):
        res = eval_render(args.run, args.source, cfg=cfg, masks_dir=args.masks_gt)
    print(format_eval(res))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rgs-edge", description="RGS-SLAM edge runtime")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("run", help="run SLAM on a sequence or sensor")
    _add_run_args(s)
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("profile", help="run with in-depth profiling (reports beside the run)")
    _add_run_args(s)
    s.set_defaults(func=cmd_profile)

    s = sub.add_parser("report", help="render report.json/md, plots and trace.json again")
    s.add_argument("run_dir", type=Path)
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("demo", help="generate a dynamic sequence, run, evaluate")
    s.add_argument("--out", type=Path, default=DEFAULT_DEMO_OUT)
    s.add_argument("--frames", type=int, default=300)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--profile", default="cpu")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    _add_viewer_args(s)
    s.set_defaults(func=cmd_demo)

    s = sub.add_parser("synth", help="generate a dynamic RGB-D sequence in the TUM layout")
    _add_synth_args(s)
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("eval", help="ATE/RPE of a TUM trajectory against ground truth (evo)")
    s.add_argument("--gt", type=Path, required=True)
    s.add_argument("--est", type=Path, required=True)
    s.add_argument("--plot", type=Path, default=None, help="write a PNG of est over gt")
    s.add_argument("--json", type=Path, default=None, help="write the figures as JSON")
    s.add_argument("--t-max-diff", type=float, default=0.02, help="association window (s)")
    s.set_defaults(func=cmd_eval)

    s = sub.add_parser("bench", help="benchmarks that print their figures")
    s.add_argument("what", choices=BENCHES)
    s.add_argument("--source", default=None,
                   help="tum:DIR | bonn:DIR | synth:VARIANT instead of the benchmark's generated sequence(s)")
    s.add_argument("--out", type=Path, default=Path("runs/bench"), help="writes OUT/NAME/")
    s.add_argument("--frames", type=int, default=None,
                   help="frames of the generated sequence (soak: frames replayed), default per benchmark")
    s.add_argument("--variant", default=None,
                   help="generated variant, as `rgs-edge synth --variant` (tracker, mapper: the dynamic "
                        "sequence), default per benchmark")
    s.add_argument("--seed", type=int, default=None, help="generator seed, default per benchmark")
    s.add_argument("--width", type=int, default=None, help="generated image width")
    s.add_argument("--height", type=int, default=None, help="generated image height")
    s.add_argument("--profile", default="cpu")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    s.add_argument("--dry-run", action="store_true",
                   help="device: the tiny CPU sizes even where CUDA is present")
    s.add_argument("--against", default=None, metavar="REV",
                   help="bench tracker: also run git revision REV's own perception and CPU profile on "
                        "every sequence, scored alike (e.g. the commit before a change)")
    s.add_argument("--runs", default=None,
                   help="bench pipeline: which runs, comma-separated among off,on,realtime,camera (default all)")
    s.add_argument("--repeat", type=int, default=None,
                   help="bench pipeline: the whole bench N times in a row, each repeat's figures and "
                        "their median (a shared machine's timings move between minutes)")
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("models", help="list/verify models against models/manifest.yaml")
    s.add_argument("action", choices=["list", "verify"], nargs="?", default="list")
    s.set_defaults(func=cmd_models)

    s = sub.add_parser("service", help="run as a systemd service (sd_notify, watchdog)")
    s.add_argument("--profile", required=True)
    s.add_argument("--data-dir", type=Path, default=Path("/var/lib/rgs-edge"))
    s.add_argument("--source", default=None, help="override the profile's service.source")
    s.add_argument("--max-frames", type=int, default=None, help="stop after N frames")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    _add_viewer_args(s)
    s.set_defaults(func=cmd_service)

    s = sub.add_parser("record", help="record a live sensor session in the TUM layout or as a ROS 2 MCAP bag")
    s.add_argument("--source", required=True, help="oakd | realsense | any run source")
    s.add_argument("--out", type=Path, required=True)
    s.add_argument("--format", choices=("tum", "mcap"), default="tum",
                   help="tum: TUM RGB-D folder; mcap: ROS 2 bag directory (realsense-ros topics)")
    s.add_argument("--max-frames", type=int, default=None)
    s.add_argument("--profile", default="cpu")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=cmd_record)

    s = sub.add_parser("view", help="replay a finished run from its outputs into the rerun viewer")
    s.add_argument("run_dir", type=Path, help="the run's output directory (OUT of rgs-edge run)")
    s.add_argument("--rrd", type=Path, default=None, help="write the replay to FILE.rrd instead of spawning a viewer")
    s.add_argument("--no-frames", action="store_true", help="poses, map and timings only (no source images)")
    s.add_argument("--profile", default="cpu")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=cmd_view)

    s = sub.add_parser("doctor", help="check providers, models, sensors, power mode, disk")
    s.set_defaults(func=cmd_doctor)

    s = sub.add_parser("render", help="render every frame at its estimated pose from OUT/map.ply")
    s.add_argument("--run", type=Path, required=True, help="a run directory with map.ply and trajectory.txt")
    s.add_argument("--source", required=True, help="the run's source (tum:DIR ...)")
    s.add_argument("--profile", default="cpu")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=cmd_render)

    s = sub.add_parser("eval-render", help="PSNR/SSIM of renders on train/held-out frames")
    s.add_argument("--run", type=Path, required=True)
    s.add_argument("--source", required=True)
    s.add_argument("--masks-gt", type=Path, default=None,
                   help="ground-truth dynamic masks dir (default: the sequence's masks_gt/ if any)")
    s.add_argument("--profile", default="cpu")
    s.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=cmd_eval_render)
    return p


def main(argv: list[str] | None = None) -> int:
    from rgs_edge.errors import RgsEdgeError, StageError

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    _quiet_library_warnings(args.verbose)
    try:
        return int(args.func(args) or 0)
    except StageError as e:
        if not e.is_bug:
            return _fail(args, e, 2)
        # A stage's unexpected exception is a bug: exit 1, one line saying where its traceback is
        # (logged at ERROR above, and kept in the run's run.json).
        where = f"; traceback in {e.run_json} (error.traceback) and in the log above" if getattr(
            e, "run_json", None) else "; traceback in the log above"
        print(f"rgs-edge: internal error (a bug, please report it): {e}{where}", file=sys.stderr)
        return 1
    except RgsEdgeError as e:
        return _fail(args, e, 2)
    except OSError as e:  # the environment (an OUT that is a file, a read-only mount ...)
        return _fail(args, e, 2)
    except ModuleNotFoundError as e:
        if e.name and e.name.startswith("rgs_edge"):
            print(f"rgs-edge: error: '{args.cmd}' is not available in this build ({e.name} missing)",
                  file=sys.stderr)
            return 2
        raise


def _fail(args, e: BaseException, code: int) -> int:
    """One line on stderr (plus the traceback with -v)."""
    if args.verbose:
        import traceback

        traceback.print_exception(type(e), e, e.__traceback__, file=sys.stderr)
    text = " ".join(str(e).split()) if not isinstance(e, OSError) else _os_error_text(e)
    print(f"rgs-edge: error: {text}", file=sys.stderr)
    return code


def _os_error_text(e: OSError) -> str:
    where = f"{e.filename}: " if e.filename else ""
    return f"{where}{e.strerror or e} (errno {e.errno})"


def _quiet_library_warnings(verbose: bool) -> None:
    """numpy/matplotlib RuntimeWarnings are noise on a user's terminal (the code checks what
    matters itself); -v shows them."""
    if verbose:
        return
    import warnings

    warnings.filterwarnings("ignore", category=RuntimeWarning)
    warnings.filterwarnings("ignore", module="matplotlib")


if __name__ == "__main__":
    sys.exit(main())
