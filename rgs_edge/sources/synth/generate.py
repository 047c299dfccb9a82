"""`generate`: write a synthetic RGB-D sequence in the exact TUM layout.

Directory policy (what a second call does):
* empty or missing `out_dir`: generate;
* `out_dir` holds a complete sequence generated with the SAME arguments: return it untouched
  (unless overwrite=True); same arguments and seed give byte-identical files anyway;
* `out_dir` holds a sequence of this generator with other arguments, or an interrupted one:
  its generated entries are deleted and it is regenerated (other files there are left alone);
* `out_dir` is non-empty and was not made by this generator (no marker file): SourceError,
  nothing is touched (it might be a real dataset).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np

from rgs_edge.core.types import Intrinsics
from rgs_edge.errors import ConfigError, SourceError
from rgs_edge.sources.synth import writer
from rgs_edge.sources.synth.actors import (CarriedBox, load_cutouts, make_box, make_crowd, make_edge_walkers,
                                           make_people)
from rgs_edge.sources.synth.config import SynthConfig
from rgs_edge.sources.synth.motion import HandheldMotion, ReplayMotion, default_walking_xyz_gt
from rgs_edge.sources.synth.render import World, pixel_rays_c, render_view, sense
from rgs_edge.sources.synth.scenario import BASES, FAST_FPS, Scenario, parse_variant
from rgs_edge.sources.synth.scene import furniture, room_faces
from rgs_edge.sources.synth.textures import credits
from rgs_edge.io.atomic import atomic_write_json, atomic_write_text

log = logging.getLogger(__name__)

VARIANTS = BASES  # each may take modifiers: see scenario.py (`people+edges+fast`)
GENERATOR_VERSION = 1
MARKER = ".rgs_edge_synth.json"
_OUTPUTS = ("rgb", "depth", "masks_gt", "rgb.txt", "depth.txt", "groundtruth.txt", "associations.txt",
            "calibration.yaml", "meta.json", "README.md")
# Independent random streams per purpose, so e.g. adding a noise draw never changes the motion.
_STREAM_SCENE, _STREAM_MOTION, _STREAM_ACTORS, _STREAM_TIME, _STREAM_FRAME, _STREAM_EXTRA = range(6)

TUM_FR3_640 = Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480)


def intrinsics_for(width: int, height: int) -> Intrinsics:
    """fr3-like intrinsics scaled to width x height (pixel-centre convention of cv2.resize)."""
    sx, sy = width / 640.0, height / 480.0
    b = TUM_FR3_640
    return Intrinsics(b.fx * sx, b.fy * sy, (b.cx + 0.5) * sx - 0.5, (b.cy + 0.5) * sy - 0.5, width, height)


def _rng(seed: int, stream: int, *more: int) -> np.random.Generator:
    return np.random.default_rng([seed, stream, *more])


def _params(variant: str, n_frames: int, seed: int, width: int, height: int, cfg: SynthConfig) -> dict:
    return dict(generator="rgs_edge.sources.synth", version=GENERATOR_VERSION, variant=variant,
                n_frames=n_frames, seed=seed, width=width, height=height, config=dataclasses.asdict(cfg))


def _prepare_dir(out_dir: Path, params: dict, overwrite: bool) -> bool:
    """Apply the directory policy. -> True if a complete matching sequence is already there."""
    if out_dir.exists() and not out_dir.is_dir():
        raise SourceError(f"{out_dir}: exists and is not a directory; pass a directory for the sequence")
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = [p for p in out_dir.iterdir()]
    if not entries:
        return False
    marker = out_dir / MARKER
    if not marker.is_file():
        raise SourceError(f"{out_dir}: not empty and not made by the synth generator (no {MARKER}); "
                          "refusing to overwrite it: pass an empty or new directory")
    try:
        old = json.loads(marker.read_text())
    except (OSError, ValueError):
        old = None
    meta = out_dir / "meta.json"
    complete = meta.is_file() and json.loads(meta.read_text()).get("complete") is True
    if old == json.loads(json.dumps(params)) and complete and not overwrite:
        log.info("%s: complete synthetic sequence with the same arguments already there; reusing it", out_dir)
        return True
    log.warning("%s: regenerating the synthetic sequence (%s)", out_dir,
                "overwrite requested" if overwrite and complete else
                "arguments changed" if complete else "previous run incomplete")
    for name in _OUTPUTS:
        p = out_dir / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    return False


def _timestamps(cfg: SynthConfig, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """-> rgb times (n,), depth times (n,) in seconds (absolute, TUM-like epoch)."""
    rng = _rng(seed, _STREAM_TIME)
    period = 1.0 / cfg.fps
    jitter = np.clip(rng.normal(0.0, cfg.frame_jitter_s, n), -0.2 * period, 0.2 * period)
    jitter[0] = 0.0
    t_rgb = cfg.t0_s + np.arange(n) * period + jitter
    t_depth = t_rgb + rng.uniform(*cfg.depth_lag_s, n)
    # Round to the microsecond now, so names, list files and the rendered instant all agree.
    return np.round(t_rgb, 6), np.round(t_depth, 6)


def build_world(variant: str, seed: int, duration_s: float) -> World:
    """The room and what moves in it for `variant` (BASE[+MOD...]). The base variant's actors keep
    their random stream, so adding a modifier never changes them."""
    sc = parse_variant(variant)
    boxes = tuple(furniture(_rng(seed, _STREAM_SCENE)))
    actors_rng = _rng(seed, _STREAM_ACTORS)
    people, movers = [], []
    if sc.base == "people":
        people += make_people(actors_rng, duration_s, close=sc.close)
        if sc.carry:
            movers.append(CarriedBox(people[-1]))
    elif sc.base == "box":
        movers.append(make_box(actors_rng, duration_s))
    if sc.pushed_box and sc.base != "box":
        movers.append(make_box(_rng(seed, _STREAM_EXTRA, 0), duration_s))
    if sc.edges:
        people += make_edge_walkers(_rng(seed, _STREAM_EXTRA, 1), duration_s)
    if sc.crowd:
        people += make_crowd(_rng(seed, _STREAM_EXTRA, 2), duration_s)
    return World(boxes, people=tuple(people), movers=tuple(movers))


def scenario_config(sc: Scenario, cfg: SynthConfig) -> SynthConfig:
    """The generator options a scenario implies (a fast camera: 15 Hz frames)."""
    return dataclasses.replace(cfg, fps=FAST_FPS) if sc.fast else cfg


def _check_args(variant: str, n_frames: int, width: int, height: int) -> None:
    parse_variant(variant)
    if not isinstance(n_frames, int) or n_frames < 1:
        raise ConfigError(f"synth n_frames={n_frames!r}: must be a positive integer")
    if width < 32 or height < 24:
        raise ConfigError(f"synth size {width}x{height}: too small, use at least 32x24 (default 640x480)")


def generate(variant: str, out_dir: Path, n_frames: int = 300, seed: int = 0, width: int = 640,
             height: int = 480, *, cfg: SynthConfig | None = None, overwrite: bool = False) -> Path:
    """Write sequence `variant` ("static" | "people" | "box") into `out_dir` and return `out_dir`.

    Layout (TUM RGB-D): rgb/<ts>.png (8-bit colour), depth/<ts>.png (16-bit, 5000/m, 0 = none),
    rgb.txt, depth.txt, groundtruth.txt (100 Hz, T_wc), associations.txt, calibration.yaml,
    masks_gt/<rgb ts>.png (255 = visible dynamic pixel), meta.json, README.md.
    Deterministic: the same arguments give byte-identical files. See the module doc for what
    happens when out_dir is not empty.
    """
    _check_args(variant, n_frames, width, height)
    sc = parse_variant(variant)
    cfg = scenario_config(sc, cfg or SynthConfig())
    out_dir = Path(out_dir)
    params = _params(variant, n_frames, seed, width, height, cfg)
    if _prepare_dir(out_dir, params, overwrite):
        return out_dir
    atomic_write_json(out_dir / MARKER, params, indent=1)
    for sub in ("rgb", "depth", "masks_gt"):
        (out_dir / sub).mkdir()

    intr = intrinsics_for(width, height)
    t_rgb, t_depth = _timestamps(cfg, n_frames, seed)
    duration = float(t_rgb[-1] - t_rgb[0]) + 1.0
    if cfg.motion == "handheld":
        motion = HandheldMotion.random(_rng(seed, _STREAM_MOTION), speed=sc.camera_speed)
    elif cfg.motion == "walking_xyz":
        motion = ReplayMotion.load(Path(cfg.walking_xyz_gt) if cfg.walking_xyz_gt else default_walking_xyz_gt())
    else:
        raise ConfigError(f"SynthConfig.motion='{cfg.motion}': use 'handheld' or 'walking_xyz'")
    world = build_world(variant, seed, duration)
    rays_c = pixel_rays_c(intr.K, width, height)
    rgb_names = [writer.ts_str(t) for t in t_rgb]
    depth_names = [writer.ts_str(t) for t in t_depth]
    dyn_fraction = []
    t_start = time.perf_counter_ns()
    render_ns = 0
    for i in range(n_frames):
        tau = float(t_rgb[i] - cfg.t0_s)  # depth is rendered at the rgb instant (registered pair)
        t0 = time.perf_counter_ns()
        view = render_view(world, intr, motion.T_wc(tau), tau, rays_c)
        rgb, depth_m = sense(view, _rng(seed, _STREAM_FRAME, i), cfg)
        render_ns += time.perf_counter_ns() - t0
        writer.write_rgb(out_dir / "rgb" / f"{rgb_names[i]}.png", rgb)
        writer.write_depth(out_dir / "depth" / f"{depth_names[i]}.png", depth_m)
        writer.write_mask(out_dir / "masks_gt" / f"{rgb_names[i]}.png", view.dynamic)
        dyn_fraction.append(round(float(view.dynamic.mean()), 4))
    total_s = (time.perf_counter_ns() - t_start) / 1e9
    log.info("synth '%s': %d frames %dx%d in %.1f s (render+sensor %.1f ms/frame)", variant, n_frames,
             width, height, total_s, render_ns / 1e6 / n_frames)

    bag = f"rgs_edge_synth_{variant}_seed{seed}"
    writer.write_image_list(out_dir / "rgb.txt", "rgb", bag, rgb_names)
    writer.write_image_list(out_dir / "depth.txt", "depth", bag, depth_names)
    writer.write_associations(out_dir / "associations.txt", rgb_names, depth_names)
    rate = cfg.gt_rate_hz
    gt_t = np.arange(np.floor((t_rgb[0] - 0.05) * rate), np.ceil((t_rgb[-1] + 0.05) * rate) + 1) / rate
    writer.write_groundtruth(out_dir / "groundtruth.txt", bag, gt_t,
                             [motion.T_wc(float(t - cfg.t0_s)) for t in gt_t])
    writer.write_calibration(out_dir / "calibration.yaml", intr)
    _write_meta(out_dir, params, world, dyn_fraction)
    return out_dir


def _write_meta(out_dir: Path, params: dict, world: World, dyn_fraction: list[float]) -> None:
    tex = {f.texture for f in room_faces()} | {f.texture for b in world.boxes for f in b.faces}
    for m in world.movers:
        tex |= {f.texture for f in m.box_at(0.0).faces}
    photos = credits(tex)
    people = [dict(file=p.cutout.name, source=p.cutout.source, licence=p.cutout.licence) for p in world.people]
    attribution = {
        "textures": photos,
        "people": people,
        "notes": ("People cutouts: TUM RGB-D fr3/walking_xyz (Sturm et al., IROS 2012, TUM Computer Vision "
                  "Group, CC BY 4.0) and scikit-image's astronaut (NASA, public domain); their legs below the "
                  "photo are a synthetic mirrored extension. Textures: scikit-image sample images."),
    }
    meta = dict(params, complete=True, layout="TUM RGB-D", depth_scale=writer.DEPTH_SCALE,
                camera_axes="OpenCV (x right, y down, z forward)", world_axes="z up, floor at z = 0",
                groundtruth="T_wc at 100 Hz", masks_gt="255 = dynamic pixel visible in the frame",
                dynamic_objects=[p["file"] for p in people] + [m.box_at(0.0).name for m in world.movers],
                dynamic_fraction=dyn_fraction, attribution=attribution)
    readme = [
        f"# Synthetic RGB-D sequence '{params['variant']}' (seed {params['seed']})",
        "",
        "Generated by rgs_edge.sources.synth.generate in the TUM RGB-D layout: rgb/, depth/ (16-bit PNG,",
        "5000 per metre, 0 = no reading), rgb.txt, depth.txt, associations.txt, groundtruth.txt (T_wc,",
        "100 Hz), calibration.yaml and masks_gt/<rgb timestamp>.png (255 = dynamic pixel).",
        "",
        "## Attribution",
        "",
        *[f"* texture `{k}`: {v}" for k, v in photos.items()],
        *[f"* person `{p['file']}`: {p['source']} ({p['licence']})" for p in people],
        "",
        attribution["notes"],
        "",
    ]
    atomic_write_text(out_dir / "README.md", "\n".join(readme))
    atomic_write_json(out_dir / "meta.json", meta, indent=1)  # last: marks completion


__all__ = ["generate", "VARIANTS", "intrinsics_for", "build_world", "load_cutouts"]
