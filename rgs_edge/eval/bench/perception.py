"""`rgs-edge bench perception`: per-model latency, mask quality per cadence, restoration cost, TUM IoU.

Mask quality: the MaskScheduler runs over the sequence at each cadence (detect every N frames,
propagate between) with the ground-truth poses handed over as the tracker would (so the numbers
isolate perception from tracking error), scored against masks_gt/<rgb ts>.png by eval.masks:
IoU and dynamic-pixel recall (the fraction of truly dynamic pixels that are masked: what keeps
dynamic keypoints out of the tracker), per frame and pooled, overall and on propagated frames.
Latency is CPU wall time per call (perf_counter_ns), reported as mean / p50 / p95 in ms.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rgs_edge.core.types import Frame, Keyframe, Mask, Pose
from rgs_edge.eval.masks import score_masks
from rgs_edge.eval.sequences import Generated, bench_sequence, load_sequence
from rgs_edge.io.manifest import REPO_MODELS_DIR, load_manifest
from rgs_edge.perception.cadence import MaskScheduler
from rgs_edge.perception.config import PerceptionConfig, RestorationConfig
from rgs_edge.perception.factory import build_detector, build_inpainter
from rgs_edge.perception.masks import mask_iou
from rgs_edge.perception.restoration import KeyframeRestorer
from rgs_edge.perception.session import open_model
from rgs_edge.io.atomic import atomic_write_json, atomic_write_text
from rgs_edge.io.images import write_png

log = logging.getLogger(__name__)
TUM_PERSON = ("data/tum_rgbd/rgbd_dataset_freiburg3_walking_xyz", "1341846313.553992")


def _stats_ms(xs: list[float]) -> dict:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs)
    return {"n": int(a.size), "mean": float(a.mean()), "p50": float(np.percentile(a, 50)),
            "p95": float(np.percentile(a, 95))}


def _timed(fn, *args):
    t0 = time.perf_counter_ns()
    out = fn(*args)
    return out, (time.perf_counter_ns() - t0) / 1e6


def bench_models(cfg: PerceptionConfig, runs: int = 20) -> dict:
    """Latency of every model of the manifest whose file is present (zeros input)."""
    d = Path(cfg.models_dir) if cfg.models_dir else REPO_MODELS_DIR
    out = {}
    for name, e in load_manifest(d).items():
        if not (d / e.file).is_file() or not e.sha256:
            out[name] = {"skipped": "file not present"}
            continue
        m = open_model(d, name, cfg.session)
        m.warmup(2)
        feeds = {k: np.zeros([x if x > 0 else 1 for x in v], np.float32) for k, v in e.inputs.items()}
        ms = [_timed(m.run, feeds)[1] for _ in range(runs)]
        out[name] = {"provider": m.providers[0], "precision": e.precision, **_stats_ms(ms)}
    return out


def _score(masks: list[Mask], gts: list) -> dict:
    return score_masks([m.dynamic for m in masks], gts, [m.source == "propagated" for m in masks]).to_dict()


def bench_cadence(frames: list[Frame], poses: list[Pose] | None, gts: list, cfg: PerceptionConfig,
                  cadences: tuple[int, ...]) -> dict:
    """Mask IoU / recall and per-stage latency for each detection cadence (every N frames)."""
    detector = build_detector(cfg)
    if detector is not None:
        detector.warmup()
    out = {}
    for n in cadences:
        sched = MaskScheduler(dataclasses.replace(cfg, cadence="every_n",
                                                  schedule=dataclasses.replace(cfg.schedule, every_n=n)),
                              detector)
        masks, det_ms, prop_ms, mot_ms = [], [], [], []
        for i, f in enumerate(frames):
            m = sched.mask_for(f)
            masks.append(m)
            (det_ms if m.source == "detector" else prop_ms).append(
                sched.last_ms["detect"] if m.source == "detector" else sched.last_ms["propagate"])
            if cfg.combine != "class":
                mot_ms.append(sched.last_ms["motion"])
            if poses is not None:
                sched.feedback.note_tracked(f.frame_id, poses[i], False)
        out[f"every_{n}"] = {**_score(masks, gts), "detect_ms": _stats_ms(det_ms),
                             "propagate_ms": _stats_ms(prop_ms), "motion_ms": _stats_ms(mot_ms)}
    return out


def bench_motion(seq_dir: Path, cfg: PerceptionConfig | None = None, max_frames: int = 150) -> dict:
    """Motion check alone (combine="motion", no detector) over a sequence with ground-truth poses
    fed as the tracker would -> recall / IoU against masks_gt (frames with a dynamic object),
    the fraction of the image flagged where masks_gt is static (false positives, every frame:
    on a `static` sequence all flagged pixels) and the check's latency (ms per frame)."""
    cfg = dataclasses.replace(cfg or PerceptionConfig(), detector="none", combine="motion")
    seq = load_sequence(Path(seq_dir), max_frames)
    frames, poses, gts = seq.frames, seq.nearest_gt_poses(), seq.masks_gt
    if poses is None:
        raise ValueError(f"bench_motion: {seq_dir} has no groundtruth.txt (the check needs poses)")
    sched = MaskScheduler(cfg, None)
    masks, fp, ms = [], [], []
    for i, f in enumerate(frames):
        m = sched.mask_for(f)
        masks.append(m)
        g = gts[i] if gts[i] is not None else np.zeros(m.dynamic.shape, bool)
        fp.append(float(np.count_nonzero(m.dynamic & ~g)) / g.size)
        ms.append(sched.last_ms["motion"])
        sched.feedback.note_tracked(f.frame_id, poses[i], False)
    sched.close()
    sc = _score(masks, gts)
    return {"dir": str(seq_dir), "frames": len(frames), "frames_scored": sc["frames_scored"],
            "recall": sc["recall"], "iou": sc["iou"], "false_positive_fraction": float(np.mean(fp)),
            "false_positive_fraction_p95": float(np.percentile(fp, 95)), "motion_ms": _stats_ms(ms),
            "flow_px": cfg.motion.flow_px}


def bench_restoration(frames: list[Frame], poses: list[Pose], gts: list, rcfg: RestorationConfig,
                      pcfg: PerceptionConfig, every: int = 10) -> dict:
    """Restoration per keyframe (every `every`-th frame, hole = dilated GT mask)."""
    r = KeyframeRestorer(rcfg, build_inpainter(rcfg, pcfg))
    r.warmup()
    ms = []
    for i in range(0, len(frames), every):
        g = gts[i]
        if g is None:
            continue
        f = frames[i]
        side = 2 * pcfg.detect.dilate_px + 1
        hole = cv2.dilate(g.astype(np.uint8), np.ones((side, side), np.uint8)).astype(bool)
        kf = Keyframe(i, f, poses[i], Mask(f.frame_id, hole),
                      depth_static_m=np.where(hole, 0, f.depth_m).astype(np.float32))
        _, t = _timed(r.restore, kf)
        ms.append(t)
    c = r.counts
    return {"method": rcfg.method, "per_keyframe_ms": _stats_ms(ms),
            "temporal_fraction": c["temporal_px"] / max(c["hole_px"], 1), "keyframes": c["keyframes"]}


def mask_overlay(rgb: np.ndarray, ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(H,W,3) uint8 RGB picture of two (H,W) bool masks over a frame: green where both mark the
    pixel, red where only the reference does (missed), blue where only ours does (extra)."""
    out = (rgb.astype(np.float32) * 0.55).astype(np.uint8)
    for sel, colour in (((ours & ref), (40, 220, 40)), ((~ours & ref), (230, 40, 40)),
                        ((ours & ~ref), (50, 90, 240))):
        out[sel] = (0.45 * rgb[sel] + 0.55 * np.array(colour)).astype(np.uint8)
    return out


def bench_tum_person(shared_dir: Path, cfg: PerceptionConfig, out_png: Path | None = None) -> dict:
    """Selfie person IoU/recall on the real TUM frame with the YOLACT person mask; with
    `out_png`, a picture of each model's mask against YOLACT's (see mask_overlay)."""
    seq, name = TUM_PERSON
    rgb_p = shared_dir / seq / "rgb" / f"{name}.png"
    gt_p = shared_dir / seq / "masks/yolact_person" / f"{name}.png"
    if not rgb_p.is_file() or not gt_p.is_file():
        return {"skipped": f"{rgb_p} or {gt_p} missing"}
    from rgs_edge.core.types import Intrinsics
    rgb = cv2.cvtColor(cv2.imread(str(rgb_p)), cv2.COLOR_BGR2RGB)
    gt = cv2.imread(str(gt_p), cv2.IMREAD_GRAYSCALE) > 0
    h, w = gt.shape
    frame = Frame(0, 0.0, 0, rgb, np.zeros((h, w), np.float32), Intrinsics(535.4, 539.2, 320.1, 247.6, w, h))
    out = {}
    panels = []
    for model in ("selfie_segmentation_landscape", "selfie_segmentation_landscape_fp16", "selfie_segmentation"):
        det = build_detector(dataclasses.replace(cfg, detector="selfie", detect=dataclasses.replace(
            cfg.detect, selfie=dataclasses.replace(cfg.detect.selfie, model=model))))
        det.warmup()
        m, t = _timed(det.detect, frame)
        out[model] = {"iou": mask_iou(m.dynamic, gt),
                      "recall": float(np.count_nonzero(m.dynamic & gt) / np.count_nonzero(gt)),
                      "ms": t}
        pic = mask_overlay(rgb, m.dynamic, gt)
        cv2.putText(pic, f"{model}  IoU {out[model]['iou']:.2f}", (8, 24), cv2.FONT_HERSHEY_SIMPLEX,
                    0.6, (255, 255, 255), 2, cv2.LINE_AA)
        panels.append(pic)
    if out_png is not None:
        Path(out_png).parent.mkdir(parents=True, exist_ok=True)
        write_png(Path(out_png), cv2.cvtColor(np.hstack(panels), cv2.COLOR_RGB2BGR))
        out["picture"] = str(out_png)
    return out


def perception_figures(seq_dir: Path | None, cfg: PerceptionConfig | None = None,
                     rcfg: RestorationConfig | None = None, cadences: tuple[int, ...] | None = None,
                     max_frames: int = 60, shared_dir: Path | None = None,
                     out_dir: Path | None = None) -> dict:
    """The whole perception bench -> nested dict (JSON-ready). seq_dir: a TUM-layout sequence
    with masks_gt/ (a generated one: rgs_edge.sources.synth.generate) or None to skip the
    sequence parts; shared_dir: ../shared for the real TUM person frame (None = skip).
    cadences: detection periods to score; None = 1, 5, 10 and the profile's every_n."""
    cfg = cfg or PerceptionConfig(detector="selfie")
    if cadences is None:
        cadences = tuple(sorted({1, 5, 10, cfg.schedule.every_n}))
    if cfg.detector in ("none", "external"):
        cfg = dataclasses.replace(cfg, detector="selfie")
    rcfg = rcfg or RestorationConfig(enabled=True)
    res: dict = {"detector": cfg.detector, "every_n": cfg.schedule.every_n, "combine": cfg.combine,
                 "models": bench_models(cfg)}
    if seq_dir is not None:
        seq = load_sequence(Path(seq_dir), max_frames)
        frames, poses, gts = seq.frames, seq.nearest_gt_poses(), seq.masks_gt
        res["sequence"] = {"dir": str(seq_dir), "frames": len(frames),
                           "frames_with_gt_mask": sum(g is not None for g in gts)}
        res["cadence"] = bench_cadence(frames, poses, gts, cfg, cadences)
        if poses is not None:
            res["restoration"] = bench_restoration(frames, poses, gts, rcfg, cfg)
    if shared_dir is not None:
        res["tum_person"] = bench_tum_person(Path(shared_dir), cfg,
                                             out_png=None if out_dir is None else Path(out_dir) / "tum_person_masks.png")
    return res


def format_table(res: dict) -> str:
    """Plain-text tables of a perception_figures result."""
    f = lambda v: "-" if v is None or (isinstance(v, float) and np.isnan(v)) else \
        (f"{v:.3f}" if isinstance(v, float) else str(v))
    lines = ["model latency (ms, CPU wall time unless provider says otherwise)",
             f"{'model':40s} {'provider':26s} {'prec':5s} {'mean':>8s} {'p50':>8s} {'p95':>8s}"]
    for name, r in res.get("models", {}).items():
        if "skipped" in r:
            lines.append(f"{name:40s} {'(' + r['skipped'] + ')'}")
        else:
            lines.append(f"{name:40s} {r['provider']:26s} {r['precision']:5s} {r['mean']:8.2f} "
                         f"{r['p50']:8.2f} {r['p95']:8.2f}")
    if "cadence" in res:
        s = res["sequence"]
        lines += ["", f"masks vs masks_gt ({s['frames']} frames of {s['dir']}; GT poses fed as tracker;"
                      f" combine={res.get('combine', '-')}, * = the profile's cadence)",
                  f"{'cadence':10s} {'IoU':>6s} {'recall':>7s} {'IoU prop':>9s} {'rec prop':>9s} "
                  f"{'detect ms':>10s} {'propagate ms':>13s} {'motion ms':>10s}"]
        for k, r in res["cadence"].items():
            dm, pm = r["detect_ms"].get("mean"), r["propagate_ms"].get("mean")
            mm = r.get("motion_ms", {}).get("mean")
            star = "*" if k == f"every_{res.get('every_n')}" else ""
            lines.append(f"{k + star:10s} {f(r['iou']):>6s} {f(r['recall']):>7s} {f(r['iou_propagated']):>9s} "
                         f"{f(r['recall_propagated']):>9s} {f(dm):>10s} {f(pm):>13s} {f(mm):>10s}")
    if "restoration" in res:
        r = res["restoration"]
        lines += ["", f"restoration ({r['method']}): {f(r['per_keyframe_ms'].get('mean'))} ms/keyframe "
                      f"(p95 {f(r['per_keyframe_ms'].get('p95'))}), {r['keyframes']} keyframes, "
                      f"{100 * r['temporal_fraction']:.1f} % of hole pixels filled from earlier keyframes"]
    if "tum_person" in res:
        lines += ["", "person mask on real TUM fr3/walking_xyz frame vs YOLACT"]
        for k, r in res["tum_person"].items():
            if k == "picture":
                lines.append(f"  picture (green both, red missed, blue extra): {r}")
                continue
            lines.append(f"  {k:40s} " + (r if isinstance(r, str) else
                         f"IoU {r['iou']:.3f} recall {r['recall']:.3f} ({r['ms']:.1f} ms)"))
    return "\n".join(lines)


DEFAULT = Generated("people", frames=60, seed=0)


def default_shared_dir() -> Path:
    """../shared beside the repository ($RGS_SHARED_DIR overrides), for the real TUM person frame."""
    return Path(os.environ.get("RGS_SHARED_DIR", REPO_MODELS_DIR.parent.parent / "shared"))


@dataclass
class PerceptionBench:
    figures: dict  # perception_figures' nested, JSON-ready dict
    picture: str | None  # the person-mask picture on the real TUM frame, if drawn

    def to_dict(self) -> dict:
        return self.figures


def bench_perception(cfg, out: Path, source: str | None = None, gen: Generated = DEFAULT,
                     seq_root: Path | None = None, shared_dir: Path | None = None,
                     cadences: tuple[int, ...] | None = None) -> PerceptionBench:
    """cfg: the profile's RunConfig (its perception, and its restoration enabled); source: a
    TUM-layout sequence with masks_gt/ instead of the generated `gen`; shared_dir: ../shared for
    the real TUM person frame (default: default_shared_dir(), skipped when absent). Writes
    OUT/perception.json and OUT/perception.md."""
    out = Path(out)
    seq_root = out / "seq" if seq_root is None else Path(seq_root)
    out.mkdir(parents=True, exist_ok=True)
    seq = bench_sequence(source, gen, seq_root)
    shared = Path(shared_dir) if shared_dir is not None else default_shared_dir()
    res = perception_figures(seq, cfg.perception, dataclasses.replace(cfg.restoration, enabled=True),
                             cadences=cadences, max_frames=gen.frames,
                             shared_dir=shared if shared.is_dir() else None, out_dir=out)
    pic = res.get("tum_person", {}).get("picture")
    atomic_write_json(out / "perception.json", res, indent=1)
    atomic_write_text(out / "perception.md", "```\n" + format_table(res) + "\n```\n"
                                       + (f"\n![person masks on a real TUM frame]({Path(pic).name})\n" if pic else ""))
    return PerceptionBench(res, pic)


def format_perception(res: PerceptionBench) -> str:
    return format_table(res.figures)
