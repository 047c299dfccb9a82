"""A keyframe index for loop candidates: bags of binary words without a trained vocabulary.

Each ORB descriptor (256 bits) is hashed to `tables` words, each the value of `bits` fixed bit
positions (disjoint per table, the same in every scene and every run): bit sampling is the
locality-sensitive hash of Hamming space, so two descriptors of the same corner (a few tens of
bits apart) share a word in some table far more often than two unrelated ones. A keyframe is its
word histogram; the similarity of two keyframes is the cosine of their tf-idf vectors, idf over
the keyframes indexed so far (words every keyframe has, from the descriptor bits' biases and
repeated texture, weigh nothing). Scoring every old keyframe is one sparse product, so loop
detection brute-force matches only the few best instead of a fixed subsample of all.

Pure data structure; the owner (LoopCloser, tracker thread) adds keyframes and queries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix

from rgs_edge.core.checks import check_array
from rgs_edge.errors import ConfigError


def bit_positions(bits: int, tables: int, seed: int = 0) -> np.ndarray:
    """(tables, bits) distinct descriptor bit indices in [0, 256): fixed for a (bits, tables)."""
    if bits < 1 or tables < 1 or bits * tables > 256:
        raise ConfigError(f"loop index: need 1 <= bits, 1 <= tables and bits * tables <= 256, got {bits} x {tables}")
    return np.random.default_rng(seed).permutation(256)[: bits * tables].reshape(tables, bits)


def descriptor_words(desc: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Words of ORB descriptors desc (N,32) uint8 -> (N * tables,) int64 word ids in
    [0, tables * 2**bits): table t's word is offset by t * 2**bits."""
    desc = check_array("loop index descriptors", desc, (None, 32), np.uint8)
    tables, bits = positions.shape
    b = np.unpackbits(desc, axis=1)[:, positions.ravel()].reshape(-1, tables, bits).astype(np.int64)
    w = b @ (1 << np.arange(bits, dtype=np.int64))  # (N, tables)
    return (w + (np.arange(tables, dtype=np.int64) << bits)).ravel()


@dataclass(frozen=True, slots=True)
class _Entry:
    words: np.ndarray  # (U,) distinct word ids, sorted
    counts: np.ndarray  # (U,) occurrences


class KeyframeIndex:
    """Word histograms of keyframes by kf_id, and the number of keyframes holding each word."""

    def __init__(self, bits: int = 14, tables: int = 3):
        self.positions = bit_positions(bits, tables)
        self.n_words = tables << bits
        self._entries: dict[int, _Entry] = {}
        self._df = np.zeros(self.n_words, np.int64)  # keyframes holding each word

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, kf_id: int) -> bool:
        return kf_id in self._entries

    def add(self, kf_id: int, desc: np.ndarray) -> None:
        """Index keyframe kf_id by its descriptors desc (N,32) uint8 (again: replaced)."""
        self.remove(kf_id)
        words, counts = np.unique(descriptor_words(desc, self.positions), return_counts=True)
        self._entries[kf_id] = _Entry(words, counts)
        self._df[words] += 1

    def remove(self, kf_id: int) -> None:
        """Forget keyframe kf_id (a culled keyframe); nothing if it is not indexed."""
        e = self._entries.pop(kf_id, None)
        if e is not None:
            self._df[e.words] -= 1

    def scores(self, desc: np.ndarray, kf_ids: np.ndarray) -> np.ndarray:
        """Cosine similarity (len(kf_ids),) in [0, 1] of descriptors desc (N,32) to each of the
        indexed keyframes kf_ids (an id not indexed scores 0)."""
        kf_ids = np.asarray(kf_ids, np.int64)
        out = np.zeros(kf_ids.size)
        rows = [(i, self._entries[int(k)]) for i, k in enumerate(kf_ids) if int(k) in self._entries]
        if not rows or desc.shape[0] == 0:
            return out
        n_docs = max(len(self._entries), 1)
        idf = np.log((n_docs + 1.0) / (self._df + 1.0))  # >= 0; 0 for a word every keyframe holds
        q_words, q_counts = np.unique(descriptor_words(desc, self.positions), return_counts=True)
        q = np.zeros(self.n_words)
        q[q_words] = q_counts * idf[q_words]
        q_norm = np.linalg.norm(q)
        if q_norm == 0:
            return out
        indptr = np.cumsum([0] + [e.words.size for _, e in rows])
        words = np.concatenate([e.words for _, e in rows])
        vals = np.concatenate([e.counts for _, e in rows]) * idf[words]
        m = csr_matrix((vals, words, indptr), shape=(len(rows), self.n_words))
        norms = np.sqrt(np.asarray(m.multiply(m).sum(axis=1)).ravel())
        dots = m @ q
        out[[i for i, _ in rows]] = np.where(norms > 0, dots / np.maximum(norms, 1e-300) / q_norm, 0.0)
        return out

    def best(self, desc: np.ndarray, kf_ids: np.ndarray, k: int) -> np.ndarray:
        """The (up to) k of kf_ids most similar to desc, best first (ties: the older first)."""
        kf_ids = np.asarray(kf_ids, np.int64)
        if kf_ids.size == 0 or k < 1:
            return np.zeros(0, np.int64)
        s = self.scores(desc, kf_ids)
        order = np.lexsort((kf_ids, -s))[:k]
        return kf_ids[order[s[order] > 0]]
