"""`c2f import pascal3d`, and the record format ObjectNet3D shares (its importer: objectnet3d.py;
the .mat reader: pascal3d_record.py).

Source layouts, read as released:

    PASCAL3D+_release1.1/
      Annotations/<cls>_<subset>/<name>.mat   one `record` per image; subset imagenet | pascal
      Images/<cls>_<subset>/<name>.JPEG|jpg
      CAD/<cls>/NN.off                        the category's CAD models; cad_index = int(NN)
      Image_sets/<cls>_imagenet_<split>.txt   image names, split train | val (imagenet subset)
      PASCAL/VOCdevkit/VOC2012/ImageSets/Main/<cls>_<split>.txt
                                              "name flag" lines (pascal subset); the images of
                                              a list that have an annotation file are imported
    ObjectNet3D/
      Annotations/<name>.mat, Images/<name>.JPEG, CAD/off/<cls>/NN.off,
      Image_sets/<split>.txt                  split train | val | test (| trainval, ...)

`--split all` imports every annotation file without reading a list. A `record` has
filename, size (width, height, depth) or ObjectNet3D's imgsize [width height depth], and
objects (one struct or a struct array) with class, bbox [x1 y1 x2 y2], viewpoint {azimuth,
elevation, theta (degrees), distance, focal, viewport, px, py, azimuth_coarse, ...},
cad_index (1-based), truncated, occluded, difficult.

Conventions decided here (each written once):

* Pixels: PASCAL3D+ px, py and bbox are MATLAB coordinates (1-based, pixel centres at
  integers); ours are 0-based, so px0 = px - 1, py0 = py - 1 (posecore.conventions).
* Camera: one K per image, f = focal * viewport (3000 px for PASCAL3D+), principal point at
  the image centre ((W - 1) / 2, (H - 1) / 2): the annotation knows no real principal point.
  The pose is `posecore.pascal3d.to_cam_from_obj(viewpoint, K)`, the exact ray-corrected view
  (docs/method.md section 7), so the object origin projects exactly to (px0, py0).
* Object frame: the CAD frame unchanged (z up, front toward -y, origin where the annotators
  put it; not re-centred, since every annotation refers to that origin).
* Units: one CAD unit is one code unit ("metre"), so 1000 in BOP files; dataset.json says
  length_unit "pascal3d_cad_unit" (or "objectnet3d_cad_unit").
* Scenes: one per image, im_id 0; scene_id = rank of the image name among the sorted
  candidates of the split (before any is read, so bad items leave gaps, not shifts). A PASCAL
  VOC image annotated under several categories is one scene holding the objects of each.
* obj_id = 1000 * k + cad_index, k = the 1-based rank of the category among all the release's
  CAD folders (stable whatever --categories); obj_id 1000 * k is "instance unknown" (objects
  without a usable cad_index; no PLY, instance "").
* An object without a distance (0 or missing) is kept unlabelled (cam_from_obj None), never
  guessed. Following the releases' own toolbox, a missing azimuth / elevation falls back to
  azimuth_coarse / elevation_coarse and a missing focal / viewport to 1 / the release's
  viewport (recorded in extra["pascal3d_defaults"]); a labelled viewpoint without theta, px
  or py is a bad annotation: the object is kept unlabelled with a warning.
* Paths: a record's filename, an image list's name and any file found in a release folder
  (which may be a symlink) are opened only if they resolve inside the folder they are
  relative to (Images/<cls>_<subset>/, Annotations/<cls>_<subset>/, CAD/<cls>/;
  common.inside); otherwise the image is skipped (a CAD model ignored) with a warning naming
  the file that named the path, and the path.
* scene_gt_c2f.json keeps extra["pascal3d_raw"] (the viewpoint as in the file: degrees,
  1-based px, py), extra["pascal3d_object"] (class, cad_index, bbox as in the file and
  bbox_xywh 0-based, truncated, occluded, difficult) and extra["source"] (files, relative to
  the root). No masks: PASCAL3D+ ships none.
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from datasets.importers.common import (
    DatasetImportError,
    ImportSummary,
    OutputStage,
    OutsideRoot,
    check_split,
    existing_scene,
    find_image,
    inside,
    progress,
    read_image_file,
    read_off,
    remove_stale_scenes,
    rgb_ext,
)
from datasets.importers.pascal3d_record import AnnotationError, _number, load_record
from posecore import records
from posecore.cuboid import cuboid_bounds
from posecore.pascal3d import PASCAL3D_VIEWPORT, Viewpoint, default_symmetry, to_cam_from_obj
from posecore.records import C2FInfo, CameraRecord, CategoryInfo, FrameRecord, ObjectRecord

PASCAL3D_SUBSETS = ("imagenet", "pascal")
#: obj_id = OBJ_ID_STRIDE * (category rank) + cad_index.
OBJ_ID_STRIDE = 1000


# --------------------------------------------------------------------------- conversion


def pascal3d_intrinsics(width: int, height: int, focal_px: float) -> np.ndarray:
    """K (3, 3) of a PASCAL3D+ image: focal `focal_px`, principal point at the image centre
    ((W - 1) / 2, (H - 1) / 2) in 0-based pixel-centre coordinates."""
    return np.array(
        [[focal_px, 0.0, (width - 1) / 2.0], [0.0, focal_px, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
    )


def _wrap_pi(a: float) -> float:
    """Angle in (-pi, pi]."""
    a = math.remainder(a, 2.0 * math.pi)
    return math.pi if a <= -math.pi else a


def viewpoint_from_annotation(
    raw: dict[str, Any] | None, default_viewport: float = PASCAL3D_VIEWPORT
) -> tuple[Viewpoint | None, list[str]]:
    """Our Viewpoint (radians, 0-based px, py, focal in px) of an annotated viewpoint (degrees,
    1-based px, py), and the fields filled by the release toolbox's defaults.

    Returns (None, []) for an object without a distance (0 or missing): unlabelled.

    Raises:
        AnnotationError: a viewpoint with a distance but without theta, px or py (or a bad
            focal).
    """
    if raw is None:
        return None, []
    d = _number(raw.get("distance"))
    if d is None or d <= 0:
        return None, []
    defaults = []
    values: dict[str, float | None] = {}
    for key in ("azimuth", "elevation"):
        values[key] = _number(raw.get(key))
        if values[key] is None and _number(raw.get(f"{key}_coarse")) is not None:
            values[key] = _number(raw.get(f"{key}_coarse"))
            defaults.append(f"{key}={key}_coarse")
    for key in ("theta", "px", "py"):
        values[key] = _number(raw.get(key))
    missing = [k for k, v in values.items() if v is None]
    if missing:
        raise AnnotationError(f"viewpoint.{missing[0]}: missing field (distance is {d:g})")
    focal = _number(raw.get("focal"))
    if focal is None:
        focal = 1.0
        defaults.append("focal=1")
    viewport = _number(raw.get("viewport"))
    if viewport is None:
        viewport = float(default_viewport)
        defaults.append(f"viewport={default_viewport:g}")
    f = focal * viewport
    if not f > 0:
        raise AnnotationError(f"viewpoint.focal: expected focal * viewport > 0, got {f:g}")
    v = {k: float(x) for k, x in values.items() if x is not None}
    vp = Viewpoint(
        azimuth=math.radians(v["azimuth"]) % (2.0 * math.pi),
        elevation=math.radians(v["elevation"]),
        theta=_wrap_pi(math.radians(v["theta"])),
        distance=d,
        px=v["px"] - 1.0,  # MATLAB 1-based -> 0-based pixel centres
        py=v["py"] - 1.0,
        focal=f,
    )
    return vp, defaults


def bbox_xywh_from_matlab(bbox: list[float] | None) -> list[float] | None:
    """[x, y, w, h] (0-based, pixels) of a MATLAB [x1 y1 x2 y2] box (1-based, inclusive)."""
    if bbox is None or any(b is None for b in bbox):
        return None
    x1, y1, x2, y2 = (float(b) for b in bbox)
    return [x1 - 1.0, y1 - 1.0, x2 - x1 + 1.0, y2 - y1 + 1.0]


# --------------------------------------------------------------------------- CAD models


@dataclass
class CadTable:
    """CAD models of the imported categories and their obj_ids.

    Attributes:
        ranks: 1-based rank of every category of the release (sorted CAD folder names).
        models: {category: {cad_index: (vertices (N, 3) CAD units, faces (F, 3))}}.
    """

    ranks: dict[str, int]
    models: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]]

    def obj_id(self, category: str, cad_index: int | None) -> int:
        """obj_id of a CAD model; the category's "instance unknown" id when it has none."""
        base = OBJ_ID_STRIDE * self.ranks[category]
        if cad_index is None or cad_index not in self.models.get(category, {}):
            return base
        return base + cad_index

    def instance(self, category: str, cad_index: int | None) -> str:
        if cad_index is None or cad_index not in self.models.get(category, {}):
            return ""
        return f"{cad_index:02d}"


def load_cad_table(
    cad_dir: Path, all_categories: list[str], categories: list[str], summary: ImportSummary
) -> CadTable:
    """Read `cad_dir/<cls>/NN.off` for the imported categories.

    A model that fails to read, or that resolves outside `cad_dir/<cls>/` (a symlink), is
    skipped with a warning (its objects get the "instance unknown" id); a category without
    any readable model is an error (no cuboid).
    """
    ranks = {c: i + 1 for i, c in enumerate(sorted(all_categories))}
    models: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    for cat in categories:
        models[cat] = {}
        for p in sorted((cad_dir / cat).glob("*.off")):
            try:
                inside(cad_dir / cat, p.name)
            except OutsideRoot as exc:
                summary.warn(p, f"unsafe path: {exc}; ignored")
                continue
            if not p.stem.isdigit() or int(p.stem) < 1:
                summary.warn(p, "not a CAD model name NN.off; ignored")
                continue
            if int(p.stem) >= OBJ_ID_STRIDE:
                summary.warn(p, f"cad_index >= {OBJ_ID_STRIDE} is not supported; ignored")
                continue
            try:
                models[cat][int(p.stem)] = read_off(p)
            except ValueError as exc:
                summary.warn(p, f"bad CAD model ({exc}); ignored")
        if not models[cat]:
            raise DatasetImportError(f"{cad_dir / cat}: no readable CAD model NN.off of {cat!r}")
    return CadTable(ranks, models)


def write_models_and_info(
    out: Path,
    table: CadTable,
    name: str,
    length_unit: str,
    generator: dict[str, Any],
    files: tuple[str, ...] = ("rgb",),
    with_models: bool = True,
) -> None:
    """models/obj_*.ply (BOP mm: one CAD unit = 1000), models_info.json and dataset.json with
    each category's cuboid (the shortest per-axis interval holding 99% of the vertices of all
    its CAD models, docs/method.md section 2) and symmetry (posecore.pascal3d.default_symmetry:
    bottle zinf, the others none). `with_models=False` rewrites dataset.json only."""
    infos = {}
    cats = {}
    mdl = {}
    for cat in sorted(table.models):
        for cad, (v, f) in sorted(table.models[cat].items()):
            obj_id = table.obj_id(cat, cad)
            if with_models:
                records.write_model(out, obj_id, v, f)
                infos[obj_id] = records.model_info_from_vertices(v)
            mdl[obj_id] = records.ModelInfo(cat, table.instance(cat, cad))
        mdl[table.obj_id(cat, None)] = records.ModelInfo(cat, "")
        lower, upper = cuboid_bounds([v for v, _ in table.models[cat].values()], coverage=0.99)
        # The symmetry from the one table (bottle: zinf). It is about z, which is up in
        # PASCAL3D+'s and ObjectNet3D's CAD frames, so the table's axis is the models' axis.
        cats[cat] = CategoryInfo(
            cuboid_lower=lower.tolist(),
            cuboid_upper=upper.tolist(),
            symmetry=default_symmetry(cat),
        )
    if with_models:
        records.write_models_info(out, infos)
    records.write_dataset_info(
        out,
        records.DatasetInfo(
            name=name,
            length_unit=length_unit,
            categories=cats,
            models=dict(sorted(mdl.items())),
            generator=generator,
            files=files,
        ),
    )


# --------------------------------------------------------------------------- one image


@dataclass(frozen=True)
class Source:
    """One annotation file of an item: `folder / name`, opened only if it resolves inside
    `folder`; `take` = the categories to take from it (None = every imported category);
    `named_by` = the file that named it (an image list, an occlusion .npz), for warnings."""

    folder: Path
    name: str
    take: frozenset[str] | None = None
    named_by: Path | None = None


@dataclass(frozen=True)
class Item:
    """One candidate image: its annotation files and the folders the image may be in (its
    record's file name must resolve inside the folder it is found in)."""

    name: str
    sources: tuple[Source, ...]
    image_dirs: tuple[Path, ...]


@dataclass
class Converted:
    """One converted image: its frame, the image bytes as in the source and where they are."""

    frame: FrameRecord
    data: bytes
    ext: str
    width: int
    height: int
    image_path: Path


class Skip(Exception):
    def __init__(self, path: Path, reason: str, quiet: bool = False):
        super().__init__(reason)
        self.path, self.reason, self.quiet = path, reason, quiet


@dataclass
class Context:
    root: Path
    dataset: str
    table: CadTable
    categories: frozenset[str]
    default_viewport: float
    summary: ImportSummary
    quiet_empty: bool  # ObjectNet3D: most images hold none of the chosen categories


def relative_name(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def unprefixed(exc: Exception, path: Path) -> str:
    """An error message without its leading "path: " (the skip names the file already)."""
    msg = str(exc)
    return msg[len(f"{path}: ") :] if msg.startswith(f"{path}: ") else msg


def convert_item(item: Item, ctx: Context) -> Converted:
    """Convert one image and its annotations; raises Skip for a bad item.

    No file outside the item's folders is read: an annotation file, or the image its record
    names, that resolves outside its folder (`common.inside`) skips the item, naming the file
    that named the path and the path.
    """
    recs = []
    for src in item.sources:
        try:
            mat = inside(src.folder, src.name)
        except OutsideRoot as exc:
            raise Skip(src.named_by or src.folder / src.name, f"unsafe path: {exc}") from None
        try:
            recs.append((load_record(mat), src.take))
        except AnnotationError as exc:
            raise Skip(mat, f"bad annotation: {unprefixed(exc, mat)}") from None
    first = recs[0][0]
    img_path = None
    for folder in item.image_dirs:
        try:
            img_path = inside(folder, first.filename)
            if not img_path.is_file():  # the same name with another extension, if any
                found = find_image(folder, Path(first.filename).stem)
                img_path = None if found is None else inside(folder, found.name)
        except OutsideRoot as exc:
            raise Skip(first.path, f"unsafe path: record.filename {exc}") from None
        if img_path is not None:
            break
    if img_path is None:
        raise Skip(first.path, f"image not found: {item.image_dirs[0] / first.filename}")
    try:
        data, width, height = read_image_file(img_path)
    except ValueError as exc:
        raise Skip(img_path, f"bad image: {exc}") from None
    if first.width and first.height and (first.width, first.height) != (width, height):
        ctx.summary.warn(
            first.path,
            f"record size {first.width}x{first.height} differs from the image's "
            f"{width}x{height} ({img_path.name}); using the image's",
        )
    chosen = []
    for rec, take in recs:
        for o in rec.objects:
            if o.category in (take if take is not None else ctx.categories):
                chosen.append((rec, o))
            elif o.category not in ctx.categories:
                # (A VOC image's object of another imported category comes from that
                # category's own annotation file: not dropped.)
                ctx.summary.dropped_objects += 1
    if not chosen:
        raise Skip(first.path, "no objects of the imported categories", quiet=ctx.quiet_empty)
    vps = []
    for rec, o in chosen:
        try:
            vps.append(viewpoint_from_annotation(o.viewpoint, ctx.default_viewport))
        except AnnotationError as exc:
            ctx.summary.warn(rec.path, f"object {o.index + 1}: {exc}; kept unlabelled")
            vps.append((None, []))
    focals = sorted({vp.focal for vp, _ in vps if vp is not None})
    if focals and focals[-1] - focals[0] > 1e-9 * focals[-1]:
        raise Skip(first.path, f"bad annotation: objects disagree on focal * viewport {focals}")
    # An image with no labelled object still needs a K: the release's usual focal length.
    K = pascal3d_intrinsics(width, height, focals[0] if focals else ctx.default_viewport)
    objects = []
    for (rec, o), (vp, defaults) in zip(chosen, vps, strict=True):
        known = o.cad_index is not None and o.cad_index in ctx.table.models[o.category]
        if vp is not None and not known:
            ctx.summary.warn(
                rec.path,
                f"object {o.index + 1}: cad_index {o.cad_index} has no CAD model in "
                f"CAD/{o.category}/; labelled with the category's unknown-instance obj_id",
            )
        extra: dict[str, Any] = {
            "source": {
                "dataset": ctx.dataset,
                "annotation": relative_name(rec.path, ctx.root),
                "image": relative_name(img_path, ctx.root),
                "object_index": o.index,
            },
            "pascal3d_raw": o.viewpoint,
            "pascal3d_object": {
                "class": o.category,
                "cad_index": o.cad_index,
                "bbox": o.bbox,
                "bbox_xywh": bbox_xywh_from_matlab(o.bbox),
                "truncated": o.truncated,
                "occluded": o.occluded,
                "difficult": o.difficult,
            },
        }
        if defaults:
            extra["pascal3d_defaults"] = defaults
        objects.append(
            ObjectRecord(
                obj_id=ctx.table.obj_id(o.category, o.cad_index),
                cam_from_obj=None if vp is None else to_cam_from_obj(vp, K),
                c2f=C2FInfo(
                    category=o.category,
                    instance=ctx.table.instance(o.category, o.cad_index),
                    viewpoint=vp,
                    extra=extra,
                ),
            )
        )
    frame = FrameRecord(0, CameraRecord(K), objects)
    return Converted(frame, data, rgb_ext(img_path), width, height, img_path)


def run_items(items: list[Item], ctx: Context, out: Path, split: str) -> None:
    """Write one scene per item (scene_id = index), resuming finished ones."""
    summary = ctx.summary
    keep = set()
    for scene_id, item in enumerate(progress(items, len(items), f"import {ctx.dataset}")):
        if existing_scene(out, split, scene_id):
            summary.kept += 1
            keep.add(scene_id)
            continue
        try:
            conv = convert_item(item, ctx)
        except Skip as s:
            if s.quiet:
                continue
            summary.skip(s.path, s.reason)
            continue
        frame = conv.frame
        with records.scene_transaction(records.scene_dir(out, split, scene_id)) as tmp:
            records.atomic_write_bytes(records.rgb_path(tmp, 0, conv.ext), conv.data)
            records.write_scene_labels(tmp, [frame])
        keep.add(scene_id)
        summary.written += 1
        summary.objects += len(frame.objects)
        n_lab = sum(o.cam_from_obj is not None for o in frame.objects)
        summary.labelled += n_lab
        summary.unlabelled += len(frame.objects) - n_lab
    summary.removed_stale = remove_stale_scenes(out, split, keep)


def read_list(path: Path) -> list[str]:
    """Image names of a list file (first token of each non-empty line)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise DatasetImportError(f"{path}: cannot read the image list ({exc})") from None
    return [ln.split()[0] for ln in lines if ln.strip()]


@dataclass(frozen=True)
class Release:
    """What differs between the imports of the record format (PASCAL3D+, ObjectNet3D,
    OccludedPASCAL3D+ labelled from PASCAL3D+).

    Attributes:
        importer: the `c2f import` source name (summary, generator "c2f import <importer>").
        name: dataset.json's name.
        dataset: the release whose annotations are read, "pascal3d" or "objectnet3d":
            extra["source"]["dataset"] of each object, and the CAD unit (length_unit).
        root: that release's folder (extra["source"] paths are relative to it).
        cad_dir: the folder of its category folders of NN.off models.
        default_viewport: the release toolbox's viewport, for records without one.
        quiet_empty: images holding none of the chosen categories are passed over silently.
        files: the per-image files every imported image has (dataset.json `files`, checked by
            `c2f check`): rgb only for PASCAL3D+ and ObjectNet3D (they ship no masks).
    """

    importer: str
    name: str
    dataset: str
    root: Path
    cad_dir: Path
    default_viewport: float
    quiet_empty: bool = False
    files: tuple[str, ...] = ("rgb",)

    @property
    def length_unit(self) -> str:
        return f"{self.dataset}_cad_unit"


def import_records(
    release: Release,
    out: Path,
    split: str,
    categories: list[str],
    config: dict[str, Any],
    overwrite: bool,
    source_list: str,
    write_split: Callable[[Context, Path, str], None],
) -> ImportSummary:
    """Import the `categories` of `release` into split `split` of `out`, the scenes written
    by `write_split`.

    Checks `out` against `config` (the importer options, recorded as generator.config) and
    reads the CAD models before writing anything (either may raise DatasetImportError);
    then, in the staging folder of `out` (common.OutputStage: put in place only when the
    split has images, else `out` is left as it was), writes models/ and dataset.json, calls
    `write_split(ctx, folder, split)` to write the split's scenes and count them in
    `ctx.summary`, and rewrites dataset.json with the split's statistics (`source_list` names
    the image lists read).
    """
    stage = OutputStage(out, config, overwrite)
    summary = ImportSummary(release.importer, str(out), split)
    all_cats = sorted(p.name for p in release.cad_dir.iterdir() if p.is_dir())
    table = load_cad_table(release.cad_dir, all_cats, categories, summary)
    generator = {
        "name": f"c2f import {release.importer}",
        "config": config,
        "seed": None,
        # The CAD models are a few shapes per category aligned by annotators, not the
        # instances: `c2f check` judges their projections with a looser IoU.
        "approximate_models": True,
        "splits": stage.splits,
    }
    info = (table, release.name, release.length_unit, generator, release.files)
    with stage.writing(summary) as folder:
        write_models_and_info(folder, *info)
        ctx = Context(
            release.root,
            release.dataset,
            table,
            frozenset(categories),
            release.default_viewport,
            summary,
            release.quiet_empty,
        )
        write_split(ctx, folder, split)
        stage.splits[split] = {"images": summary.images, "list": source_list}
        write_models_and_info(folder, *info, with_models=False)
    return summary


# --------------------------------------------------------------------------- PASCAL3D+


def pascal3d_categories(root: Path, subset: str, categories: list[str] | None) -> list[str]:
    """Validate the release root and the requested categories (default: all of the subset)."""
    missing = [d for d in ("Annotations", "Images", "CAD") if not (root / d).is_dir()]
    if missing:
        raise DatasetImportError(
            f"{root}: not a PASCAL3D+ release (missing {', '.join(m + '/' for m in missing)}; "
            "expected Annotations/<cls>_<subset>/, Images/<cls>_<subset>/ and CAD/<cls>/)"
        )
    if subset not in PASCAL3D_SUBSETS:
        raise DatasetImportError(f"--subset: expected one of {PASCAL3D_SUBSETS}, got {subset!r}")
    available = sorted(
        p.name[: -len(subset) - 1]
        for p in (root / "Annotations").glob(f"*_{subset}")
        if p.is_dir() and (root / "CAD" / p.name[: -len(subset) - 1]).is_dir()
    )
    if categories is None:
        if not available:
            raise DatasetImportError(
                f"{root / 'Annotations'}: no <cls>_{subset}/ folder with a CAD/<cls>/ folder"
            )
        return available
    for c in categories:
        if c not in available:
            where = root / "Annotations" / f"{c}_{subset}"
            if where.is_dir():
                where = root / "CAD" / c
            raise DatasetImportError(
                f"{where}: category {c!r} is not in this release (available: {available})"
            )
    return sorted(set(categories))


def _pascal3d_list(root: Path, subset: str, split: str, cat: str) -> Path:
    if subset == "imagenet":
        return root / "Image_sets" / f"{cat}_imagenet_{split}.txt"
    return root / "PASCAL" / "VOCdevkit" / "VOC2012" / "ImageSets" / "Main" / f"{cat}_{split}.txt"


def import_pascal3d(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    split: str = "train",
    subset: str = "imagenet",
    categories: list[str] | None = None,
    overwrite: bool = False,
) -> ImportSummary:
    """Import a PASCAL3D+ release (see the module docstring for layouts and conventions).

    Args:
        root: the release folder (PASCAL3D+_release1.1).
        out: the dataset folder to write (created; resumed when it holds the same import).
        split: list to read (train | val, from Image_sets/ or the VOC lists) or "all"
            (every annotation file); also the output split folder name.
        subset: "imagenet" or "pascal".
        categories: category names (default: every category of the subset).
        overwrite: replace an earlier import in `out`.

    Returns:
        The run's ImportSummary (bad items are skipped with a warning naming the file; an
        image or annotation path resolving outside its folder is a bad item). `out` is written
        through common.OutputStage: complete when the run ends having imported some image,
        else left as it was.

    Raises:
        DatasetImportError: `root` is not a PASCAL3D+ release, a category or a list is
            missing, or `out` holds something else.
    """
    root, out = Path(root), Path(out)
    check_split(split)
    cats = pascal3d_categories(root, subset, categories)
    by_name: dict[str, list[tuple[Source, str]]] = defaultdict(list)
    lists = []
    for cat in cats:
        ann_dir = root / "Annotations" / f"{cat}_{subset}"
        list_path = None
        if split == "all":
            names = sorted(p.stem for p in ann_dir.glob("*.mat"))
        else:
            list_path = _pascal3d_list(root, subset, split, cat)
            if not list_path.is_file():
                raise DatasetImportError(
                    f"{list_path}: image list of split {split!r} not found "
                    "(use --split all to import every annotation file)"
                )
            lists.append(relative_name(list_path, root))
            names = read_list(list_path)
        for n in names:
            # VOC lists name every VOC image; only those showing the class have an annotation.
            if subset == "pascal" and not (ann_dir / f"{n}.mat").is_file():
                continue
            by_name[n].append((Source(ann_dir, f"{n}.mat", frozenset({cat}), list_path), cat))
    items = [
        Item(
            name=n,
            sources=tuple(src for src, _ in by_name[n]),
            image_dirs=tuple(root / "Images" / f"{c}_{subset}" for _, c in by_name[n]),
        )
        for n in sorted(by_name)
    ]
    config = {"importer": "pascal3d", "root": str(root.resolve()), "subset": subset}
    config["categories"] = cats
    release = Release(
        "pascal3d", f"pascal3d-{subset}", "pascal3d", root, root / "CAD", PASCAL3D_VIEWPORT
    )
    write, source_list = partial(run_items, items), ",".join(lists) or "all"
    return import_records(release, out, split, cats, config, overwrite, source_list, write)
