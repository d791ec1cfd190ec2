"""train.decoded_cache and its use by ObjectSampleDataset: samples with the cache equal those
without it bit for bit, at every draw; the LRU keeps its byte budget, "no file" and copies."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from train.data import ObjectSampleDataset
from train.decoded_cache import DecodedCache
from train.index import SampleKey, build_index
from train.memory import NeuralMeshBank


def test_cache_reads_once_returns_copies_and_keeps_missing_files():
    cache = DecodedCache(10_000)
    reads = []

    def read(value):
        def f():
            reads.append(value)
            return None if value is None else np.full(100, value, np.uint8)

        return f

    a = cache.get("a", read(1))
    a[:] = 9  # a caller writing into what it got changes nothing kept
    again = cache.get("a", read(2))
    assert reads == [1] and (again == 1).all()
    again[:] = 7
    assert (cache.get("a", read(3)) == 1).all()
    assert cache.get("none", read(None)) is None
    assert cache.get("none", read(None)) is None
    assert reads == [1, None]
    assert (cache.hits, cache.misses, len(cache), cache.nbytes) == (3, 2, 2, 100)


def test_cache_evicts_least_recently_used_past_its_budget():
    cache = DecodedCache(250)
    reads = []

    def read(key):
        def f():
            reads.append(key)
            return np.zeros(100, np.uint8)

        return f

    for key in ("a", "b"):
        cache.get(key, read(key))
    cache.get("a", read("a"))  # a is now the most recent
    cache.get("c", read("c"))  # 300 bytes: b goes
    assert cache.nbytes == 200 and len(cache) == 2
    cache.get("a", read("a"))
    cache.get("b", read("b"))
    assert reads == ["a", "b", "c", "b"]
    big = cache.get("big", lambda: np.zeros(1000, np.uint8))  # over the budget: not kept
    assert big.shape == (1000,) and "big" not in cache._entries
    nothing = DecodedCache(0)
    nothing.get("a", read("x"))
    nothing.get("a", read("x"))
    assert reads[-2:] == ["x", "x"] and len(nothing) == 0
    with pytest.raises(ValueError, match="max_bytes"):
        DecodedCache(-1)


def _dataset(cfg):
    index = build_index(cfg.data)
    bank = NeuralMeshBank.create(index.cuboids, cfg.memory.n_vertices, 8, 4, 0)
    geom = {c: (bank[c].vertices.numpy(), bank[c].faces.numpy()) for c in bank.categories}
    return ObjectSampleDataset(index, "train", cfg.data, cfg.augment, geom, bank.categories, True)


def test_samples_with_the_cache_equal_samples_without_it(tiny_config):
    """Every op of the transfer augmentations on (background replacement reads the masks of
    every object; cut-out writes into the visible mask), each key drawn twice: once from the
    files, once from the cache."""
    cfg = tiny_config(
        augment__background_p=1.0,
        augment__erase_p=1.0,
        augment__noise_p=1.0,
        augment__blur_p=1.0,
        augment__jpeg_p=1.0,
    )
    cached = _dataset(cfg)
    cfg.data.decoded_cache_mb = 0
    plain = _dataset(cfg)
    n = min(len(cached), 6)
    keys = [SampleKey(0, i, 10 + i) for i in range(n)] * 2
    for key in keys:
        a, b = cached[key], plain[key]
        assert a.keys() == b.keys()
        for k in a:
            assert torch.equal(torch.as_tensor(a[k]), torch.as_tensor(b[k])), (key, k)
    assert cached._decoded.hits > 0 and len(plain._decoded) == 0
