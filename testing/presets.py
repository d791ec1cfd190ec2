"""The repository's presets for tests and benchmarks: where they are, and the tiny training
preset pointed at a dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: the repository root (the folder holding configs/); testing is imported from a checkout
REPO_ROOT = Path(__file__).resolve().parents[1]
#: configs/train/tiny.yaml: a seconds-sized training run
TINY_TRAIN = REPO_ROOT / "configs" / "train" / "tiny.yaml"


def tiny_train_config(dataset: str | Path, **overrides: Any):
    """The tiny preset training on `dataset` (a folder with dataset.json), with field
    overrides written section__field=value (e.g. optim__max_steps=4). Returns a TrainConfig."""
    from train.config import DataSource, load_config

    cfg = load_config(TINY_TRAIN)
    cfg.data.sources = [DataSource(str(dataset), 1.0, "toy")]
    for dotted, value in overrides.items():
        obj = cfg
        parts = dotted.split("__")
        for p in parts[:-1]:
            obj = getattr(obj, p)
        setattr(obj, parts[-1], value)
    return cfg
