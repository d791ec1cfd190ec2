"""`c2f import occluded-pascal3d`: OccludedPASCAL3D+ with the labels of PASCAL3D+.

OccludedPASCAL3D+ (github.com/Angtian/OccludedPASCAL3D) pastes MS-COCO occluders onto the
single-object images of the PASCAL3D+ ImageNet val split. Layout, as distributed:

    OccludedPASCAL3D/
      images/<cls>FGL<f>_BGL<b>/<name>.JPEG       the occluded image
      annotations/<cls>FGL<f>_BGL<b>/<name>.npz   source (path of the PASCAL3D+ image),
                                                  mask (object mask, uint8 from a JPEG, > 10),
                                                  occluder_mask (bool), box, occluder_box, ...
      lists/<cls>FGL<f>_BGL<b>.txt                image names (informative; not needed)

f = foreground level 1-3 (20-40 / 40-60 / 60-80 % of the object occluded), b = background
level 1-3 (0-20 / 20-40 / 40-60 % of the rest); FGL0_BGL0 (unoccluded) where present. The
labels come from the matching PASCAL3D+ annotation Annotations/<cls>_imagenet/<name>.mat
(--pascal3d-root), converted exactly as `c2f import pascal3d` does (same obj_ids, models,
dataset.json categories, conventions: see datasets.importers.pascal3d).

Written per object: mask = the object mask (full silhouette inside the image), mask_visib =
mask minus the occluder mask, occ_ratio = (|mask| - |mask_visib|) / |mask| (the measure the
dataset was built with), level = the folder's foreground level, scene_gt_info from the masks,
extra["occluded_pascal3d"] = {fg_level, bg_level, folder, source, occluder_px}. One scene per
(folder, image), im_id 0; folders sorted by (category, fg, bg), images by name.

The .npz files are read with allow_pickle=False: only plain arrays (source, mask,
occluder_mask) are needed, and unpickling a downloaded file could run code.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from datasets.importers.common import (
    DatasetImportError,
    ImportSummary,
    OutsideRoot,
    existing_scene,
    gt_info_from_masks,
    inside,
    progress,
    remove_stale_scenes,
)
from datasets.importers.pascal3d import (
    PASCAL3D_VIEWPORT,
    Context,
    Converted,
    Item,
    Release,
    Skip,
    Source,
    check_split,
    convert_item,
    import_records,
    pascal3d_categories,
    relative_name,
    unprefixed,
)
from datasets.importers.pascal3d_record import AnnotationError
from posecore import records

FOLDER_RE = re.compile(r"^(?P<cls>[a-z]+)FGL(?P<fg>\d)_BGL(?P<bg>\d)$")


@dataclass(frozen=True)
class OcclusionAnnotation:
    """One .npz of OccludedPASCAL3D+: the source image path, the object and occluder masks."""

    source: str
    mask: np.ndarray  # (H, W) bool
    occluder_mask: np.ndarray  # (H, W) bool


def _binary(a: np.ndarray, key: str, path: Path) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 3:  # an RGB-read JPEG mask, or FGL0's zeros_like(image)
        a = a.max(axis=-1)
    if a.ndim != 2:
        raise AnnotationError(f"{path}: {key}: expected an (H, W) mask, got shape {a.shape}")
    if a.dtype == bool:
        return a
    if a.dtype.kind in "iu":
        # The object masks are JPEG-decoded 0/255 images; the dataset's own code counts
        # pixels > 10 as object (CreateOccludedDataset.py), 0/1 masks are taken as they are.
        return a > (10 if a.max(initial=0) > 1 else 0)
    return a > 0.5


def load_occlusion_annotation(path: str | os.PathLike) -> OcclusionAnnotation:
    """Read an OccludedPASCAL3D+ annotation .npz (no unpickling).

    Raises:
        AnnotationError: naming the file and the missing or malformed key.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("source", "mask", "occluder_mask") if k not in z.files]
            if missing:
                raise AnnotationError(f"{path}: missing key {missing[0]!r} (has {z.files})")
            try:
                source = z["source"]
                mask = _binary(z["mask"], "mask", path)
                occ = z["occluder_mask"]
            except ValueError as exc:
                raise AnnotationError(f"{path}: {exc}") from None
    except AnnotationError:
        raise
    except Exception as exc:  # zipfile / numpy raise many types on corrupt files
        raise AnnotationError(f"{path}: cannot read .npz ({type(exc).__name__}: {exc})") from None
    source = str(source.item() if isinstance(source, np.ndarray) else source)
    if occ.size == 0:  # no occluder
        occ = np.zeros_like(mask)
    occ = _binary(occ, "occluder_mask", path)
    if occ.shape != mask.shape:
        raise AnnotationError(
            f"{path}: occluder_mask shape {occ.shape} differs from mask shape {mask.shape}"
        )
    return OcclusionAnnotation(source, mask, occ)


def _folders(root: Path) -> list[tuple[str, int, int, str]]:
    """(category, fg level, bg level, folder name) of the level folders, sorted."""
    if not (root / "annotations").is_dir() or not (root / "images").is_dir():
        raise DatasetImportError(
            f"{root}: not an OccludedPASCAL3D+ folder (expected images/<cls>FGL<f>_BGL<b>/ "
            "and annotations/<cls>FGL<f>_BGL<b>/)"
        )
    found = []
    for p in (root / "annotations").iterdir():
        m = FOLDER_RE.match(p.name)
        if p.is_dir() and m:
            found.append((m["cls"], int(m["fg"]), int(m["bg"]), p.name))
    if not found:
        raise DatasetImportError(
            f"{root / 'annotations'}: no <cls>FGL<f>_BGL<b>/ folders: not OccludedPASCAL3D+"
        )
    return sorted(found)


def import_occluded_pascal3d(
    root: str | os.PathLike,
    pascal3d_root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    split: str = "val",
    categories: list[str] | None = None,
    levels: list[int] | None = None,
    bg_levels: list[int] | None = None,
    overwrite: bool = False,
) -> ImportSummary:
    """Import OccludedPASCAL3D+ (see the module docstring).

    Args:
        root: the OccludedPASCAL3D+ folder (images/, annotations/).
        pascal3d_root: the PASCAL3D+ release the occluded images come from.
        out: the dataset folder to write.
        split: the output split folder name (the images are PASCAL3D+ ImageNet val).
        categories: category names (default: every category with level folders).
        levels, bg_levels: foreground / background levels to import (default: all present).
        overwrite: replace an earlier import in `out`.

    Raises:
        DatasetImportError: `root` is not OccludedPASCAL3D+, `pascal3d_root` is not a
            PASCAL3D+ release, or a requested category / level is missing.
    """
    root, p3d, out = Path(root), Path(pascal3d_root), Path(out)
    check_split(split)
    folders = _folders(root)
    present = sorted({c for c, _, _, _ in folders})
    if categories is not None:
        for c in categories:
            if c not in present:
                raise DatasetImportError(
                    f"{root / 'annotations' / (c + 'FGL*_BGL*')}: category {c!r} is not in "
                    f"this OccludedPASCAL3D+ folder (available: {present})"
                )
    cats = pascal3d_categories(p3d, "imagenet", sorted(set(categories or present)))
    folders = [
        f
        for f in folders
        if f[0] in cats
        and (levels is None or f[1] in levels)
        and (bg_levels is None or f[2] in bg_levels)
    ]
    if not folders:
        raise DatasetImportError(
            f"{root / 'annotations'}: no level folder matches categories {cats}, "
            f"levels {levels}, background levels {bg_levels}"
        )
    items = [
        (cls, fg, bg, name, npz)
        for cls, fg, bg, name in folders
        for npz in sorted((root / "annotations" / name).glob("*.npz"))
    ]
    config = {
        "importer": "occluded-pascal3d",
        "root": str(root.resolve()),
        "pascal3d_root": str(p3d.resolve()),
        "categories": cats,
        "levels": sorted(levels) if levels else None,
        "bg_levels": sorted(bg_levels) if bg_levels else None,
    }
    name = "occluded-pascal3d"
    # Every object gets its mask and visible mask from the occlusion annotation.
    release = Release(
        name, name, "pascal3d", p3d, p3d / "CAD", PASCAL3D_VIEWPORT, files=records.RGB_AND_MASKS
    )
    write = partial(_write_scenes, items, root)
    return import_records(release, out, split, cats, config, overwrite, "annotations/*.npz", write)


def _write_scenes(
    items: list[tuple[str, int, int, str, Path]], root: Path, ctx: Context, out: Path, split: str
) -> None:
    """One scene per (folder, .npz) item (scene_id = index), resuming finished ones."""
    summary = ctx.summary
    keep = set()
    for scene_id, (cls, fg, bg, folder, npz) in enumerate(
        progress(items, len(items), "import occluded-pascal3d")
    ):
        if existing_scene(out, split, scene_id):
            summary.kept += 1
            keep.add(scene_id)
            continue
        try:
            conv, full, visible = _convert(root, ctx, cls, fg, bg, folder, npz)
        except Skip as s:
            summary.skip(s.path, s.reason)
            continue
        frame = conv.frame
        with records.scene_transaction(records.scene_dir(out, split, scene_id)) as tmp:
            records.atomic_write_bytes(records.rgb_path(tmp, 0, conv.ext), conv.data)
            records.write_mask(records.mask_path(tmp, 0, 0), full)
            records.write_mask(records.mask_path(tmp, 0, 0, visible=True), visible)
            records.write_scene_labels(tmp, [frame])
        keep.add(scene_id)
        summary.written += 1
        summary.objects += 1
        if frame.objects[0].cam_from_obj is None:
            summary.unlabelled += 1
        else:
            summary.labelled += 1
    summary.removed_stale = remove_stale_scenes(out, split, keep)


def _convert(
    root: Path, ctx: Context, cls: str, fg: int, bg: int, folder: str, npz: Path
) -> tuple[Converted, np.ndarray, np.ndarray]:
    """The converted image with its (full, visible) masks (H, W) bool; raises Skip.

    The .npz must resolve inside its level folder, the PASCAL3D+ annotation it names inside
    Annotations/<cls>_imagenet/ and the image inside images/<folder>/ (common.inside).
    """
    try:
        inside(npz.parent, npz.name)  # a symlink out of the level folder
        ann = load_occlusion_annotation(npz)
    except OutsideRoot as exc:
        raise Skip(npz, f"unsafe path: {exc}") from None
    except AnnotationError as exc:
        raise Skip(npz, f"bad annotation: {unprefixed(exc, npz)}") from None
    # `source` is a path on the authors' machine; only its file name links to PASCAL3D+.
    stem = Path(ann.source.replace("\\", "/")).stem or npz.stem
    ann_dir = ctx.root / "Annotations" / f"{cls}_imagenet"
    source = Source(ann_dir, f"{stem}.mat", frozenset({cls}), named_by=npz)
    item = Item(stem, (source,), (root / "images" / folder,))
    conv = convert_item(item, ctx)
    frame = conv.frame
    if len(frame.objects) != 1:
        raise Skip(
            ann_dir / source.name,
            f"ambiguous: {len(frame.objects)} objects of {cls!r} for one object mask ({npz.name})",
        )
    if ann.mask.shape != (conv.height, conv.width):
        raise Skip(
            npz,
            f"bad annotation: mask shape {ann.mask.shape} differs from the image's "
            f"{(conv.height, conv.width)}",
        )
    full = ann.mask
    visible = full & ~ann.occluder_mask
    n_full = int(full.sum())
    obj = frame.objects[0]
    obj.info = gt_info_from_masks(full, visible)
    c2f = obj.c2f
    assert c2f is not None
    c2f.occ_ratio = (n_full - int(visible.sum())) / n_full if n_full else None
    c2f.level = fg if fg in (0, 1, 2, 3) else None
    c2f.extra["source"]["image"] = relative_name(conv.image_path, root)
    c2f.extra["source"]["occlusion_annotation"] = relative_name(npz, root)
    c2f.extra["occluded_pascal3d"] = {
        "fg_level": fg,
        "bg_level": bg,
        "folder": folder,
        "source": ann.source,
        "occluder_px": int(ann.occluder_mask.sum()),
    }
    return conv, full, visible
