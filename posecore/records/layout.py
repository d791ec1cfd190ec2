"""Where the files of a dataset live: scene folders, per-image files, model PLYs, and the
finished scenes of a split."""

from __future__ import annotations

import os
import re
from pathlib import Path

from posecore.records.files import RecordError

__all__ = [
    "SPLIT_NAME",
    "check_split_name",
    "depth_path",
    "depth_png_path",
    "find_rgb",
    "list_scenes",
    "mask_path",
    "model_path",
    "rgb_path",
    "scene_dir",
]


#: a split folder's name: a plain name beside models/, never a path
SPLIT_NAME = re.compile(r"[A-Za-z0-9_-]+")


def check_split_name(split: str, flag: str = "--split") -> str:
    """`split` if it is a plain split name (SPLIT_NAME, not `models`), else ValueError naming
    `flag`: a split given on a command line never reaches outside the dataset (`../other/x`)."""
    if not isinstance(split, str) or not SPLIT_NAME.fullmatch(split) or split == "models":
        raise ValueError(
            f"{flag}: expected a name of letters, digits, '_' and '-' other than 'models', "
            f"got {split!r}"
        )
    return split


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
