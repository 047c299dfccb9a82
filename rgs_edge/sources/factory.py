"""open_source: a source spec string -> a Source; the one dispatch over every kind of source.

Specs: `tum:DIR`, `bonn:DIR`, `replica:DIR`, `synth:VARIANT`; live `oakd[:k=v,...]` and
`realsense[:k=v,...]` (their modules imported only when named: the sensor SDKs are optional).
* tum:DIR — TUM RGB-D layout; a directory named rgbd_bonn_* gets the Bonn camera.
* bonn:DIR — Bonn RGB-D Dynamic (TUM layout, Bonn camera unless DIR/calibration.yaml says otherwise).
* replica:DIR — NICE-SLAM Replica scene.
* bag:FILE[?rgb=T&depth=T&info=T&preset=NAME] — a ROS 1 .bag, ROS 2 .db3/.mcap or ROS 2 bag
  directory (rgs_edge.io.rosbag: topics, presets, association by header stamp).
* synth:VARIANT — generated on first use by rgs_edge.sources.synth.generate into
  `$RGS_EDGE_CACHE/synth/<variant>-<frames>-<seed>` (default cache `~/.cache/rgs-edge`), then
  read as TUM. A cache entry without the completion marker (an interrupted run) is regenerated.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from rgs_edge.errors import SourceError
from rgs_edge.io.masks import ExternalMasks
from rgs_edge.io.replica import load_replica_sequence
from rgs_edge.io.tum import load_tum_sequence
from rgs_edge.sources.recorded import RecordedSource
from rgs_edge.io.atomic import atomic_write_json

if TYPE_CHECKING:
    from rgs_edge.config.schema import RunConfig
    from rgs_edge.sources.base import Source

log = logging.getLogger(__name__)

KINDS = ("tum", "bonn", "replica", "synth", "bag")
LIVE_KINDS = ("oakd", "realsense")  # sensors: never paced, no dataset frame names
CACHE_ENV = "RGS_EDGE_CACHE"
_ARG = {"synth": ":VARIANT", "bag": ":FILE[?rgb=T&depth=T&info=T]"}
_COMPLETE = ".rgs-edge-complete"  # JSON {"seq_dir": relative path}, written after generation succeeded


def is_live_spec(spec: str) -> bool:
    """True for `oakd[:opts]` / `realsense[:opts]` specs."""
    return spec.partition(":")[0].strip().lower() in LIVE_KINDS


def parse_spec(spec: str) -> tuple[str, str]:
    """'kind:arg' -> (kind, arg); SourceError naming the spec and the known kinds otherwise."""
    kind, sep, arg = spec.partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in KINDS or not arg.strip():
        raise SourceError(f"source spec '{spec}': expected one of "
                          f"{', '.join(k + _ARG.get(k, ':DIR') for k in KINDS)}, "
                          f"oakd[:k=v,...], realsense[:k=v,...]")
    return kind, arg.strip()


def cache_root() -> Path:
    """$RGS_EDGE_CACHE, else ~/.cache/rgs-edge."""
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "rgs-edge"


def synth_cache_dir(variant: str, n_frames: int, seed: int) -> Path:
    return cache_root() / "synth" / f"{variant}-{n_frames}-{seed}"


def _cached_sequence(cache_dir: Path) -> Path | None:
    marker = cache_dir / _COMPLETE
    if not marker.is_file():
        return None
    try:
        seq = cache_dir / json.loads(marker.read_text())["seq_dir"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return seq if seq.is_dir() else None


def ensure_synth_sequence(variant: str, n_frames: int, seed: int) -> Path:
    """Generated sequence directory for (variant, n_frames, seed), generating it if needed.

    Generation goes to a temporary sibling directory that is renamed into place only after the
    generator returned, so an interrupted run never leaves a cache entry that looks complete.
    """
    cache_dir = synth_cache_dir(variant, n_frames, seed)
    seq = _cached_sequence(cache_dir)
    if seq is not None:
        return seq
    if cache_dir.exists():
        log.warning("%s: incomplete synthetic sequence (interrupted run?), regenerating", cache_dir)
        shutil.rmtree(cache_dir)
    from rgs_edge.sources.synth import generate  # lazy: numpy-heavy, only needed for synth specs

    tmp = cache_dir.with_name(f"{cache_dir.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    log.info("generating synthetic sequence '%s' (%d frames, seed %d) into %s", variant, n_frames, seed,
             cache_dir)
    try:
        seq_tmp = Path(generate(variant, tmp, n_frames=n_frames, seed=seed))
        rel = seq_tmp.resolve().relative_to(tmp.resolve())
        atomic_write_json(tmp / _COMPLETE, {"seq_dir": str(rel)}, indent=None)
    except ValueError as e:  # the generator's answer to an unknown variant or bad arguments
        shutil.rmtree(tmp, ignore_errors=True)
        raise SourceError(f"source spec 'synth:{variant}': {e}") from e
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        tmp.rename(cache_dir)
    except OSError:
        # Another process finished the same sequence first: use theirs if it is complete.
        shutil.rmtree(tmp, ignore_errors=True)
        seq = _cached_sequence(cache_dir)
        if seq is None:
            raise SourceError(f"{cache_dir}: cannot place the generated sequence there") from None
        return seq
    return cache_dir / rel


def open_source(spec: str, cfg: "RunConfig", masks_dir: Path | None = None) -> "Source":
    """Spec (module docstring) -> a not yet opened Source (recorded: a RecordedSource, indexed;
    bag: a BagSource, indexed).

    Everything that can be checked without decoding images is checked here (index files,
    calibration, masks directory), so a bad spec fails before the pipeline starts.
    Live specs return the live source (not opened); `masks_dir` is refused for them because
    external masks are looked up by dataset frame name. Raises SourceError.
    """
    if is_live_spec(spec):
        if masks_dir is not None:
            raise SourceError(f"source spec '{spec}': --masks needs a recorded sequence (masks are "
                              f"named after dataset frames); a live source has none")
        return _open_live_source(spec)
    kind, arg = parse_spec(spec)
    scfg = cfg.source
    masks = ExternalMasks(Path(masks_dir).expanduser()) if masks_dir is not None else None
    if kind == "bag":
        if masks is not None:
            raise SourceError(f"source spec '{spec}': --masks is for folder sequences; a bag source has "
                              f"no dataset file names to look masks up by")
        from rgs_edge.io.rosbag import parse_bag_spec  # lazy: rosbags is only needed for bags
        from rgs_edge.sources.bag import BagSource

        return BagSource(parse_bag_spec(arg), scfg)
    if kind == "synth":
        seq_dir = ensure_synth_sequence(arg, scfg.synth_frames, scfg.synth_seed)
        index = load_tum_sequence(seq_dir, scfg.max_assoc_dt_s, bonn=False)
    elif kind == "replica":
        index = load_replica_sequence(Path(arg).expanduser())
    else:
        index = load_tum_sequence(Path(arg).expanduser(), scfg.max_assoc_dt_s,
                                  bonn=True if kind == "bonn" else None)
    if masks is not None:
        masks.check_names([e.name for e in index.entries])
    return RecordedSource(index, scfg, masks)


def _open_live_source(spec: str) -> "Source":
    """`oakd[:k=v,...]` / `realsense[:k=v,...]` -> the live Source, not yet opened."""
    kind = spec.partition(":")[0].strip().lower()
    if kind == "oakd":
        from rgs_edge.sources.oakd import OakdSource, parse_oakd_spec

        return OakdSource(parse_oakd_spec(spec))
    from rgs_edge.sources.realsense import RealsenseSource, parse_realsense_spec

    return RealsenseSource(parse_realsense_spec(spec))
