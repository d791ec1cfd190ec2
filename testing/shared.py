"""Folders made once per pytest run and shared read-only by its tests and xdist workers (a
tiny trained model, a rendered dataset), behind a file lock.

    folder = made_once(tmp_path_factory, "name", build)   # build(folder) fills it, once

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

__all__ = ["made_once"]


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
