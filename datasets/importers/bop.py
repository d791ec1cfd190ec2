"""`c2f import bop`: any BOP dataset (bop.felk.cvut.cz format) into ours, with a category map.

Source layout (BOP):

    <root>/models/models_info.json, obj_XXXXXX.ply (mm; textures beside them)
    <root>/<split>/<scene_id:06d>/scene_camera.json, scene_gt.json[, scene_gt_info.json]
                                 rgb/ (or gray/) <im_id:06d>.png|jpg
                                 mask/, mask_visib/ <im_id:06d>_<gt_id:06d>.png
                                 depth/<im_id:06d>.png  (uint16, depth_scale * mm)

Our format is BOP plus dataset.json and scene_gt_c2f.json, so labels are read with
`posecore.records.read_scene_labels` and written back unchanged; images, masks and model
files are copied byte for byte; scene and image ids are kept. Depth is skipped unless asked
for (then converted to our float32 EXR in metres: value * depth_scale / 1000; the written
camera's depth_scale is 1). Per object scene_gt_c2f.json gets the category from the map
(role "target"); objects whose obj_id is not in the map keep their place as occluders (role
"occluder", category "other", whose cuboid covers all unmapped models). occ_ratio =
1 - px_count_visib / px_count_all where scene_gt_info exists, with the level of the default
bins (posecore.levels.DEFAULT_LEVEL_BINS); trunc_ratio is unknown (None).

The object frames are BOP's (often origin at the model centre, axes arbitrary): dataset.json
keeps the default up / front axes (+z / -y), which a BOP model need not follow.

No file outside the source folders is read (common.inside, symlinks and ".." followed):
models_info.json resolving outside the models folder is an error; a model file (or a file
beside it) resolving outside it is not imported, with a warning (scenes showing that model are
skipped); a scene folder resolving outside the split folder, or a label, image, mask or depth
file resolving outside its scene folder, skips the scene with a warning naming the path. Every
model is read and checked before anything is written.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import trimesh

from datasets.importers.common import (
    IMAGE_EXTENSIONS,
    DatasetImportError,
    ImportSummary,
    OutputStage,
    OutsideRoot,
    check_split,
    existing_scene,
    inside,
    progress,
    read_image_file,
    remove_stale_scenes,
)
from posecore import records
from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.cuboid import cuboid_bounds
from posecore.levels import DEFAULT_LEVEL_BINS, level_of
from posecore.records import C2FInfo, CategoryInfo, DatasetInfo, ModelInfo, RecordError

#: Category of the objects not in the category map (written as occluders).
OTHER_CATEGORY = "other"


def parse_category_map(text: str) -> dict[int, str]:
    """The category map of `--category-map`: "1=mug,2=bowl" or a JSON / YAML file
    {obj_id: category}.

    Raises:
        DatasetImportError: a malformed map (naming the file or the entry).
    """
    path = Path(text)
    if path.suffix.lower() in (".json", ".yaml", ".yml") or path.is_file():
        try:
            raw_text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise DatasetImportError(f"{path}: cannot read the category map ({exc})") from None
        try:
            if path.suffix.lower() == ".json":
                data = json.loads(raw_text)
            else:
                import yaml

                data = yaml.safe_load(raw_text)
        except Exception as exc:  # json and yaml raise their own error types
            raise DatasetImportError(f"{path}: malformed category map ({exc})") from None
        if not isinstance(data, dict):
            raise DatasetImportError(f"{path}: expected a mapping obj_id -> category")
        items = list(data.items())
        where = str(path)
    else:
        items = []
        for part in (p for p in text.split(",") if p.strip()):
            if "=" not in part:
                raise DatasetImportError(
                    f"--category-map: expected obj_id=category entries, got {part!r}"
                )
            k, v = part.split("=", 1)
            items.append((k.strip(), v.strip()))
        where = "--category-map"
    out: dict[int, str] = {}
    for k, v in items:
        try:
            obj_id = int(k)
        except (TypeError, ValueError):
            raise DatasetImportError(f"{where}: obj_id {k!r} is not an integer") from None
        if not isinstance(v, str) or not v or v == OTHER_CATEGORY:
            raise DatasetImportError(
                f"{where}: obj_id {obj_id}: expected a category name (not {OTHER_CATEGORY!r}), "
                f"got {v!r}"
            )
        out[obj_id] = v
    if not out:
        raise DatasetImportError(f"{where}: the category map is empty")
    return out


#: The label files of a BOP scene folder (read by posecore.records.read_scene_labels).
SCENE_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_gt_c2f.json")


def _load_models(models_dir: Path) -> dict[int, dict[str, float]]:
    info_path = inside(models_dir, "models_info.json")  # OutsideRoot: a DatasetImportError
    try:
        data = records.read_json(info_path)
    except RecordError as exc:
        raise DatasetImportError(str(exc)) from None
    if not isinstance(data, dict):
        raise DatasetImportError(f"{info_path}: expected an object keyed by obj_id")
    out = {}
    for k, v in data.items():
        try:
            out[int(k)] = {kk: float(vv) for kk, vv in v.items() if isinstance(vv, int | float)}
        except (TypeError, ValueError, AttributeError):
            raise DatasetImportError(f"{info_path}[{k!r}]: malformed entry") from None
    return out


def _scene_images(scene: Path) -> Path | None:
    for sub in ("rgb", "gray"):
        if (scene / sub).is_dir():
            return scene / sub
    return None


def import_bop(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    split: str,
    category_map: dict[int, str],
    with_depth: bool = False,
    models_dir: str = "models",
    overwrite: bool = False,
) -> ImportSummary:
    """Import one split of a BOP dataset (see the module docstring).

    Args:
        root: the BOP dataset folder.
        out: the dataset folder to write.
        split: the BOP split folder (e.g. test, train_pbr); also the output split name.
        category_map: {obj_id: category}; other obj_ids become occluders.
        with_depth: convert depth/ PNGs to our EXR (metres).
        models_dir: the models folder to copy (models, models_cad, models_eval, ...).
        overwrite: replace an earlier import in `out`.

    Returns:
        The run's ImportSummary. `out` is written through common.OutputStage: complete when
        the run ends having imported some image, else left as it was.

    Raises:
        DatasetImportError: before anything is written: no models_info.json (or one resolving
            outside the models folder) or split folder, an obj_id of the map that the dataset
            lacks, a model file that is missing or does not parse, or an --out holding
            something else.
    """
    root, out = Path(root), Path(out)
    mdir = root / models_dir
    check_split(split)
    split_dir = root / split
    if not (mdir / "models_info.json").is_file() or not split_dir.is_dir():
        raise DatasetImportError(
            f"{root}: not a BOP dataset with split {split!r} (expected "
            f"{models_dir}/models_info.json and {split}/<scene_id>/scene_gt.json)"
        )
    models_info = _load_models(mdir)
    unknown = sorted(set(category_map) - set(models_info))
    if unknown:
        raise DatasetImportError(
            f"{mdir / 'models_info.json'}: obj_id(s) {unknown} of the category map are not "
            f"in the dataset (has {sorted(models_info)})"
        )
    config = {
        "importer": "bop",
        "root": str(root.resolve()),
        "models_dir": models_dir,
        "category_map": {str(k): v for k, v in sorted(category_map.items())},
        "with_depth": bool(with_depth),
    }
    stage = OutputStage(out, config, overwrite)
    summary = ImportSummary("bop", str(out), split)
    files, verts = _read_models(mdir, sorted(models_info), summary)
    models_info = {k: v for k, v in models_info.items() if k in verts}
    verts_by_cat: dict[str, list[np.ndarray]] = {}
    models = {}
    for obj_id, v in verts.items():
        cat = category_map.get(obj_id, OTHER_CATEGORY)
        verts_by_cat.setdefault(cat, []).append(v)
        models[obj_id] = ModelInfo(cat, f"obj_{obj_id:06d}")
    cats = {}
    for cat, vs in sorted(verts_by_cat.items()):
        lo, hi = cuboid_bounds(vs, coverage=0.99)
        # symmetry stays "none", whatever the name (posecore.pascal3d's table is not applied):
        # a BOP model's frame is its dataset's own, its z axis not the object's up axis
        # through the cuboid centre, so "zinf" about it would score the wrong turns.
        cats[cat] = CategoryInfo(cuboid_lower=lo.tolist(), cuboid_upper=hi.tolist())
    generator = {"name": "c2f import bop", "config": config, "seed": None, "splits": stage.splits}
    info = DatasetInfo(name=root.name, length_unit="m", categories=cats, models=models)
    info.generator = generator
    with stage.writing(summary) as work:
        # Models: copied as they are (BOP mm), plus files sharing their stem (textures).
        for f in files:
            records.atomic_write_bytes(work / "models" / f.name, f.read_bytes())
        records.write_models_info(work, models_info)
        records.write_dataset_info(work, info)
        n = _write_scenes(
            split_dir, work, split, set(models_info), category_map, with_depth, summary
        )
        stage.splits[split] = {"images": summary.images, "scenes": n}
        records.write_dataset_info(work, info)
    return summary


def _read_models(
    mdir: Path, obj_ids: list[int], summary: ImportSummary
) -> tuple[list[Path], dict[int, np.ndarray]]:
    """(the files to copy, {obj_id: vertices (N, 3) metres}) of the models, all read and
    checked before anything is written.

    A model file resolving outside `mdir` is left out with a warning, as is a file beside it
    (same stem) that does; its textures are not opened (the PLY is parsed from its bytes).

    Raises:
        DatasetImportError: a model file is missing or does not parse.
    """
    files: list[Path] = []
    verts = {}
    for obj_id in obj_ids:
        name = f"obj_{obj_id:06d}.ply"
        src = mdir / name
        try:
            inside(mdir, name)
        except OutsideRoot as exc:
            summary.skip(mdir / "models_info.json", f"unsafe path: model of obj_id {obj_id} {exc}")
            continue
        if not src.is_file():
            raise DatasetImportError(f"{src}: model file of obj_id {obj_id} not found")
        try:
            data = src.read_bytes()
            mesh = trimesh.load(io.BytesIO(data), file_type="ply", force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types on bad files
            raise DatasetImportError(f"{src}: cannot read the model ({exc})") from None
        verts[obj_id] = np.asarray(mesh.vertices) * METRES_PER_BOP_UNIT
        for f in sorted(mdir.glob(f"{src.stem}*")):
            try:
                inside(mdir, f.name)
            except OutsideRoot as exc:
                summary.warn(f, f"unsafe path: {exc}; not copied")
                continue
            if f.is_file():
                files.append(f)
    return files, verts


def _write_scenes(
    split_dir: Path,
    out: Path,
    split: str,
    obj_ids: set[int],
    category_map: dict[int, str],
    with_depth: bool,
    summary: ImportSummary,
) -> int:
    """Copy the scene folders of `split_dir` into `out/split` (ids kept), resuming finished
    ones; a bad scene is skipped with a warning naming the file. Returns the scenes present."""
    scenes = sorted(p for p in split_dir.iterdir() if p.is_dir() and p.name.isdigit())
    keep = set()
    for scene in progress(scenes, len(scenes), "import bop"):
        scene_id = int(scene.name)
        if existing_scene(out, split, scene_id):
            summary.kept += 1
            keep.add(scene_id)
            continue
        try:
            inside(split_dir, scene.name)
            for name in SCENE_FILES:
                inside(scene, name)
        except OutsideRoot as exc:
            summary.skip(scene, f"unsafe path: {exc}")
            continue
        try:
            frames = records.read_scene_labels(scene)
        except RecordError as exc:
            summary.skip(scene, f"bad annotation: {exc}")
            continue
        bad = sorted({o.obj_id for f in frames for o in f.objects} - obj_ids)
        if bad:
            summary.skip(
                scene,
                f"bad annotation: obj_id(s) {bad} not in models_info.json (or model refused)",
            )
            continue
        img_dir = _scene_images(scene)
        if img_dir is None:
            summary.skip(scene, "bad image: no rgb/ or gray/ folder")
            continue
        try:
            with records.scene_transaction(records.scene_dir(out, split, scene_id)) as tmp:
                n_frames = _copy_scene(scene, img_dir, tmp, frames, category_map, with_depth)
        except _BadFrame as exc:
            summary.skip(exc.path, exc.reason)
            continue
        keep.add(scene_id)
        summary.written += n_frames
        for f in frames:
            summary.objects += len(f.objects)
            summary.labelled += sum(o.cam_from_obj is not None for o in f.objects)
            summary.unlabelled += sum(o.cam_from_obj is None for o in f.objects)
    summary.removed_stale = remove_stale_scenes(out, split, keep)
    return len(keep)


class _BadFrame(Exception):
    def __init__(self, path: Path, reason: str):
        super().__init__(reason)
        self.path, self.reason = path, reason


def _copy_scene(
    scene: Path,
    img_dir: Path,
    tmp: Path,
    frames: list[records.FrameRecord],
    category_map: dict[int, str],
    with_depth: bool,
) -> int:
    """Copy one scene's images, masks (and depth) into `tmp` and write its labels.

    A bad image, or a file resolving outside `scene`, fails the whole scene (raises
    _BadFrame): scene files are written together.
    """

    def checked(path: Path) -> Path:
        try:
            return inside(scene, path.relative_to(scene))
        except OutsideRoot as exc:
            raise _BadFrame(scene, f"unsafe path: {exc}") from None

    for fr in frames:
        src = None
        for ext in IMAGE_EXTENSIONS:
            cand = img_dir / f"{fr.im_id:06d}{ext}"
            if cand.is_file():
                src = checked(cand)
                break
        if src is None:
            raise _BadFrame(img_dir / f"{fr.im_id:06d}.png", "bad image: file not found")
        try:
            data, width, height = read_image_file(src)
        except ValueError as exc:
            raise _BadFrame(src, f"bad image: {exc}") from None
        ext = ".png" if src.suffix.lower() == ".png" else ".jpg"
        records.atomic_write_bytes(records.rgb_path(tmp, fr.im_id, ext), data)
        for gt_id, obj in enumerate(fr.objects):
            for visible in (False, True):
                m = records.mask_path(scene, fr.im_id, gt_id, visible)
                if m.is_file():
                    checked(m)
                    dst = records.mask_path(tmp, fr.im_id, gt_id, visible)
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(m, dst)
            mapped = obj.obj_id in category_map
            occ = None
            if obj.info is not None and obj.info.px_count_all > 0:
                occ = 1.0 - obj.info.px_count_visib / obj.info.px_count_all
            obj.c2f = C2FInfo(
                category=category_map.get(obj.obj_id, OTHER_CATEGORY),
                instance=f"obj_{obj.obj_id:06d}",
                role="target" if mapped else "occluder",
                occ_ratio=occ,
                level=level_of(occ, DEFAULT_LEVEL_BINS) if occ is not None else None,
                extra={"source": {"dataset": "bop", "scene": scene.name, "im_id": fr.im_id}},
            )
        depth_src = scene / "depth" / f"{fr.im_id:06d}.png"
        if with_depth and depth_src.is_file():
            checked(depth_src)
            raw = cv2.imread(str(depth_src), cv2.IMREAD_UNCHANGED)
            if raw is None or raw.ndim != 2 or raw.shape != (height, width):
                raise _BadFrame(depth_src, "bad depth: not an (H, W) image of the rgb's size")
            depth_m = raw.astype(np.float64) * fr.camera.depth_scale * METRES_PER_BOP_UNIT
            records.write_depth(records.depth_path(tmp, fr.im_id), depth_m.astype(np.float32))
        # Our depth is metres in EXR: the BOP depth_scale no longer applies.
        fr.camera.depth_scale = 1.0
    records.write_scene_labels(tmp, frames)
    return len(frames)
