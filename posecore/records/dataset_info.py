"""DATASET/dataset.json: the dataset's categories (cuboids, axes, symmetry), models
(obj_id -> category, instance), generator record and declared per-image `files`; its reader
validates every field."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from posecore.metrics import SYMMETRIES
from posecore.records.fields import _field, _numbers
from posecore.records.files import RecordError, atomic_write_json, read_json

__all__ = [
    "ALL_FILES",
    "CategoryInfo",
    "DatasetInfo",
    "IMAGE_FILES",
    "LABEL_MAP_FILES",
    "ModelInfo",
    "RGB_AND_MASKS",
    "SCHEMA_VERSION",
    "check_files",
    "derived_files",
    "read_dataset_info",
    "write_dataset_info",
]


SCHEMA_VERSION = 1
#: dataset.json `length_unit`s (docs/design.md, Conventions)
LENGTH_UNITS = ("m", "pascal3d_cad_unit", "objectnet3d_cad_unit")
#: the largest |cuboid bound| a category may have, in its length unit (a 10 km object in metres)
MAX_CUBOID_EXTENT = 1e4
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass
class CategoryInfo:
    """A category of a dataset: its cuboid bounds in the object frame (length units)."""

    cuboid_lower: list[float]
    cuboid_upper: list[float]
    up_axis: str = "+z"
    front_axis: str = "-y"
    symmetry: str = "none"  # one of posecore.metrics.SYMMETRIES ("none", "z2", "zinf")


@dataclass
class ModelInfo:
    """Which category and instance a BOP obj_id is."""

    category: str
    instance: str


#: The per-image files a dataset can declare in dataset.json's `files`, in this order: the
#: image, its depth EXR, its BOP depth PNG, and per object its full (amodal) and its visible
#: mask.
IMAGE_FILES = ("rgb", "depth", "depth_png", "mask", "mask_visib")

#: The per-image label maps a dataset may declare besides (posecore.records.label_maps): NOCS
#: (nocs/<im_id>.exr) and camera-frame surface normals (normal/<im_id>.exr); c2f synth writes
#: them on request (config `label_maps`).
LABEL_MAP_FILES = ("nocs", "normal")

#: Every kind `files` may name, in the order it is written.
ALL_FILES = IMAGE_FILES + LABEL_MAP_FILES


#: What an image with labels and both masks but no depth has (`files` of such datasets).
RGB_AND_MASKS = ("rgb", "mask", "mask_visib")


@dataclass
class DatasetInfo:
    """The content of dataset.json.

    files: the per-image files that EVERY image of the dataset has (a subset of ALL_FILES,
    in that order, with "rgb"): "depth" = depth/<im_id>.exr, "depth_png" = depth/<im_id>.png
    (BOP, uint16, scaled by scene_camera.json's depth_scale), "mask" / "mask_visib" = one mask
    per object of the image, "nocs" / "normal" = nocs/<im_id>.exr / normal/<im_id>.exr
    (posecore.records.label_maps). A kind not listed may exist for some images or none. None = not
    declared (a dataset.json written before the field existed, or by a writer that does not
    say): only the rgb is promised, exactly as for `("rgb",)`. Written to dataset.json only
    when declared, so older readers see the file they know.
    """

    name: str
    length_unit: str = "m"
    categories: dict[str, CategoryInfo] = field(default_factory=dict)
    models: dict[int, ModelInfo] = field(default_factory=dict)
    generator: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    files: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.files is not None:
            self.files = check_files(self.files, "files")

    def category_of(self, obj_id: int) -> str:
        try:
            return self.models[int(obj_id)].category
        except KeyError:
            raise RecordError(f"dataset.json: models has no obj_id {obj_id}") from None


def check_files(files: Any, where: str) -> tuple[str, ...]:
    """A `files` declaration as a tuple in ALL_FILES order; ValueError (naming `where`)
    unless it is a list of distinct ALL_FILES names including "rgb"."""
    if isinstance(files, str) or not isinstance(files, list | tuple):
        raise ValueError(f"{where}: expected a list of {list(ALL_FILES)}, got {files!r:.60}")
    unknown = [f for f in files if f not in ALL_FILES]
    if unknown or len(set(files)) != len(files) or "rgb" not in files:
        raise ValueError(
            f"{where}: expected distinct names of {list(ALL_FILES)} including 'rgb', "
            f"got {list(files)!r:.80}"
        )
    return tuple(f for f in ALL_FILES if f in files)


def derived_files(
    source: tuple[str, ...] | None, written: tuple[str, ...]
) -> tuple[str, ...] | None:
    """The `files` of a dataset derived from one declaring `source`, by a command that writes
    the kinds `written` wherever the source has them: their intersection; None (undeclared)
    when the source declared nothing, since then nothing more than the rgb is known."""
    if source is None:
        return None
    return tuple(f for f in ALL_FILES if f in source and f in written)


def write_dataset_info(root: str | os.PathLike, info: DatasetInfo) -> None:
    """Write DATASET/dataset.json atomically (`files` only when declared)."""
    for name, cat in info.categories.items():
        lo, hi = np.asarray(cat.cuboid_lower, float), np.asarray(cat.cuboid_upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
            raise ValueError(f"categories[{name!r}]: expected cuboid_lower < cuboid_upper (3,)")
        if cat.symmetry not in SYMMETRIES:
            raise ValueError(f"categories[{name!r}].symmetry: expected one of {SYMMETRIES}")
    data = {
        "schema_version": info.schema_version,
        "name": info.name,
        "length_unit": info.length_unit,
        "categories": {
            k: {
                "cuboid_lower": [float(x) for x in c.cuboid_lower],
                "cuboid_upper": [float(x) for x in c.cuboid_upper],
                "up_axis": c.up_axis,
                "front_axis": c.front_axis,
                "symmetry": c.symmetry,
            }
            for k, c in info.categories.items()
        },
        "models": {
            str(k): {"category": m.category, "instance": m.instance} for k, m in info.models.items()
        },
        "generator": info.generator,
    }
    if info.files is not None:
        data["files"] = list(check_files(info.files, "files"))
    atomic_write_json(Path(root) / "dataset.json", data)


def _category(c: Any, cw: str) -> CategoryInfo:
    """One `categories` entry, its semantics checked: finite bounds, lower < upper on every
    axis, each within MAX_CUBOID_EXTENT; known axes (up and front on different axes); a
    symmetry of SYMMETRIES. RecordError naming the field."""
    lo = _numbers(c, "cuboid_lower", cw, 3)
    hi = _numbers(c, "cuboid_upper", cw, 3)
    if not np.all(lo < hi):
        raise RecordError(
            f"{cw}: expected cuboid_lower < cuboid_upper on every axis, got {lo.tolist()} and "
            f"{hi.tolist()}"
        )
    if np.abs(np.concatenate([lo, hi])).max() > MAX_CUBOID_EXTENT:
        raise RecordError(
            f"{cw}: expected cuboid bounds within +-{MAX_CUBOID_EXTENT:g} length units, got "
            f"{lo.tolist()} and {hi.tolist()}"
        )
    axes = {}
    for key, default in (("up_axis", "+z"), ("front_axis", "-y")):
        axes[key] = c.get(key, default)
        if axes[key] not in AXES:
            raise RecordError(f"{cw}.{key}: expected one of {list(AXES)}, got {axes[key]!r:.40}")
    if axes["up_axis"][1] == axes["front_axis"][1]:
        raise RecordError(f"{cw}: up_axis {axes['up_axis']} and front_axis "
                          f"{axes['front_axis']} are one axis")  # fmt: skip
    sym = c.get("symmetry", "none")
    if sym not in SYMMETRIES:
        raise RecordError(f"{cw}.symmetry: expected one of {SYMMETRIES}, got {sym!r:.40}")
    return CategoryInfo(lo.tolist(), hi.tolist(), axes["up_axis"], axes["front_axis"], sym)


def read_dataset_info(root: str | os.PathLike) -> DatasetInfo:
    """Read and validate DATASET/dataset.json: every field's type, and its semantics (a known
    length unit, ordered finite cuboid bounds of a sane size, known axes, obj_ids >= 1, an
    object wherever one nests); RecordError naming the file and field."""
    path = Path(root) / "dataset.json"
    data = read_json(path)
    w = str(path)
    version = _field(data, "schema_version", w, int)
    if version != SCHEMA_VERSION:
        raise RecordError(f"{w}.schema_version: expected {SCHEMA_VERSION}, got {version}")
    unit = _field(data, "length_unit", w, str)
    if unit not in LENGTH_UNITS:
        raise RecordError(
            f"{w}.length_unit: expected one of {list(LENGTH_UNITS)}, got {unit!r:.40}"
        )
    name = _field(data, "name", w, str)
    if not name.strip():
        raise RecordError(f"{w}.name: expected a non-empty name")
    generator = data.get("generator", {})
    if not isinstance(generator, dict):
        raise RecordError(f"{w}.generator: expected an object, got {type(generator).__name__}")
    cats = {}
    for cname, c in _field(data, "categories", w, dict).items():
        cw = f"{w}.categories.{cname}"
        if not cname.strip():
            raise RecordError(f"{cw}: expected a non-empty category name")
        cats[cname] = _category(c, cw)
    models = {}
    for key, m in _field(data, "models", w, dict).items():
        mw = f"{w}.models.{key}"
        if not key.isdigit() or int(key) < 1:
            raise RecordError(f"{mw}: expected an integer obj_id >= 1 as the key, got {key!r:.40}")
        obj_id = int(key)
        cat = _field(m, "category", mw, str)
        if cat not in cats:
            raise RecordError(f"{mw}.category: {cat!r} is not in categories {sorted(cats)}")
        instance = m.get("instance", "")
        if not isinstance(instance, str):
            raise RecordError(f"{mw}.instance: expected a string, got {instance!r:.40}")
        models[obj_id] = ModelInfo(cat, instance)
    files = None
    if data.get("files") is not None:  # absent (datasets written before the field): undeclared
        try:
            files = check_files(data["files"], f"{w}.files")
        except ValueError as exc:
            raise RecordError(str(exc)) from None
    return DatasetInfo(
        name=name,
        length_unit=unit,
        categories=cats,
        models=models,
        generator=generator,
        schema_version=version,
        files=files,
    )
