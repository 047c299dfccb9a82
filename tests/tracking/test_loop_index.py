"""The bag-of-binary-words keyframe index that picks loop candidates."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from rgs_edge.core.geometry import make_T, so3_exp
from rgs_edge.errors import ConfigError, ShapeError
from rgs_edge.tracking.config import FeatureConfig, LoopConfig, TrackerConfig
from rgs_edge.tracking.features import OrbExtractor
from rgs_edge.tracking.local_map import KeyframeData
from rgs_edge.tracking.loop_closing import LoopCloser, loop_candidates
from rgs_edge.tracking.loop_index import KeyframeIndex, bit_positions, descriptor_words
from rgs_edge.tracking.matching import match_bruteforce
from tests.tracking.scene import BoxRoom, handheld_poses


def test_words_of_close_descriptors_mostly_agree():
    rng = np.random.default_rng(0)
    pos = bit_positions(14, 3)
    assert np.unique(pos).size == pos.size and pos.min() >= 0 and pos.max() < 256
    d = rng.integers(0, 256, (500, 32), dtype=np.uint8)
    w = descriptor_words(d, pos)
    assert w.shape == (1500,) and w.min() >= 0 and w.max() < 3 << 14
    assert np.all(w.reshape(500, 3) // (1 << 14) == np.arange(3))  # table t's words in its own range
    bits = np.unpackbits(d, axis=1)
    flip = rng.random(bits.shape) < 0.04  # ~10 of 256 bits: the same corner seen again
    near = descriptor_words(np.packbits(bits ^ flip, axis=1), pos)
    other = descriptor_words(rng.integers(0, 256, (500, 32), dtype=np.uint8), pos)
    assert (near == w).mean() > 0.4 and (other == w).mean() < 0.01
    with pytest.raises(ConfigError):
        bit_positions(16, 17)
    with pytest.raises(ShapeError):
        descriptor_words(d[:, :16], pos)


def test_index_add_remove_and_scores():
    rng = np.random.default_rng(1)
    descs = [rng.integers(0, 256, (400, 32), dtype=np.uint8) for _ in range(5)]
    idx = KeyframeIndex()
    for i, d in enumerate(descs):
        idx.add(10 + i, d)
    assert len(idx) == 5 and 12 in idx
    s = idx.scores(descs[2], np.array([10, 11, 12, 13, 14, 99]))
    assert np.argmax(s) == 2 and s[2] == pytest.approx(1.0) and s[5] == 0.0 and np.all(s[[0, 1, 3, 4]] < 0.1)
    assert list(idx.best(descs[3], np.array([10, 11, 12, 13, 14]), 1)) == [13]
    idx.remove(13)
    assert 13 not in idx and idx.scores(descs[3], np.array([13]))[0] == 0.0
    assert 13 not in idx.best(descs[3], np.array([10, 11, 12, 13, 14]), 5)
    idx.remove(13)  # forgetting twice is harmless


def _orb_views(room, K, poses, w=320, h=240):
    ext = OrbExtractor(FeatureConfig())
    out = []
    for T_wc in poses:
        rgb, depth, _ = room.render(T_wc, K, w, h)
        out.append(ext.extract(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), depth.astype(np.float64), None).desc)
    return out


@pytest.fixture(scope="module")
def out_and_back():
    """A camera path out (40 views) and back along it, 2 cm and 1.5 deg off the way out."""
    K = np.array([[262.5, 0, 159.75], [0, 262.5, 119.75], [0, 0, 1]])
    room = BoxRoom(seed=4)
    out_poses = handheld_poses(120, seed=5, scale=2.0)[::3]
    rng = np.random.default_rng(6)
    back = [T @ make_T(so3_exp(rng.normal(0, np.radians(1.5), 3)), rng.normal(0, 0.02, 3)) for T in out_poses[::-4]]
    return _orb_views(room, K, out_poses), _orb_views(room, K, back), list(range(len(out_poses)))[::-4]


def test_index_candidates_hold_the_loops_brute_force_finds(out_and_back):
    """Coming back along the way out, the few keyframes the index ranks best contain a match
    as good as the best brute-force match over every old keyframe (the loop the subsample
    scheme, matching all of them, would verify)."""
    out_desc, back_desc, truth = out_and_back
    idx = KeyframeIndex()
    for i, d in enumerate(out_desc):
        idx.add(i, d)
    ids = np.arange(len(out_desc))
    ratio = []
    for d, j in zip(back_desc, truth):
        bf = np.array([match_bruteforce(d, o, 0.75, 64)[0].size for o in out_desc])
        chosen = idx.best(d, ids, 4)
        assert chosen.size == 4 and np.min(np.abs(chosen - j)) <= 2  # the place it came back to
        ratio.append(bf[chosen].max() / bf.max())
    assert min(ratio) >= 0.8 and np.mean(ratio) >= 0.95


def _kf(kf_id: int, desc: np.ndarray) -> KeyframeData:
    from rgs_edge.tracking.features import Features

    n = desc.shape[0]
    feats = Features(np.zeros((n, 2)), np.zeros(n, np.int64), np.zeros(n, np.float32), desc, np.zeros(n))
    return KeyframeData(kf_id, kf_id, float(kf_id), np.eye(4), feats, np.full(n, -1, np.int64), np.zeros(0, np.int64))


def _closer(candidates: str, gap: int = 3) -> LoopCloser:
    c = TrackerConfig()
    return LoopCloser(dataclasses.replace(c, loop=dataclasses.replace(c.loop, candidates=candidates, min_kf_gap=gap,
                                                                       every_n_kfs=1)))


def test_loop_candidates_from_the_index_respect_the_gap_and_culled_keyframes(out_and_back):
    out_desc, back_desc, truth = out_and_back
    kfs = [_kf(i, d) for i, d in enumerate(out_desc[:20])]
    lc = _closer("index", gap=3)
    for n in range(1, len(kfs) + 1):
        lc.score_job(kfs[:n])  # every keyframe is indexed as it comes
    assert len(lc.index) == 20
    # a revisit of view 7 arrives as keyframe 20: candidates are old enough and hold view 7
    kfs.append(_kf(20, back_desc[truth.index(7)]))
    job = lc.score_job(kfs)
    assert job is not None and job.cands.size == LoopConfig().verify_candidates
    assert np.all(job.cands <= 17) and np.min(np.abs(job.cands - 7)) <= 2
    # keyframes culled from the map (tombstones in the list, forgotten by the index): never
    # candidates, and the index goes on with the keyframes added after them
    gone = {6, 7, 8}
    for k in gone:
        kfs[k].release()
        lc.forget_keyframe(k)
    assert len(lc.index) == 18
    cands = lc.candidates(kfs)
    assert cands.size == 4 and all(c not in gone and c <= 17 for c in cands)
    kfs.append(_kf(21, out_desc[20]))
    lc.score_job(kfs)
    assert 21 in lc.index and 7 not in lc.index
    # the subsample scheme is the old one, over the keyframes not culled
    assert np.array_equal(_closer("subsample").candidates(kfs[:21]),
                          loop_candidates(np.array([i for i in range(21) if i not in gone]), 20, 3, 40))
