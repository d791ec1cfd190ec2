"""`c2f export coco DIR --out ANN.json [--split S ...] [--roles target,occluder] [--quiet]`:
the instances of a dataset as one COCO annotation file (docs/design.md, "COCO export").

What is written (COCO's instance format, read by pycocotools' `COCO(path)`):

* `images`: one per image of the exported splits (also those with no exported object): `id`
  (1, 2, ... in split, scene, im_id order), `file_name` (the rgb file relative to DIR, e.g.
  `train/000000/rgb/000000.png`), `width`, `height`, and ours: `split`, `scene_id`, `im_id`,
  `cam_K` (row-major 9, pixels).
* `categories`: those of dataset.json, in its order: `id` 1, 2, ..., `name`, `supercategory`
  "object", and ours: `obj_ids` (the dataset.json models of the category).
* `annotations`: one per exported object: `segmentation` = the VISIBLE mask (mask_visib/) as
  compressed RLE (pycocotools.mask.encode), `area` (its pixels), `bbox` (its [x, y, w, h],
  COCO's pixel-edge convention: x = leftmost column, w = columns spanned), `iscrowd` 0,
  `category_id` (the category dataset.json gives the object's obj_id); the amodal side, when
  the full mask (mask/) exists: `amodal_segmentation`, `amodal_area`, `amodal_bbox`, the same
  of the full silhouette inside the image; and ours: `scene_id`, `im_id`, `gt_id`, `obj_id`,
  `role`, `level`, `occ_ratio` (scene_gt_c2f.json; null where unknown).

Which objects: every object whose role (scene_gt_c2f.json; "target" without an entry) is in
`--roles` (default both, target and occluder: occluders are objects of dataset.json categories
too, and COCO annotates every instance in view) and whose visible mask has at least one pixel
(a fully hidden or out-of-image object has no COCO box; BOP's calc_gt_coco skips them too).

Exit codes (docs/design.md, "Command line"): 0 written; 2 bad input with one line naming the
file or argument (DIR not a dataset, an unknown --split or role, a missing or unreadable label
file, rgb or visible mask of an exported object, an obj_id not in dataset.json), with nothing
written; 1 when writing --out failed. --out is written atomically (file + rename).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import posecore
from datasets.derive import (
    InputError,
    check_input_dataset,
    list_splits,
    refuse_overlaps,
    run_command,
)
from posecore import records
from posecore.outputs import check_output_file
from posecore.records import DatasetInfo, RecordError

#: The roles an object can have (scene_gt_c2f.json), all exported by default.
ROLES = records.ROLES


@dataclass
class ExportSummary:
    """What `export_coco` wrote (printed by `c2f export coco`)."""

    out: str
    images: int = 0
    annotations: int = 0
    categories: int = 0
    #: objects left out: no visible pixel; a role not in --roles
    empty: int = 0
    other_role: int = 0
    #: exported objects without a full mask file (no amodal_* fields)
    without_amodal: int = 0
    per_category: dict[str, int] = field(default_factory=dict)
    failed_scenes: int = 0  # datasets.derive.run_command's protocol: always 0 here

    def format(self) -> str:
        cats = ", ".join(f"{k} {v}" for k, v in self.per_category.items() if v) or "none"
        extra = f"; {self.without_amodal} without a full mask" if self.without_amodal else ""
        return (
            f"c2f export coco: wrote {self.out}: {self.images} image(s), {self.annotations} "
            f"annotation(s) ({cats}); left out {self.empty} object(s) with no visible pixel "
            f"and {self.other_role} of other roles{extra}"
        )


def parse_roles(text: str) -> tuple[str, ...]:
    """'target,occluder' -> ("target", "occluder"); InputError naming --roles."""
    roles = tuple(t.strip() for t in text.split(",") if t.strip())
    if not roles or any(r not in ROLES for r in roles):
        raise InputError(
            f"--roles: expected a comma-separated subset of {','.join(ROLES)}, got {text!r}"
        )
    return roles


def _rle(mask: np.ndarray) -> tuple[dict[str, Any], int, list[float]]:
    """(COCO compressed RLE with a str `counts`, area, bbox [x, y, w, h]) of a bool mask."""
    from pycocotools import mask as mask_util

    rle = mask_util.encode(np.asfortranarray(mask.astype(np.uint8)))
    bbox = [float(v) for v in mask_util.toBbox(rle)]
    area = int(mask_util.area(rle))
    coded = {"size": [int(n) for n in rle["size"]], "counts": rle["counts"].decode("ascii")}
    return coded, area, bbox


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file, from its header."""
    from PIL import Image

    try:
        with Image.open(path) as img:
            return int(img.size[0]), int(img.size[1])
    except Exception as exc:  # PIL raises many types on bad files
        raise InputError(f"{path}: cannot read image ({type(exc).__name__}: {exc})") from None


def build_coco(
    root: str | Path,
    info: DatasetInfo,
    splits: list[str],
    roles: tuple[str, ...] = ROLES,
    summary: ExportSummary | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The COCO annotation dict of the dataset at `root` (see the module docstring).

    InputError (naming the file) when a label file, an rgb or the visible mask of an exported
    object cannot be read, or an obj_id is not in dataset.json.
    """
    from tqdm import tqdm

    root = Path(root)
    summary = summary if summary is not None else ExportSummary("")
    cat_ids = {name: i + 1 for i, name in enumerate(info.categories)}
    categories = [
        {
            "id": cid,
            "name": name,
            "supercategory": "object",
            "obj_ids": sorted(k for k, m in info.models.items() if m.category == name),
        }
        for name, cid in cat_ids.items()
    ]
    summary.per_category = dict.fromkeys(cat_ids, 0)
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    scenes = [(split, scene) for split in splits for scene in records.list_scenes(root, split)]
    bar = tqdm(scenes, desc="c2f export coco", unit="scene", disable=None if progress else True)
    for split, scene in bar:
        try:
            frames = records.read_scene_labels(scene)
        except RecordError as exc:
            raise InputError(str(exc)) from None
        for fr in frames:
            try:
                rgb = records.find_rgb(scene, fr.im_id)
            except RecordError as exc:
                raise InputError(str(exc)) from None
            width, height = _image_size(rgb)
            image_id = len(images) + 1
            images.append(
                {
                    "id": image_id,
                    "file_name": rgb.relative_to(root).as_posix(),
                    "width": width,
                    "height": height,
                    "split": split,
                    "scene_id": int(scene.name),
                    "im_id": int(fr.im_id),
                    "cam_K": [float(v) for v in np.ravel(fr.camera.K)],
                }
            )
            for gt_id, obj in enumerate(fr.objects):
                ann = _annotation(
                    scene, fr.im_id, gt_id, obj, (height, width), info, cat_ids, roles, summary
                )
                if ann is None:
                    continue
                ann["id"] = len(annotations) + 1
                ann["image_id"] = image_id
                annotations.append(ann)
    summary.images, summary.annotations = len(images), len(annotations)
    summary.categories = len(categories)
    return {
        "info": {
            "description": f"{info.name}: c2f export coco",
            "version": posecore.__version__,
            "segmentation": "visible masks (mask_visib/); amodal_segmentation: full masks (mask/)",
        },
        "licenses": [],
        "images": images,
        "annotations": annotations,
        "categories": categories,
    }


def _annotation(
    scene: Path,
    im_id: int,
    gt_id: int,
    obj: records.ObjectRecord,
    shape: tuple[int, int],
    info: DatasetInfo,
    cat_ids: dict[str, int],
    roles: tuple[str, ...],
    summary: ExportSummary,
) -> dict[str, Any] | None:
    """One object's COCO annotation (without id and image_id), or None when left out;
    `shape`: the image's (H, W)."""
    role = obj.c2f.role if obj.c2f is not None else "target"
    if role not in roles:
        summary.other_role += 1
        return None
    model = info.models.get(int(obj.obj_id))
    if model is None or model.category not in cat_ids:
        raise InputError(
            f"{scene / 'scene_gt.json'}[{im_id}][{gt_id}].obj_id: {obj.obj_id} is not in "
            "dataset.json models"
        )
    visib_path = records.mask_path(scene, im_id, gt_id, visible=True)
    if not visib_path.is_file():
        raise InputError(
            f"{visib_path}: file not found (c2f export coco needs the visible mask of every "
            "exported object)"
        )
    try:
        visib = records.read_mask(visib_path, shape)
        full_path = records.mask_path(scene, im_id, gt_id)
        full = records.read_mask(full_path, shape) if full_path.is_file() else None
    except RecordError as exc:
        raise InputError(str(exc)) from None
    if not visib.any():
        summary.empty += 1
        return None
    segmentation, area, bbox = _rle(visib)
    ann: dict[str, Any] = {
        "category_id": cat_ids[model.category],
        "segmentation": segmentation,
        "area": area,
        "bbox": bbox,
        "iscrowd": 0,
    }
    if full is not None:
        ann["amodal_segmentation"], ann["amodal_area"], ann["amodal_bbox"] = _rle(full)
    else:
        summary.without_amodal += 1
    c2f = obj.c2f
    ann.update(
        {
            "scene_id": int(scene.name),
            "im_id": int(im_id),
            "gt_id": int(gt_id),
            "obj_id": int(obj.obj_id),
            "role": role,
            "level": c2f.level if c2f is not None else None,
            "occ_ratio": c2f.occ_ratio if c2f is not None else None,
        }
    )
    summary.per_category[model.category] += 1
    return ann


def export_coco(
    root: str | Path,
    out: str | Path,
    splits: list[str] | None = None,
    roles: tuple[str, ...] = ROLES,
    progress: bool = False,
) -> ExportSummary:
    """Write the COCO annotations of the dataset at `root` to `out` atomically; InputError
    (naming the argument or file) on bad input, before anything is written."""
    root, out = Path(root), Path(out)
    info = check_input_dataset(root, "DIR")
    if out.is_dir():
        raise InputError(f"--out: {out} is a folder (expected a .json file name)")
    refuse_overlaps([("--out", out)], datasets=[("DIR", root)])
    try:
        check_output_file(out, "--out")
    except ValueError as exc:
        raise InputError(str(exc)) from None
    for split in splits or []:
        try:
            records.check_split_name(split)
        except ValueError as exc:
            raise InputError(str(exc)) from None
    present = list_splits(root)
    if splits:
        missing = [s for s in splits if s not in present]
        if missing:
            raise InputError(f"--split: {missing} not in {root} (splits: {present})")
    elif not present:
        raise InputError(f"DIR: {root} holds no split folder with scenes")
    bad_roles = [r for r in roles if r not in ROLES]
    if bad_roles or not roles:
        raise InputError(f"--roles: expected a subset of {ROLES}, got {list(roles)}")
    summary = ExportSummary(str(out))
    coco = build_coco(root, info, list(splits or present), tuple(roles), summary, progress)
    text = json.dumps(coco, separators=(",", ":"), allow_nan=False)
    records.atomic_write_bytes(out, (text + "\n").encode("utf-8"))
    return summary


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="c2f export",
        description="Write a dataset in another format (today: COCO instance annotations).",
    )
    sub = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    p = sub.add_parser(
        "coco",
        help="COCO instance annotations (visible + amodal RLE masks) of a dataset",
        description="Write the objects of a dataset as COCO instance annotations: "
        "`segmentation` is the visible mask (mask_visib/), `amodal_segmentation` the full "
        "one (mask/), both compressed RLE; bbox and area are the visible mask's. Objects "
        "with no visible pixel are left out.",
    )
    p.add_argument("dir", type=Path, metavar="DIR", help="the dataset folder (holds dataset.json)")
    p.add_argument("--out", type=Path, required=True, help="the annotation file to write")
    p.add_argument("--split", action="append", help="split to export (repeatable; default: all)")
    p.add_argument(
        "--roles",
        default=",".join(ROLES),
        help="comma-separated roles of the objects to export (default: target,occluder)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    """`c2f export coco ...`; returns the exit code (datasets.derive.run_command)."""

    def work(args: argparse.Namespace) -> ExportSummary:
        roles = parse_roles(args.roles)
        return export_coco(args.dir, args.out, args.split, roles, progress=not args.quiet)

    return run_command("export coco", _parser(), argv, work)
