"""The model manifest (models/manifest.yaml): what each model file must be before it is loaded.

Each entry records the file, its sha256, its inputs (name -> shape, -1 = dynamic), precision,
layout, classes and licence. `resolve_model` checks a file against its entry and raises a
ModelError naming the file and the fix; `check_io_shapes` compares a loaded session's inputs
with the entry (a mismatched export must never run with silently wrong pre-processing).
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import yaml

from rgs_edge.errors import ModelError
from rgs_edge.io.atomic import atomic_write_text

log = logging.getLogger(__name__)

REPO_MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
MANIFEST_NAME = "manifest.yaml"


@dataclass(frozen=True, slots=True)
class ModelEntry:
    name: str
    file: str
    sha256: str
    inputs: dict[str, tuple[int, ...]]
    outputs: dict[str, tuple[int, ...]]
    precision: str  # "fp32" | "fp16"
    layout: str  # "NCHW" | "NHWC"
    classes: tuple[str, ...]
    licence: str
    fix: str  # how to obtain the file (shown in errors)
    # (lo, hi) of an image output as the export produces it (LaMa exports differ: 0..1 or
    # 0..255); recorded by the export tool from a run, None where it does not apply.
    output_range: tuple[float, float] | None = None


def models_dir_from(cfg_models_dir: str) -> Path:
    """Config value ("" = the repository's models/) -> folder."""
    return Path(cfg_models_dir).expanduser() if cfg_models_dir else REPO_MODELS_DIR


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _shape(where: str, v: object) -> tuple[int, ...]:
    if not isinstance(v, list) or not all(isinstance(d, int) for d in v):
        raise ModelError(f"{where}: expected a list of integers (-1 = dynamic), got {v!r}")
    return tuple(v)


def _range(where: str, v: object) -> tuple[float, float] | None:
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, (int, float)) for x in v) \
            or not v[0] < v[1]:
        raise ModelError(f"{where}: expected [lo, hi] with lo < hi, got {v!r}")
    return float(v[0]), float(v[1])


def load_manifest(models_dir: Path) -> dict[str, ModelEntry]:
    """Read `<models_dir>/manifest.yaml` -> {name: ModelEntry}; ModelError on a bad manifest."""
    path = models_dir / MANIFEST_NAME
    if not path.is_file():
        raise ModelError(f"{path}: model manifest not found (set perception.models_dir to a folder "
                         f"with a {MANIFEST_NAME}, or use the repository's models/)")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ModelError(f"{path}: invalid YAML: {e}") from e
    models = data.get("models")
    if not isinstance(models, dict):
        raise ModelError(f"{path}: expected a top-level 'models:' mapping")
    out = {}
    for name, e in models.items():
        where = f"{path}: models.{name}"
        if not isinstance(e, dict):
            raise ModelError(f"{where}: expected a mapping")
        missing = [k for k in ("file", "sha256", "inputs", "precision") if k not in e]
        if missing:
            raise ModelError(f"{where}: missing key(s) {', '.join(missing)}")
        out[name] = ModelEntry(
            name=name,
            file=str(e["file"]),
            sha256=str(e["sha256"] or "").lower(),
            inputs={k: _shape(f"{where}.inputs.{k}", v) for k, v in (e.get("inputs") or {}).items()},
            outputs={k: _shape(f"{where}.outputs.{k}", v) for k, v in (e.get("outputs") or {}).items()},
            precision=str(e["precision"]),
            layout=str(e.get("layout", "NCHW")),
            classes=tuple(e.get("classes") or ()),
            licence=str(e.get("licence", "")),
            fix=str(e.get("fix", "")),
            output_range=_range(f"{where}.output_range", e.get("output_range")),
        )
    return out


def get_entry(models_dir: Path, name: str) -> ModelEntry:
    manifest = load_manifest(models_dir)
    if name not in manifest:
        raise ModelError(f"model '{name}' is not in {models_dir / MANIFEST_NAME} (known: "
                         f"{', '.join(sorted(manifest)) or 'none'}); add an entry or fix the config key")
    return manifest[name]


def resolve_model(models_dir: Path, name: str) -> tuple[Path, ModelEntry]:
    """Manifest name -> (checked file path, entry). ModelError if missing, corrupt or unrecorded."""
    entry = get_entry(models_dir, name)
    path = models_dir / entry.file
    fix = f" ({entry.fix})" if entry.fix else ""
    if not path.is_file():
        raise ModelError(f"{path}: model file for '{name}' is missing{fix}")
    if not entry.sha256:
        raise ModelError(f"{path}: no sha256 recorded for '{name}' in {models_dir / MANIFEST_NAME}; "
                         f"record it (the deploy/ export tools do) before running this model")
    actual = sha256_file(path)
    if actual != entry.sha256:
        raise ModelError(f"{path}: sha256 {actual} does not match the manifest's {entry.sha256} for "
                         f"'{name}' (corrupt or replaced file: re-fetch it{fix}, or update the "
                         f"manifest if the new file is intended)")
    return path, entry


def check_io_shapes(entry: ModelEntry, path: Path, actual_inputs: dict[str, tuple]) -> None:
    """Compare a loaded model's inputs {name: shape (symbolic dims as str/None)} with the entry."""
    for name, want in entry.inputs.items():
        if name not in actual_inputs:
            raise ModelError(f"{path}: model has no input '{name}' that the manifest entry "
                             f"'{entry.name}' declares (it has {', '.join(actual_inputs)}); "
                             f"re-export the model with the documented contract")
        got = actual_inputs[name]
        ok = len(got) == len(want) and all(
            w == -1 or (isinstance(g, int) and g == w) for g, w in zip(got, want))
        if not ok:
            raise ModelError(f"{path}: input '{name}' has shape {list(got)}, the manifest entry "
                             f"'{entry.name}' expects {list(want)}; re-export with the fixed input "
                             f"size or fix the manifest")


def record_model(models_dir: Path, entry: ModelEntry) -> None:
    """Add or replace an entry in `<models_dir>/manifest.yaml` (used by deploy/ export tools)."""
    path = models_dir / MANIFEST_NAME
    data = yaml.safe_load(path.read_text()) if path.is_file() else None
    data = data or {"models": {}}
    data.setdefault("models", {})[entry.name] = {
        "file": entry.file, "sha256": entry.sha256,
        "inputs": {k: list(v) for k, v in entry.inputs.items()},
        "outputs": {k: list(v) for k, v in entry.outputs.items()},
        "precision": entry.precision, "layout": entry.layout, "classes": list(entry.classes),
        "licence": entry.licence, "fix": entry.fix,
    }
    if entry.output_range is not None:
        data["models"][entry.name]["output_range"] = list(entry.output_range)
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False, width=100))
    log.info("recorded model '%s' (%s) in %s", entry.name, entry.file, path)
