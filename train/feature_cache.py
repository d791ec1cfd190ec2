"""The frozen encoder's features of each training sample, computed once and reused
(`data.feature_cache_draws` K > 0).

Why: with `optim.encoder_lr_ratio 0` the encoder never changes, yet a training step spends about
half of the network's CPU time in its forward pass (docs/performance.md, "A training step by
part"), and the loader about 31 ms of a core per sample, every time a sample is drawn. Steps,
not scenes, are what the demo recipe lacks (docs/results.md, "Data or steps?"). So with K > 0
each training object is drawn under one of K fixed augmentations (train.index.StepSampler: the
sample's seed is one of the object's K seeds), and the first time a (object, draw) key is drawn
this cache loads it (ObjectSampleDataset, in this process), runs the encoder on it and keeps the
encoder's three feature maps and the sample's labels; every later draw of the key reuses them
and neither loads nor encodes. The price is the augmentation's variety: at most K looks of each
object instead of a new one per draw.

Exactness: the labels of a cached sample are the dataset's own for its key (the same seed, the
same code path), bit for bit; its features are the encoder's output for the same image,
computed in a batch of other uncached samples (the same up to the round-off of a batch's
arithmetic, and the same dtype: float32, or the autocast dtype with optim.amp).

A resumed run (`c2f train --resume`) starts with an empty cache and computes the entries again
from the same keys: the same run as an uninterrupted one up to that round-off, not bit for bit
(without the cache a resume is exact).

Memory: one entry per distinct key drawn, at most (training objects x K); an EfficientNet-Lite0
entry at 192 x 256 holds 67,584 floats (strides 8, 16, 32: 40 x 24 x 32 + 112 x 12 x 16 + 320
x 6 x 8), 270 KB in float32, plus its labels (a few KB). Entries live in CPU memory and go to
the training device per batch. Under torchrun each rank keeps the keys it draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from train.data import ObjectSampleDataset, collate, network_images
from train.index import SampleKey


@dataclass
class CacheStats:
    """What the cache did: keys drawn, loaded and encoded (misses), entries held, bytes."""

    drawn: int = 0
    encoded: int = 0
    entries: int = 0
    nbytes: int = 0


class FeatureCache:
    """Encoder features and labels per SampleKey (module docstring).

    batch(keys) -> (labels, encoded): labels = train.data.collate of the samples without their
    images (category, K, cam_from_obj, uv, visible, bg_uv, bg_valid); encoded = the encoder's
    [(B, C8, H/8, W/8), (B, C16, H/16, W/16), (B, C32, H/32, W/32)] on `device`, the batch's
    samples in the order of keys.
    """

    def __init__(
        self, dataset: ObjectSampleDataset, net, device: torch.device, autocast, encoder=None
    ) -> None:
        """dataset: the training samples (train mode); net: the FeatureNet (its frozen
        encoder, `normalize` and `encode`); autocast: a callable returning the context the
        encoder runs in (the training step's autocast); encoder: what encodes the normalised
        images instead of `net.encode` (the training loop's folded copy of the frozen encoder,
        train.backbones.fold), or None."""
        self.dataset, self.net, self.device, self.autocast = dataset, net, device, autocast
        self.encode = net.encode if encoder is None else encoder
        self._entries: dict[SampleKey, tuple[dict, list[torch.Tensor]]] = {}
        self.stats = CacheStats()

    def batch(self, keys: list[SampleKey]) -> tuple[dict[str, torch.Tensor], list[torch.Tensor]]:
        missing = [k for k in dict.fromkeys(keys) if k not in self._entries]
        if missing:
            self._encode(missing)
        self.stats.drawn += len(keys)
        entries = [self._entries[k] for k in keys]
        labels = collate([e[0] for e in entries])
        # channels_last, as the encoder gives them in the uncached path (the decoder's forward
        # and backward on NCHW maps: 0.134-0.136 s against 0.120-0.135 s, batch 8, 192 x 256,
        # measured beside another run).
        encoded = [
            torch.stack([e[1][level] for e in entries])
            .to(self.device, non_blocking=True)
            .contiguous(memory_format=torch.channels_last)
            for level in range(len(entries[0][1]))
        ]
        return labels, encoded

    @torch.no_grad()
    def _encode(self, keys: list[SampleKey]) -> None:
        samples = [self.dataset[k] for k in keys]
        images = network_images(torch.stack([s.pop("image") for s in samples]), self.device)
        with self.autocast():
            encoded = list(self.encode(self.net.normalize(images)))
        for i, (key, sample) in enumerate(zip(keys, samples, strict=True)):
            maps = [f[i].to("cpu", copy=True).contiguous() for f in encoded]  # no_grad: no graph
            self._entries[key] = (sample, maps)
            self.stats.nbytes += sum(m.numel() * m.element_size() for m in maps)
        self.stats.encoded += len(keys)
        self.stats.entries = len(self._entries)
