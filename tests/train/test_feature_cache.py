"""train.feature_cache (data.feature_cache_draws): the cached path against the uncached one
for the same keys (labels bit for bit, features to round-off), reuse that changes nothing,
the sampler's fixed draws, and the config's refusals."""

from __future__ import annotations

import pytest
import torch

from testing.presets import tiny_train_config
from train import loop as train_loop
from train.backbones import build_feature_net
from train.config import ConfigError
from train.data import ObjectSampleDataset, collate
from train.feature_cache import FeatureCache
from train.index import StepSampler, build_index
from train.loop import train
from train.memory import NeuralMeshBank

FROZEN = {"optim__encoder_lr_ratio": 0.0}


def _dataset_and_net(cfg):
    index = build_index(cfg.data)
    bank = NeuralMeshBank.create(index.cuboids, cfg.memory.n_vertices, cfg.model.feature_dim,
                                 cfg.memory.clutter_size, cfg.seed)  # fmt: skip
    geometry = {c: (bank[c].vertices.numpy(), bank[c].faces.numpy()) for c in bank.categories}
    ds = ObjectSampleDataset(index, "train", cfg.data, cfg.augment, geometry, bank.categories,
                             train_mode=True)  # fmt: skip
    torch.manual_seed(0)
    net = build_feature_net(cfg.model.backbone, cfg.model.feature_dim,
                            cfg.model.decoder_channels, None).eval()  # fmt: skip
    return index, ds, net


def test_cached_batch_is_the_uncached_batch(tiny_config):
    """For the same keys: the labels are the dataset's own bit for bit, and the features
    through the cached encoder output equal the network on the images (to round-off); a
    second call (all hits) gives the same tensors again."""
    cfg = tiny_config(data__feature_cache_draws=2, **FROZEN)
    index, ds, net = _dataset_and_net(cfg)
    keys = StepSampler(index, 4, 1, 0, 3, cfg.seed, draws=2).batch(0, 0)
    cache = FeatureCache(ds, net, torch.device("cpu"), lambda: torch.autocast("cpu", enabled=False))
    labels, encoded = cache.batch(keys)
    plain = collate([ds[k] for k in keys])
    assert set(labels) == set(plain) - {"image"}
    for name, value in labels.items():
        assert torch.equal(value, plain[name]), name
    with torch.no_grad():
        images = plain["image"].float() / 255.0
        direct = net(net.normalize(images))
        via_cache = net(encoded=encoded)
    assert via_cache.shape == direct.shape
    torch.testing.assert_close(via_cache, direct, rtol=1e-5, atol=1e-5)
    encoded_first = [e.clone() for e in encoded]
    labels2, encoded2 = cache.batch(keys)
    assert cache.stats.encoded == len(set(keys)) and cache.stats.drawn == 2 * len(keys)
    for a, b in zip(encoded_first, encoded2, strict=True):
        assert torch.equal(a, b)
    assert all(torch.equal(labels[k], labels2[k]) for k in labels)


def test_sampler_draws_fix_each_objects_seeds(toy_dataset):
    """draws K: every object is drawn with at most K seeds, the same ones at every step and
    rank; draws 0 keeps a fresh seed per draw."""
    cfg = tiny_train_config(toy_dataset)
    index = build_index(cfg.data)
    seeds: dict[tuple[int, int], set[int]] = {}
    for rank in (0, 1):
        sampler = StepSampler(index, 4, 1, 0, 60, cfg.seed, rank, draws=3)
        for keys in sampler:
            for k in keys:
                seeds.setdefault((k.source, k.index), set()).add(k.seed)
    assert all(len(s) <= 3 for s in seeds.values())
    assert sum(len(s) == 3 for s in seeds.values()) >= len(seeds) // 2  # drawn often enough
    fresh = {k.seed for keys in StepSampler(index, 4, 1, 0, 60, cfg.seed) for k in keys}
    assert len(fresh) == 240  # no two draws share a seed
    # draws 0 is the sampler as it was: the same batches with or without the argument
    assert StepSampler(index, 4, 1, 0, 5, cfg.seed, draws=0).batch(3, 0) == StepSampler(
        index, 4, 1, 0, 5, cfg.seed
    ).batch(3, 0)


class _NoReuse(FeatureCache):
    """The cache forgetting every entry after each batch: each draw loaded and encoded anew."""

    def batch(self, keys):
        out = super().batch(keys)
        self._entries.clear()
        return out


def test_training_with_reuse_equals_training_without(tiny_config, tmp_path, monkeypatch):
    """Six steps over 12 toy objects with 2 draws each (keys repeat): the weights, memory and
    losses of the run that reuses its entries equal those of a run that loads and encodes
    every draw again (to round-off of the batches' arithmetic)."""
    cfg = tiny_config(data__feature_cache_draws=2, optim__max_steps=6, optim__batch_size=4,
                      **FROZEN)  # fmt: skip
    reused = train(cfg, tmp_path / "reuse", progress=False)
    monkeypatch.setattr(train_loop, "FeatureCache", _NoReuse)
    fresh = train(cfg, tmp_path / "fresh", progress=False)
    for a, b in ((reused.model.state_dict(), fresh.model.state_dict()),
                 (reused.bank.state_dict(), fresh.bank.state_dict())):  # fmt: skip
        assert a.keys() == b.keys()
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-5, msg=k)
    # the encoder is frozen: its weights are the initial ones in both
    assert not any(p.requires_grad for p in reused.model.encoder.parameters())


def test_cached_training_is_deterministic(tiny_config, tmp_path, capsys):
    cfg = tiny_config(data__feature_cache_draws=2, optim__max_steps=4, optim__batch_size=4,
                      **FROZEN)  # fmt: skip
    a = train(cfg, tmp_path / "a", progress=False)
    b = train(cfg, tmp_path / "b", progress=False)
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k
    err = capsys.readouterr().err
    assert "feature cache:" in err and "of 16 drawn loaded and encoded" in err


def test_cached_training_validates_with_a_loader_worker(tiny_config, tmp_path):
    """data.workers 1: training loads in this process (the cache), and validation then loads
    here too instead of forking a worker (which hung after this process ran OpenCV)."""
    cfg = tiny_config(data__feature_cache_draws=2, data__workers=1, optim__max_steps=2,
                      val_every=1, **FROZEN)  # fmt: skip
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.step == 2 and "acc" in result.val


def test_cache_needs_a_frozen_encoder(tiny_config):
    cfg = tiny_config(data__feature_cache_draws=4, optim__encoder_lr_ratio=0.1)
    with pytest.raises(ConfigError, match=r"data.feature_cache_draws.*encoder_lr_ratio 0"):
        cfg.validate()
    with pytest.raises(ConfigError, match="data.feature_cache_draws: expected an integer >= 0"):
        tiny_config(data__feature_cache_draws=-1, **FROZEN).validate()
