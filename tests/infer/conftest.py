"""Fixtures of the infer tests: a 2-step checkpoint of the tiny preset on a toy dataset."""

from __future__ import annotations

import json

import pytest

from testing.presets import TINY_TRAIN as TINY
from testing.toydata import write_toy_dataset
from train.config import DataSource, load_config
from train.loop import train

FAST = {"grid": {"azimuths": 4, "elevations": 1, "thetas": 1, "locations": [3, 3],
                 "distances": 2}, "refine": {"steps": 3, "milestones": [1]},
        "estimate": {"second_round_steps": 1, "proposal_rounds": 1}}  # fmt: skip


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """(checkpoint path, toy dataset, a fast infer config file)."""
    root = tmp_path_factory.mktemp("infer_cli")
    data = write_toy_dataset(root / "toy", n_images=4, seed=5)
    cfg = load_config(TINY)
    cfg.data.sources = [DataSource(str(data), 1.0, "toy")]
    train(cfg, root / "run", progress=False)
    conf = root / "fast.yaml"
    conf.write_text(json.dumps({**FAST, "cache_dir": str(root / "cache")}))
    return root / "run" / "checkpoints" / "last.pt", data, conf
