"""augment.crop_size (train.data): a cropped sample is exactly a window of the same sample
uncropped (pixels, K, vertex pixels and visibility), placed around the target as documented;
bad sizes are refused naming the key; a cropped run trains."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from train.config import ConfigError
from train.data import ObjectSampleDataset
from train.index import SampleKey, build_index
from train.loop import train
from train.memory import NeuralMeshBank

NO_JITTER = {"brightness": 0.0, "contrast": 0.0, "saturation": 0.0, "hue": 0.0}
CROP = [32, 64]  # (h, w) inside the tiny preset's 64 x 96 canvas


def _dataset(cfg) -> ObjectSampleDataset:
    index = build_index(cfg.data)
    bank = NeuralMeshBank.create(index.cuboids, cfg.memory.n_vertices, 8, 4, 0)
    geom = {c: (bank[c].vertices.numpy(), bank[c].faces.numpy()) for c in bank.categories}
    return ObjectSampleDataset(index, "train", cfg.data, cfg.augment, geom, bank.categories, True)


def _pair(tiny_config, **crop):
    """(uncropped, cropped) datasets, the same augmentation otherwise (no colour jitter, whose
    contrast depends on the whole image's mean)."""
    aug = {f"augment__{k}": v for k, v in NO_JITTER.items()}
    off = _dataset(tiny_config(**aug))
    on = _dataset(tiny_config(**aug, augment__crop_size=list(CROP), **crop))
    return off, on


def _window(a: dict, b: dict) -> tuple[int, int]:
    """(x0, y0) of b's window in a's canvas, from the principal points (cx' = cx - x0)."""
    d = a["K"][:2, 2] - b["K"][:2, 2]
    x0, y0 = (float(v) for v in d)
    assert x0 == round(x0) and y0 == round(y0)
    return int(x0), int(y0)


def test_a_cropped_sample_is_a_window_of_the_uncropped_one(tiny_config):
    off, on = _pair(tiny_config)
    h, w = CROP
    n = min(len(off), 6)
    for i in range(n):
        key = SampleKey(0, i, 30 + i)
        a, b = off[key], on[key]
        assert tuple(b["image"].shape) == (3, h, w)
        assert torch.equal(a["cam_from_obj"], b["cam_from_obj"])
        assert torch.equal(a["K"][:, :2], b["K"][:, :2]) and torch.equal(a["K"][2], b["K"][2])
        x0, y0 = _window(a, b)
        # pixels: the canvas' where the window lies on it (textures elsewhere)
        H, W = a["image"].shape[1:]
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
        assert xa < xb and ya < yb, (key, x0, y0)
        assert torch.equal(
            b["image"][:, ya - y0 : yb - y0, xa - x0 : xb - x0], a["image"][:, ya:yb, xa:xb]
        )
        # vertex pixels shifted by the window; visible = visible before and inside it
        shift = torch.tensor([x0, y0], dtype=torch.float32)
        assert torch.allclose(b["uv"], a["uv"] - shift, atol=1e-4)
        assert not (b["visible"] & ~a["visible"]).any()
        u, v = b["uv"][:, 0], b["uv"][:, 1]
        inner = (u >= 1) & (u <= w - 2) & (v >= 1) & (v <= h - 2)
        assert torch.equal(b["visible"][inner], a["visible"][inner])
        assert b["visible"].any()
        # background samples inside the window
        bg = b["bg_uv"][b["bg_valid"]]
        assert ((bg >= 0) & (bg < torch.tensor([w, h]))).all()


def test_without_jitter_the_window_is_centred_on_the_targets_box(tiny_config):
    off, on = _pair(tiny_config, augment__crop_jitter=0.0)
    h, w = CROP
    for i in range(min(len(off), 4)):
        key = SampleKey(0, i, 50 + i)
        # the target's full mask in the uncropped canvas: the loaded image through the same ops
        rng = np.random.default_rng(key.seed)
        img = off._augment(off._fit_canvas(off._load(0, off.refs(0)[i]), rng), rng)
        ys, xs = np.nonzero(img.masks[0])
        cx, cy = (xs.min() + xs.max()) / 2.0, (ys.min() + ys.max()) / 2.0
        x0, y0 = _window(off[key], on[key])
        assert (x0, y0) == (round(cx - (w - 1) / 2.0), round(cy - (h - 1) / 2.0)), key


def test_jitter_moves_the_window_within_its_share(tiny_config):
    _, still = _pair(tiny_config, augment__crop_jitter=0.0)
    _, moved = _pair(tiny_config, augment__crop_jitter=0.25)
    h, w = CROP
    shifts = []
    for i in range(12):
        key = SampleKey(0, i % len(still), 70 + i)
        a, b = still[key], moved[key]
        dx, dy = (float(v) for v in a["K"][:2, 2] - b["K"][:2, 2])
        assert abs(dx) <= 0.25 * w + 1 and abs(dy) <= 0.25 * h + 1
        shifts.append((dx, dy))
    assert len(set(shifts)) > 1  # it does move


@pytest.mark.parametrize("size", [[30, 64], [32], [96, 64], [32, 128], [0, 32]])
def test_bad_crop_sizes_are_refused_naming_the_key(tiny_config, size):
    cfg = tiny_config(augment__crop_size=size)
    with pytest.raises(ConfigError, match=r"augment\.crop_size"):
        cfg.validate()


def test_bad_crop_jitter_is_refused(tiny_config):
    cfg = tiny_config(augment__crop_size=list(CROP), augment__crop_jitter=0.7)
    with pytest.raises(ConfigError, match=r"augment\.crop_jitter"):
        cfg.validate()


def test_a_cropped_run_learns(tiny_config, tmp_path):
    """30 steps on windows half the canvas: the loss falls as in the uncropped run's test
    (tests/train/test_train.py)."""
    cfg = tiny_config(optim__max_steps=30, checkpoint_every=0, augment__crop_size=list(CROP))
    train(cfg, tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        losses = [float(r["loss"]) for r in csv.DictReader(f) if r["loss"]]
    assert len(losses) == 30
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < first - 0.3, (first, last)
