"""Where the files of a dataset live: scene folders, per-image files, model PLYs, and the
finished scenes of a split."""

from __future__ import annotations

import os
from pathlib import Path

from posecore.records.files import RecordError

__all__ = [
    "depth_path",
    "depth_png_path",
    "find_rgb",
    "list_scenes",
    "mask_path",
    "model_path",
    "rgb_path",
    "scene_dir",
]


def scene_dir(root: str | os.PathLike, split: str, scene_id: int) -> Path:
    return Path(root) / split / f"{int(scene_id):06d}"


def rgb_path(scene: Path, im_id: int, ext: str = ".png") -> Path:
    return Path(scene) / "rgb" / f"{int(im_id):06d}{ext}"


def find_rgb(scene: Path, im_id: int) -> Path:
    """The existing rgb file of an image (.png, .jpg or .jpeg)."""
    for ext in (".png", ".jpg", ".jpeg"):
        p = rgb_path(scene, im_id, ext)
        if p.is_file():
            return p
    raise RecordError(f"{rgb_path(scene, im_id, '.png|.jpg')}: file not found")


def depth_path(scene: Path, im_id: int) -> Path:
    return Path(scene) / "depth" / f"{int(im_id):06d}.exr"


def depth_png_path(scene: Path, im_id: int) -> Path:
    """BOP's 16-bit depth PNG of an image (written by write_depth beside the EXR)."""
    return Path(scene) / "depth" / f"{int(im_id):06d}.png"


def mask_path(scene: Path, im_id: int, gt_id: int, visible: bool = False) -> Path:
    sub = "mask_visib" if visible else "mask"
    return Path(scene) / sub / f"{int(im_id):06d}_{int(gt_id):06d}.png"


def model_path(root: str | os.PathLike, obj_id: int) -> Path:
    return Path(root) / "models" / f"obj_{int(obj_id):06d}.ply"


def list_scenes(root: str | os.PathLike, split: str) -> list[Path]:
    """Finished scene folders of a split, sorted (temporary and hidden folders excluded)."""
    base = Path(root) / split
    if not base.is_dir():
        raise RecordError(f"{base}: split folder not found")
    return sorted(p for p in base.iterdir() if p.is_dir() and p.name.isdigit())
