"""GaussianMapper: fits a tiny scene, respects budgets and caps, interrupt, dynamic masks, save."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
import torch

from rgs_edge.core.types import Intrinsics, Mask
from rgs_edge.mapping.base import Mapper
from rgs_edge.mapping.config import BudgetConfig, DensifyConfig, MapperConfig
from rgs_edge.mapping.export import load_ply
from rgs_edge.mapping.losses import psnr
from rgs_edge.mapping.mapper import GaussianMapper
from rgs_edge.mapping.camera import Camera
from rgs_edge.mapping.rasterizer import rasterize
from tests.mapping.scenes import orbit_poses, render_frames, wall_scene

INTR = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)


@pytest.fixture(scope="module")
def frames():
    return render_frames(wall_scene(400), orbit_poses(8), INTR)


def _cfg(**kw) -> MapperConfig:
    base = dict(resolution_scale=1.0, holdout_every=0, tile_size=4,
                budget=BudgetConfig(time_s=60.0, iterations=40, min_iterations=5))
    base.update(kw)
    return MapperConfig(**base)


def _render_psnr(m: GaussianMapper, kf) -> float:
    cam = Camera.from_numpy(kf.pose.T_cw, m.intr)
    with torch.no_grad():
        out = rasterize(m.gaussians(), cam, m.raster)
    return psnr(out.rgb.clamp(0, 1), torch.from_numpy(np.array(kf.frame.rgb)).float() / 255.0)


def test_is_a_mapper():
    assert isinstance(GaussianMapper(_cfg()), Mapper)


def test_fits_held_out_views_of_a_tiny_scene(frames):
    m = GaussianMapper(_cfg())
    for kf in frames[1::2]:
        m.insert_keyframe(kf)
        st = m.refine(60.0)
        assert st.iterations == 40 and st.n_gaussians == len(m.opt) and np.isfinite(st.loss)
    held_out = [_render_psnr(m, kf) for kf in frames[0::2]]
    assert min(held_out) > 25.0, held_out


def test_iteration_budget_and_gaussian_cap(frames):
    cap = 150
    cfg = _cfg(budget=BudgetConfig(time_s=60.0, iterations=7, min_iterations=2, max_gaussians=cap),
               densify=DensifyConfig(every=5, start_after=0, grad_threshold=0.0))
    m = GaussianMapper(cfg)
    for kf in frames[:4]:
        m.insert_keyframe(kf)
        assert len(m.opt) <= cap
        # Slices shorter than an iteration still run one each; then the keyframe's 7 are spent.
        total = sum(m.refine(0.0).iterations for _ in range(12))
        assert total == 7
        assert len(m.opt) <= cap
    assert len(m.opt) > 0.8 * cap  # the cap binds: densification with threshold 0 fills it


def test_time_budget_zero_runs_no_iteration(frames):
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=0.0, iterations=10, min_iterations=0)))
    m.insert_keyframe(frames[0])
    assert m.refine(1.0).iterations == 0
    assert m.accepts_keyframes()


def test_interrupt_after_min_iterations_from_another_thread(frames):
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=40, min_iterations=3)))
    m.insert_keyframe(frames[0])
    assert not m.accepts_keyframes()
    t = threading.Thread(target=m.interrupt)
    t.start()
    t.join()
    st = m.refine(60.0)
    assert st.interrupted and st.iterations == 3  # min iterations first, then the interrupt wins
    assert m.accepts_keyframes()
    m.insert_keyframe(frames[1])  # clears the request
    assert m.refine(60.0).iterations == 40


def test_idle_refine_waits_for_interrupt_without_work(frames):
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=2, min_iterations=1)))
    m.insert_keyframe(frames[0])
    m.refine(60.0)
    threading.Timer(0.05, m.interrupt).start()
    st = m.refine(30.0)  # would wait 30 s without the interrupt
    assert st.iterations == 0 and st.interrupted


def test_dynamic_pixels_are_not_mapped(frames):
    box = (10, 6, 22, 18)
    kfs = render_frames(wall_scene(400), orbit_poses(8), INTR, dynamic_box=box)
    m = GaussianMapper(_cfg())
    for kf in kfs[1::2]:
        m.insert_keyframe(kf)
        m.refine(60.0)
    clean = frames[0]
    cam = Camera.from_numpy(clean.pose.T_cw, m.intr)
    with torch.no_grad():
        out = rasterize(m.gaussians(), cam, m.raster)
    rgb = out.rgb.clamp(0, 1).numpy()
    x0, y0, x1, y1 = box
    # Magenta (high R and B, no G) would be a ghost of the 'person'.
    patch = rgb[y0:y1, x0:x1]
    magenta = (patch[..., 0] > 0.8) & (patch[..., 2] > 0.8) & (patch[..., 1] < 0.2)
    assert magenta.mean() < 0.02
    # No Gaussian at the person's depth (1 m) in front of the wall (>= 1.2 m).
    assert float(m.gaussians().means[:, 2].min()) > 1.1


def test_holdout_frames_are_never_trained_on(frames):
    m = GaussianMapper(_cfg(holdout_every=2))
    for kf in frames[:4]:
        m.insert_keyframe(kf)
        m.refine(0.0)
    assert sorted(v.frame_id for v in m.views) == [1, 3]
    assert m.skipped_holdout == 2


def test_save_writes_ply_and_keyframe_list(tmp_path, frames):
    m = GaussianMapper(_cfg(checkpoint_every_kf=2), out_dir=tmp_path)
    m.insert_keyframe(frames[0])
    m.refine(60.0)
    assert not (tmp_path / "map.ply").exists()
    m.insert_keyframe(frames[1])  # second keyframe: checkpoint
    assert (tmp_path / "map.ply").exists()
    m.refine(60.0)
    m.save(tmp_path / "map.ply")
    g = load_ply(tmp_path / "map.ply")
    assert len(g) == len(m.opt)
    torch.testing.assert_close(g.means, m.gaussians().means, atol=0, rtol=0)
    lines = (tmp_path / "map.keyframes.txt").read_text().splitlines()
    assert [ln.split()[1] for ln in lines[1:]] == ["0", "1"]


def test_memory_cap_limits_the_gaussian_count(frames):
    cap_mb = 0.03
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=5, min_iterations=1, max_memory_mb=cap_mb)))
    unlimited = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=5, min_iterations=1)))
    for mapper in (m, unlimited):
        for kf in frames[:3]:
            mapper.insert_keyframe(kf)
            mapper.refine(0.0)
    assert 0 < len(m.opt) < len(unlimited.opt)
    gaussian_mb = len(m.opt) * m._bytes_per_gaussian() / 2**20
    assert gaussian_mb <= cap_mb


def test_keyframe_store_is_bounded(frames):
    m = GaussianMapper(_cfg(window_size=2, budget=BudgetConfig(time_s=60.0, iterations=2, min_iterations=1,
                                                                max_keyframes=3)))
    for kf in frames:
        m.insert_keyframe(kf)
        m.refine(0.0)
    assert len(m.views) == 3
    assert [v.frame_id for v in m.views][-2:] == [6, 7]  # the window is always kept


def test_keyframe_store_is_bounded_in_bytes_too(frames):
    one = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=1, min_iterations=1)))
    one.insert_keyframe(frames[0])
    per_mb = one.views[0].nbytes / 2**20
    m = GaussianMapper(_cfg(window_size=2, budget=BudgetConfig(time_s=60.0, iterations=2, min_iterations=1,
                                                                max_keyframes_mb=3.5 * per_mb)))
    for kf in frames:
        m.insert_keyframe(kf)
        m.refine(0.0)
        assert sum(v.nbytes for v in m.views) <= 3.5 * per_mb * 2**20
    assert len(m.views) == 3 and [v.frame_id for v in m.views][-2:] == [6, 7]
    # a cap below the window keeps the window: the newest keyframes are never dropped
    tight = GaussianMapper(_cfg(window_size=2, budget=BudgetConfig(time_s=60.0, iterations=2, min_iterations=1,
                                                                    max_keyframes_mb=0.5 * per_mb)))
    for kf in frames:
        tight.insert_keyframe(kf)
        tight.refine(0.0)
    assert [v.frame_id for v in tight.views] == [6, 7]


def test_accepts_keyframes_once_the_budget_cannot_fit_an_iteration(frames):
    # Regression: a keyframe whose time budget is too small for its minimum iterations must
    # not refuse keyframes forever while refine() does nothing.
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=40, min_iterations=30)))
    m.insert_keyframe(frames[0])
    m.refine(0.0)
    assert not m.accepts_keyframes()
    m._kf_spent_s = 60.0 - 1e-6  # as if the keyframe's time were spent with 1 iteration done
    assert m.refine(0.0).iterations == 0
    assert m.accepts_keyframes()


def _restored_badly(kf, box):
    """kf with `box` flagged dynamic and 'restored' as flat magenta (a wrong inpainting guess)."""
    x0, y0, x1, y1 = box
    dyn = np.zeros(kf.frame.rgb.shape[:2], bool)
    dyn[y0:y1, x0:x1] = True
    restored = np.array(kf.frame.rgb, copy=True)
    restored[y0:y1, x0:x1] = (255, 0, 255)
    return dataclasses.replace(kf, mask=Mask(kf.kf_id, dyn, (), "external"), rgb_restored=restored)


def test_downscale_keyframe_weights_restored_pixels(frames):
    from rgs_edge.mapping.mapper import downscale_keyframe

    kf = _restored_badly(frames[0], (8, 4, 16, 12))
    rgb, depth, weight, dyn = downscale_keyframe(kf, INTR, 0.25)
    assert dyn[4:12, 8:16].all() and dyn.sum() == 64
    assert (weight[dyn] == 0.25).all() and (weight[~dyn] == 1.0).all()
    assert (depth[dyn] == 0).all() and (rgb[dyn] == (255, 0, 255)).all()
    kf_plain = dataclasses.replace(kf, rgb_restored=None)
    assert (downscale_keyframe(kf_plain, INTR, 0.25)[2][dyn] == 0.0).all()  # not restored: out of the loss
    assert downscale_keyframe(frames[0], INTR, 0.25)[2] is None  # nothing dynamic: weight 1 everywhere


def test_observed_pixels_outweigh_restored_guesses(frames):
    # A static patch falsely flagged and badly restored in half the keyframes, observed in the
    # other half: with a low restored weight the map shows what was observed.
    box = (10, 6, 22, 18)
    kfs = [(_restored_badly(kf, box) if i % 2 else kf) for i, kf in enumerate(frames[1:7])]
    err = {}
    for w in (0.1, 1.0):
        m = GaussianMapper(_cfg(restored_weight=w))
        for kf in kfs:
            m.insert_keyframe(kf)
            m.refine(60.0)
        x0, y0, x1, y1 = box
        cam = Camera.from_numpy(frames[0].pose.T_cw, m.intr)
        with torch.no_grad():
            out = rasterize(m.gaussians(), cam, m.raster)
        real = torch.from_numpy(np.array(frames[0].frame.rgb)).float() / 255.0
        err[w] = float((out.rgb.clamp(0, 1) - real)[y0 + 2:y1 - 2, x0 + 2:x1 - 2].abs().mean())
    assert err[0.1] < 0.7 * err[1.0], err


def test_each_optimisation_step_is_a_span(frames):
    from rgs_edge.core import spans

    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=6, min_iterations=1)))
    spans.begin()
    try:
        m.insert_keyframe(frames[0])
        st = m.refine(60.0)
        steps = [s for s in spans.take() if s.name == "mapper.step"]
    finally:
        spans.end()
    assert st.iterations == 6 and len(steps) == 6
    assert all(s.t_end_ns > s.t_start_ns and s.cpu_ns >= 0 for s in steps)


@pytest.mark.parametrize("backend", ["torch", "cpu"])
def test_both_cpu_backends_fit_the_scene(frames, backend):
    m = GaussianMapper(_cfg(backend=backend, budget=BudgetConfig(time_s=60.0, iterations=30, min_iterations=5)))
    assert m.raster.backend == backend
    for kf in frames[1::2]:
        m.insert_keyframe(kf)
        m.refine(60.0)
    assert min(_render_psnr(m, kf) for kf in frames[0::2]) > 22.0


def test_one_slow_iteration_does_not_stop_later_keyframes(frames):
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=5.0, iterations=3, min_iterations=1)))
    m.insert_keyframe(frames[0])
    m._recent_iter_s.append(1e3)  # as if an iteration had taken longer than the keyframe cap
    assert m.accepts_keyframes() is False or m.refine(5.0).iterations >= 1
    m.insert_keyframe(frames[1])
    assert m.refine(5.0).iterations >= 1  # the fresh estimate lets the keyframe go on


@pytest.mark.parametrize("clock", ["wall", "thread"])
def test_time_budget_clock(frames, monkeypatch, clock):
    """On the thread clock a keyframe's time budget counts the mapper thread's CPU time only:
    time the thread spends waiting (here a sleep inside each step, as a loaded CPU's other
    threads would take) does not use it up. On the wall clock it does."""
    import time as _time

    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=0.3, iterations=12, min_iterations=1, clock=clock)))
    step = m.step

    def slow_step():
        _time.sleep(0.05)
        return step()

    monkeypatch.setattr(m, "step", slow_step)
    m.insert_keyframe(frames[0])
    n = 0
    while (k := m.refine(0.0).iterations) > 0:
        n += k
    cpu_per_step_s = m._kf_spent_s / max(n, 1)
    if clock == "wall":
        assert n <= 6  # 0.3 s of wall time holds at most six 50 ms sleeps
    else:
        assert n > 6 and cpu_per_step_s < 0.05


@pytest.mark.parametrize("fraction", [0.0, 0.25])
def test_at_the_cap_a_keyframe_evicts_the_least_opaque_to_seed(frames, fraction):
    cap = 150
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=2, min_iterations=1, max_gaussians=cap,
                                                evict_fraction=fraction)))
    m.insert_keyframe(frames[0])
    assert len(m.opt) == cap
    op = m.opt.params["logit_opacities"].detach().clone()
    op[:10] = -8.0  # the ten least opaque
    m.opt.set_values("logit_opacities", op)
    view = m.views[-1]
    need = torch.ones_like(view.depth_m, dtype=torch.bool)
    m._evict_for_seeds(need, view.depth_m)
    if fraction == 0.0:
        assert len(m.opt) == cap and m.evicted == 0
    else:
        assert m.evicted == int(0.25 * cap) and len(m.opt) == cap - m.evicted
        assert len(m.stats.grad_sum) == len(m.opt)
        # the ten transparent ones went first
        assert float(torch.sigmoid(m.opt.params["logit_opacities"].detach()).min()) > float(torch.sigmoid(
            torch.tensor(-8.0)))
        m.insert_keyframe(frames[4])  # seeds into the room made, never past the cap
        assert len(m.opt) <= cap


@pytest.mark.parametrize("final_s", [0.0, 0.5])
def test_finish_refines_over_every_keyframe_for_final_time(frames, final_s):
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=1, min_iterations=1, final_time_s=final_s,
                                                clock="thread")))
    for kf in frames[:3]:
        m.insert_keyframe(kf)
        m.refine(0.0)
    before = float(np.mean([_render_psnr(m, kf) for kf in frames[:3]]))
    it0 = m.total_iterations
    m.finish()
    if final_s == 0.0:
        assert m.final_iterations == 0 and m.total_iterations == it0
        return
    assert m.final_iterations > 0 and m.total_iterations == it0 + m.final_iterations
    assert float(np.mean([_render_psnr(m, kf) for kf in frames[:3]])) > before


def test_interrupt_ends_the_final_pass(frames):
    m = GaussianMapper(_cfg(budget=BudgetConfig(time_s=60.0, iterations=1, min_iterations=1, final_time_s=600.0)))
    m.insert_keyframe(frames[0])
    done = threading.Event()

    def keep_interrupting():
        while not done.wait(0.3):
            if m.final_iterations > 0:
                m.interrupt()

    t = threading.Thread(target=keep_interrupting)
    t.start()
    try:
        m.finish()  # would run for ten minutes without the interrupt
    finally:
        done.set()
        t.join()
    assert m.final_iterations > 0
