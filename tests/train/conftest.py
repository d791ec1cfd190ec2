"""Fixtures of the train tests: a tiny rendered dataset and the tiny preset pointed at it."""

from __future__ import annotations

import os
from pathlib import Path

# Effective when torch is not imported yet (e.g. `pytest tests/train`); spinning OpenMP
# threads make a shared 2-core machine up to 30x slower (train.cli.passive_openmp).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import pytest

from testing.presets import tiny_train_config
from testing.toydata import write_toy_dataset


@pytest.fixture(scope="session")
def toy_dataset(tmp_path_factory) -> Path:
    """12 images of 96 x 128 with one textured cuboid "car" each (train split)."""
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "cars", n_images=12, seed=3)


@pytest.fixture
def tiny_config(toy_dataset):
    """A factory: the tiny preset on the toy dataset, with field overrides."""
    return lambda **overrides: tiny_train_config(toy_dataset, **overrides)
