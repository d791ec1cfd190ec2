"""Command-line pieces shared by `c2f infer` and `c2f calibrate`: --device, the images of an
--input, and --shard.

A module of its own so that the commands share them without importing each other (infer.cli
imports infer.predictor, which imports infer.calibration; infer.calibrate imports the predictor
too): the infer modules import one another without a cycle (tests/test_import_boundaries.py).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from posecore import records

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def add_device_argument(ap: argparse.ArgumentParser) -> None:
    """--device of c2f infer and c2f calibrate (checked by check_device)."""
    ap.add_argument(
        "--device",
        default="cpu",
        help="cpu | cuda | cuda:K: where the network and the whole estimator run (coarse "
        "grid, refinement, pixel competition); the same code on either. cuda:K picks GPU K of "
        "this machine: one process per GPU, each with a shard of the images",
    )


def check_device(text: str) -> None:
    """ValueError naming --device unless it is cpu, cuda or cuda:K of a GPU this machine has."""
    import torch

    try:
        dev = torch.device(text)
    except (RuntimeError, ValueError):
        raise ValueError(f"--device: expected cpu, cuda or cuda:K, got {text!r}") from None
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"--device: expected cpu, cuda or cuda:K, got {text!r}")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device: {text} requested, but CUDA is not available here")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            n = torch.cuda.device_count()
            raise ValueError(f"--device: {text} requested, but this machine has {n} GPU(s)")


def iter_inputs(
    path: Path, split: str | None
) -> Iterator[tuple[str, Path, np.ndarray | None, str, int, int, records.FrameRecord | None]]:
    """Yield (key, image path, K (3, 3) pixels or None (plain images: --K after decoding),
    split, scene_id, im_id, frame or None) for a dataset folder, an image folder or one image,
    in a fixed order: splits by name, scenes, frames by im_id; files sorted by path (im_id =
    their index, scene_id 0, split ""). (split, scene_id, im_id) is unique within an input.

    Raises:
        ValueError: naming --input, when it does not exist or a folder holds no image.
    """
    if split is not None:
        records.check_split_name(split)
    if (path / "dataset.json").is_file():
        splits = (
            [split]
            if split
            else sorted(
                p.name
                for p in path.iterdir()
                if p.is_dir() and not p.name.startswith((".", "models"))
            )
        )
        for sp in splits:
            for scene in records.list_scenes(path, sp):
                for frame in records.read_scene_labels(scene):
                    img = records.find_rgb(scene, frame.im_id)
                    key = f"{sp}/{int(scene.name)}/{frame.im_id}"
                    yield key, img, frame.camera.K, sp, int(scene.name), frame.im_id, frame
    elif path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.suffix.lower() in IMAGE_EXTS)
        if not files:
            raise ValueError(f"--input: no images ({', '.join(IMAGE_EXTS)}) in {path}")
        for i, f in enumerate(files):
            yield f.name, f, None, "", 0, i, None
    elif path.is_file():
        yield path.name, path, None, "", 0, 0, None
    else:
        raise ValueError(f"--input: not found: {path}")
