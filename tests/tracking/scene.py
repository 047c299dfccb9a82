"""A tiny ray-caster for the tracker's tests: a textured box room, optional moving boxes ("people").

Independent of the project's generator on purpose, so the tracker's tests never depend on it.
Everything is analytic: ray / axis-aligned-plane and ray / box (slab) intersections, textures
looked up with one cv2.remap from an atlas. World axes: x right, y down, z forward (OpenCV-like),
so an identity camera pose looks down +z.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rgs_edge.core.geometry import make_T, so3_exp
from rgs_edge.core.types import Frame, Intrinsics, Mask

TEX = 1024  # texels per texture side


def make_texture(rng: np.random.Generator, size: int = TEX) -> np.ndarray:
    """(size,size,3) uint8: smooth noise plus random shapes (corners for FAST at every scale)."""
    base = np.zeros((size, size, 3), np.float32)
    for cell, amp in ((8, 60.0), (32, 50.0), (128, 40.0)):
        n = rng.random((size // cell + 1, size // cell + 1, 3)).astype(np.float32)
        base += amp * cv2.resize(n, (size + cell, size + cell), interpolation=cv2.INTER_CUBIC)[:size, :size]
    img = np.clip(base, 0, 255).astype(np.uint8)
    for _ in range(int(size * size / 3500)):
        colour = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = (int(c) for c in rng.integers(0, size, 2))
        r = int(rng.integers(4, 40))
        kind = rng.integers(0, 3)
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(4, 40))), colour, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), r // 2, colour, -1)
        else:
            pts = (rng.integers(-r, r, (3, 2)) + [x, y]).astype(np.int32)
            cv2.fillPoly(img, [pts], colour)
    return cv2.GaussianBlur(img, (0, 0), 0.8)


@dataclass
class MovingBox:
    """Axis-aligned box of half-size `half` (3,) whose centre follows centre(t) (3,)."""

    half: np.ndarray
    centre0: np.ndarray
    velocity: np.ndarray  # m/s, bounces between x limits
    x_limits: tuple[float, float]

    def centre(self, t: float) -> np.ndarray:
        lo, hi = self.x_limits
        span = hi - lo
        x = self.centre0[0] - lo + self.velocity[0] * t
        x = np.abs((x + span) % (2 * span) - span)  # triangle wave: walk back and forth
        c = self.centre0 + self.velocity * t
        c[0] = lo + x
        return c


class BoxRoom:
    """Room [-hx,hx] x [-hy,hy] x [-hz,hz] metres with a texture per wall (+ moving boxes)."""

    def __init__(self, half=(2.0, 1.4, 3.0), seed: int = 0, people: list[MovingBox] | None = None):
        rng = np.random.default_rng(seed)
        self.half = np.asarray(half, float)
        self.people = people or []
        n_tex = 6 + len(self.people)
        # Atlas: textures stacked vertically; one remap samples all of them.
        self.atlas = np.concatenate([make_texture(rng) for _ in range(n_tex)], axis=0)

    def render(self, T_wc: np.ndarray, K: np.ndarray, width: int, height: int, t: float = 0.0):
        """-> rgb (H,W,3) uint8, depth_m (H,W) float32 (z in camera), dynamic (H,W) bool."""
        u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        d_c = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
        d_w = d_c @ T_wc[:3, :3].T  # z_cam of a hit at parameter s equals s (d_c has z = 1)
        o = T_wc[:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            s_axes = np.where(d_w > 0, (self.half - o) / d_w, (-self.half - o) / d_w)
        s_axes = np.where(np.isfinite(s_axes) & (s_axes > 0), s_axes, np.inf)
        axis = np.argmin(s_axes, axis=-1)
        s = np.take_along_axis(s_axes, axis[..., None], -1)[..., 0]
        p = o + s[..., None] * d_w
        sign = np.take_along_axis(d_w, axis[..., None], -1)[..., 0] > 0
        wall = axis * 2 + sign.astype(int)
        # Texture coordinates: the two in-plane coordinates, 1 texel = 4 mm.
        a_idx = np.array([1, 0, 0])[axis]
        b_idx = np.array([2, 2, 1])[axis]
        pa = np.take_along_axis(p, a_idx[..., None], -1)[..., 0]
        pb = np.take_along_axis(p, b_idx[..., None], -1)[..., 0]
        tex_x = (pb * 250.0) % TEX
        tex_y = (pa * 250.0) % TEX + wall * TEX
        dynamic = np.zeros((height, width), bool)
        for i, person in enumerate(self.people):
            c = person.centre(t)
            lo, hi = c - person.half - o, c + person.half - o
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = lo / d_w, hi / d_w
            tn = np.nanmax(np.minimum(t1, t2), axis=-1)
            tf = np.nanmin(np.maximum(t1, t2), axis=-1)
            hit = (tn <= tf) & (tn > 0) & (tn < s)
            if not hit.any():
                continue
            ph = o + tn[hit][:, None] * d_w[hit] - c
            tex_x[hit] = ((ph[:, 0] + ph[:, 2]) * 250.0) % TEX
            tex_y[hit] = (ph[:, 1] * 250.0) % TEX + (6 + i) * TEX
            s = np.where(hit, tn, s)
            dynamic |= hit
        rgb = cv2.remap(self.atlas, tex_x.astype(np.float32), tex_y.astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        return rgb, s.astype(np.float32), dynamic


def handheld_poses(n: int, fps: float = 30.0, seed: int = 0, scale: float = 1.0) -> list[np.ndarray]:
    """n T_wc (4,4): smooth hand-held-like motion (~0.3 m/s, ~20 deg/s) plus small jitter."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    f = rng.uniform(0.15, 0.4, (6, 3))
    ph = rng.uniform(0, 2 * np.pi, (6, 3))
    amp = np.array([0.2, 0.08, 0.15, 0.12, 0.2, 0.05]) * scale  # m (x,y,z), rad (rx, ry, rz)
    out = []
    for ti in t:
        w = amp * np.sin(2 * np.pi * f[:, 0] * ti + ph[:, 0]) * 0.6 \
            + amp * 0.4 * np.sin(2 * np.pi * f[:, 1] * 2.0 * ti + ph[:, 1])
        w = w + amp * 0.01 * np.sin(2 * np.pi * 7.0 * ti + ph[:, 2])  # hand tremor
        out.append(make_T(so3_exp(w[3:]), w[:3] + np.array([0.0, 0.0, -1.0])))
    return out


@dataclass
class SceneSequence:
    """Frames, masks and ground-truth poses of one rendered sequence."""

    intrinsics: Intrinsics
    frames: list[Frame]
    masks: list[Mask]
    gt_T_wc: list[np.ndarray]


def render_sequence(n: int = 60, width: int = 320, height: int = 240, seed: int = 0,
                    people: bool = False, noise: bool = True, depth_holes: bool = False,
                    motion_scale: float = 1.0) -> SceneSequence:
    """Render n frames at 30 Hz with TUM-like intrinsics scaled to width x height."""
    s = width / 640.0
    intr = Intrinsics(525.0 * s, 525.0 * s, 319.5 * s, 239.5 * s, width, height)
    movers = []
    if people:
        movers = [MovingBox(np.array([0.22, 0.8, 0.15]), np.array([-0.6, 0.3, 1.0]), np.array([0.5, 0, 0]), (-1.2, 1.2)),
                  MovingBox(np.array([0.22, 0.8, 0.15]), np.array([0.5, 0.3, 1.6]), np.array([-0.4, 0, 0]), (-1.2, 1.2))]
    room = BoxRoom(seed=seed, people=movers)
    rng = np.random.default_rng(seed + 100)
    poses = handheld_poses(n, seed=seed, scale=motion_scale)
    frames, masks = [], []
    for i, T_wc in enumerate(poses):
        rgb, depth, dyn = room.render(T_wc, intr.K, width, height, t=i / 30.0)
        if noise:
            rgb = np.clip(rgb.astype(np.int16) + rng.normal(0, 2.0, rgb.shape), 0, 255).astype(np.uint8)
            depth = depth + rng.normal(0, 1.0, depth.shape).astype(np.float32) * 0.0015 * depth**2
            depth = np.round(depth * 5000.0) / 5000.0  # TUM's 16-bit quantisation
        if depth_holes:
            hole = np.zeros((height, width), np.uint8)
            for _ in range(6):
                c = tuple(int(x) for x in rng.integers(0, [width, height]))
                cv2.circle(hole, c, int(rng.integers(10, 40) * s), 1, -1)
            depth[hole > 0] = 0.0
        frames.append(Frame(i, i / 30.0, 0, np.ascontiguousarray(rgb), depth.astype(np.float32), intr))
        dil = cv2.dilate(dyn.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        masks.append(Mask(i, dil, (), "external"))
    return SceneSequence(intr, frames, masks, poses)


def ate_rmse_m(gt_T_wc: list[np.ndarray], est_T_wc: list[np.ndarray]) -> float:
    """ATE RMSE (m) after a rigid (Umeyama, no scale) alignment of positions."""
    a = np.array([T[:3, 3] for T in est_T_wc])
    b = np.array([T[:3, 3] for T in gt_T_wc])
    ma, mb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((b - mb).T @ (a - ma))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    err = b - ((a - ma) @ R.T + mb)
    return float(np.sqrt((err**2).sum(1).mean()))
