"""Folders made once per pytest run and shared read-only by its tests and xdist workers (a
tiny trained model, a rendered dataset), behind a file lock.

    folder = made_once(tmp_path_factory, "name", build)   # build(folder) fills it, once
    model = tiny_model(tmp_path_factory)                   # the run's one 2-step tiny model

Under pytest-xdist (`make test`: -n 2) each worker is a process of its own with its own
session fixtures; the folder lives beside the workers' base temp folders (the run's
pytest-N folder, which its workers share), so that the first worker to ask builds it and the
others wait for it. Without xdist it lives in the base temp folder. A consumer that writes
copies it first (shutil.copytree).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

__all__ = ["TinyModel", "made_once", "tiny_model"]


def made_once(tmp_path_factory, name: str, build: Callable[[Path], object]) -> Path:
    """The folder `name` of this pytest run (pytest's tmp_path_factory), filled by
    `build(folder)`, given it empty, the first time a test of any worker asks for it; a build
    that raised is redone at the next call."""
    from filelock import FileLock  # installed with torch

    base = Path(tmp_path_factory.getbasetemp())
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "made_once"
    root.mkdir(exist_ok=True)
    folder, done = root / name, root / f"{name}.done"
    with FileLock(str(root / f"{name}.lock")):
        if not done.is_file():
            shutil.rmtree(folder, ignore_errors=True)  # what a failed build left
            folder.mkdir()
            build(folder)
            done.touch()
    return folder


class TinyModel:
    """The paths of the run's one tiny trained model (tiny_model), all under `folder`:

    - data: a toy dataset (testing.toydata, 4 images of 64 x 96 px, seed 5, split train);
    - checkpoint: run/checkpoints/last.pt, 2 steps of configs/train/tiny.yaml on it;
    - cache: a folder for inference's coarse caches (infer.grid writes each file under a
      temporary name and renames it: the workers may share it).
    """

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.data = folder / "toy"
        self.checkpoint = folder / "run" / "checkpoints" / "last.pt"
        self.cache = folder / "cache"


def _build_tiny_model(folder: Path) -> None:
    from testing.presets import tiny_train_config
    from testing.toydata import write_toy_dataset
    from train.loop import train

    m = TinyModel(folder)
    write_toy_dataset(m.data, n_images=4, seed=5)
    train(tiny_train_config(m.data), folder / "run", progress=False)
    m.cache.mkdir()


def tiny_model(tmp_path_factory) -> TinyModel:
    """The 2-step tiny model of this pytest run (TinyModel), trained in-process the first time
    any test asks: for the tests that only read a model (infer's command line, sharding,
    calibration, packing, the benches' smokes). Its folder is shared: write nothing in it but
    coarse caches under `cache` (copy it first)."""
    return TinyModel(made_once(tmp_path_factory, "tiny_model", _build_tiny_model))
