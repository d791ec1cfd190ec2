"""`c2f check DIR`: validate a dataset (docs/design.md, "The dataset format").

What is checked, per file (each problem is a `Defect` naming the file, relative to DIR):

* dataset.json and every label JSON parse and validate (posecore.records readers: a missing
  field, a non-finite number, a non-orthonormal rotation, a truncated file all raise a
  RecordError naming the file and field); models/models_info.json matches the PLY files and
  their bounds; every obj_id of a label is in dataset.json and its category agrees (and, in
  a c2f synth dataset, has its model).
* Per image: the rgb file exists and decodes; K is a pinhole matrix; depth (when present) has
  the image size, finite values >= 0; a BOP depth PNG (depth/<im_id>.png, when present) is
  16-bit single-channel of the image size and, times scene_camera.json's depth_scale, gives
  the EXR's depth in millimetres within one depth_scale quantum (0 exactly where the EXR has
  no depth); poses are in front of the camera; a viewpoint in
  scene_gt_c2f.json is the same pose as cam_R_m2c / cam_t_m2c (posecore.pascal3d, one K).
* Masks: of the rgb's size; each visible mask inside its full mask; visible masks disjoint
  between the objects of an image; no mask file without an object.
* Multi-view scenes (datasets.check_views): every object's world pose, each view's
  cam_R_w2c / cam_t_w2c composed with its pose, is the same in every view.
* Label maps (datasets.check_label_maps): NOCS re-projected through depth and pose equals the
  stored NOCS; normals are unit vectors facing the camera.
* Declared files: a depth EXR, depth PNG, full mask, visible mask or label map that
  dataset.json's `files` declares
  (posecore.records.DatasetInfo.files) is required for every image / object: a missing one is
  a defect. Undeclared kinds (all of them for datasets written before `files` existed) are
  optional and checked where present; the summary says once, per kind, when a dataset has none
  of them ("no amodal masks in this dataset") or only some.
* Ratios: scene_gt_info px counts, bbox_visib and visib_fract agree with the masks;
  occ_ratio = (|mask| - |mask_visib|) / |mask| (or 1 - visib_fract without masks); level is
  the bin of occ_ratio (posecore.levels.DEFAULT_LEVEL_BINS, or the bins dataset.json's generator
  recorded: generator.level_bins or config.occlusion.bins, through source.generator for
  derived datasets).
* Labels project onto masks: each labelled object with a full mask is rasterized at its pose
  (posecore.diff.rasterize, imported only here) from its model in models/ — IoU with the mask
  >= 0.9 (0.5 for datasets whose generator, or a source's, says approximate_models, e.g.
  PASCAL3D+ with its few aligned CAD shapes per category) — or, without a model file, from
  the category cuboid, which must cover >= 90% (70%) of the mask. The figures are reported.

Exit codes (docs/design.md, "Command line"): 0 with a one-line OK summary; 1 with a report
listing every defect (a dataset that was read, and failed the check); 2 for bad input, with
one line on stderr: DIR is not a folder, or holds neither dataset.json nor any
<split>/<scene_id>/ folder (not a dataset at all), or a bad option.

The report (`Defect`, `CheckReport`) is datasets.check_report's; what a generator chain
recorded (approximate models, level bins), datasets.provenance's.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from datasets import check_label_maps, check_views
from datasets.check_report import CheckReport, Defect
from datasets.provenance import generator_chain, parse_level_bins, recorded_level_bins
from posecore import records
from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.levels import DEFAULT_LEVEL_BINS, level_of
from posecore.pascal3d import to_cam_from_obj
from posecore.records import DatasetInfo, FrameRecord, ObjectRecord, RecordError

#: IoU of a model's projection with the full mask, for exact models and approximate ones.
MIN_IOU, MIN_IOU_APPROXIMATE = 0.9, 0.5
#: Share of the full mask inside the projected category cuboid (no model file).
MIN_CUBOID_COVERAGE, MIN_CUBOID_COVERAGE_APPROXIMATE = 0.9, 0.7
#: Tolerances: ratios (absolute), rotation orthonormality, viewpoint vs pose.
RATIO_TOL = 1e-3
ROTATION_TOL = 1e-4
VIEWPOINT_ROT_TOL = 1e-5  # radians
VIEWPOINT_T_TOL = 1e-5  # relative to the distance


# A file named at the start of a RecordError message: up to an extension followed by the end,
# ": ", "[" (an index) or "." (a field), e.g. "scene_gt.json[0][1].cam_R_m2c: ...".
_PATH_RE = re.compile(
    r"^(?P<path>.*?\.(?:json|png|jpg|jpeg|exr|ply))(?=$|:|\[|\.[a-z_])(?P<rest>.*)$", re.DOTALL
)


_bbox = records.bbox_of_mask


#: What the summary calls each optional per-image file kind, and what it is counted over.
_KIND_NAMES = {
    "depth": ("depth", "image(s)"),
    "depth_png": ("BOP depth PNGs", "image(s)"),
    "mask": ("amodal masks", "object(s)"),
    "mask_visib": ("visible masks", "object(s)"),
    **check_label_maps.KIND_NAMES,
}


class _Checker:
    def __init__(self, root: Path, project: bool, level_bins, min_iou: float | None):
        self.root = root
        self.report = CheckReport(str(root))
        self.project = project
        self.info: DatasetInfo | None = None
        self.level_bins = level_bins
        self.min_iou = min_iou
        self.min_coverage = MIN_CUBOID_COVERAGE
        self.meshes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        #: obj_ids listed in models/models_info.json
        self.model_ids: set[int] = set()
        self.cuboids: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        #: the per-image kinds dataset.json declares (required), or None (undeclared)
        self.declared: frozenset[str] | None = None
        #: per optional kind: files looked for, files found
        self.wanted: Counter[str] = Counter()
        self.found: Counter[str] = Counter()

    # ------------------------------------------------------------------ reporting

    def rel(self, path: Path | str) -> str:
        p = Path(path)
        try:
            return p.relative_to(self.root).as_posix()
        except ValueError:
            return str(p)

    def defect(self, path: Path | str, message: str) -> None:
        self.report.defects.append(Defect(self.rel(path), message))

    def record_error(self, exc: RecordError, fallback: Path) -> None:
        """A RecordError as a defect of the file its message names."""
        msg = str(exc)
        prefix = str(self.root) + "/"
        msg = msg.replace(prefix, "")
        m = _PATH_RE.match(msg)
        if m and not m["path"].startswith(" "):
            self.report.defects.append(Defect(m["path"], m["rest"].lstrip(": ") or "invalid"))
        else:
            self.defect(fallback, msg)

    def _guarded(self, check: Callable[[], None], where: Path) -> None:
        """Run one check; an error no reader foresaw (a value of a type or range nothing
        validates) is a defect of `where`, never a traceback of `c2f check`."""
        try:
            check()
        except RecordError as exc:
            self.record_error(exc, where)
        except Exception as exc:  # noqa: BLE001 - the rule: no input makes check raise
            self.defect(where, f"unreadable ({type(exc).__name__}: {' '.join(str(exc).split())})")

    # ------------------------------------------------------------------ dataset level

    def run(self, show_progress: bool) -> CheckReport:
        if not self.root.is_dir():
            self.report.defects.append(Defect(str(self.root), "dataset folder not found"))
            return self.report
        try:
            self.info = records.read_dataset_info(self.root)
        except RecordError as exc:
            self.record_error(exc, self.root / "dataset.json")
        if self.info is not None and self.info.files is not None:
            self.declared = frozenset(self.info.files)
        chain = generator_chain(self.info.generator if self.info else None)
        approximate = any(bool(g.get("approximate_models")) for g in chain)
        if self.level_bins is None:
            self.level_bins = self._bins_from(
                recorded_level_bins(self.info.generator if self.info else None)
            )
        if self.min_iou is None:
            self.min_iou = MIN_IOU_APPROXIMATE if approximate else MIN_IOU
        if approximate:
            self.min_coverage = MIN_CUBOID_COVERAGE_APPROXIMATE
        self._guarded(self._check_models, self.root / "models")
        scenes = []
        for split in sorted(p for p in self.root.iterdir() if p.is_dir()):
            if split.name == "models" or split.name.startswith("."):
                continue
            found = sorted(p for p in split.iterdir() if p.is_dir() and p.name.isdigit())
            if found:
                self.report.splits += 1
                scenes += found
        if not scenes:
            self.defect(self.root, "no scenes (expected <split>/<scene_id:06d>/ folders)")
        from tqdm import tqdm

        bar = tqdm(scenes, desc="c2f check", unit="scene", disable=None if show_progress else True)
        for scene in bar:
            self._guarded(lambda scene=scene: self._check_scene(scene), scene)
        self._note_optional_files()
        return self.report

    def _note_optional_files(self) -> None:
        """One note per undeclared kind that some or all images lack (declared kinds were
        required file by file)."""
        for kind, (name, unit) in _KIND_NAMES.items():
            if self.declared is not None and kind in self.declared:
                continue
            wanted, found = self.wanted[kind], self.found[kind]
            if not wanted or found == wanted:
                continue
            if found == 0:
                self.report.notes.append(f"no {name} in this dataset")
            else:
                self.report.notes.append(
                    f"{name} for {found} of {wanted} {unit} only (dataset.json does not "
                    "declare them, so the others are not required)"
                )

    def _required(self, kind: str) -> bool:
        return self.declared is not None and kind in self.declared

    def _missing(self, path: Path, kind: str) -> None:
        """A file of `kind` that is not there: a defect where dataset.json declares the kind."""
        if self._required(kind):
            what = "every image" if kind in ("depth", "depth_png") else "every object"
            self.defect(path, f"file not found (dataset.json declares {kind!r} for {what})")

    def _bins_from(self, value: Any) -> dict[int, tuple[float, float]]:
        """Level bins {level: (lo, hi)} from recorded data (a {level: [lo, hi]} mapping or a
        list indexed by level)."""
        if value is None:
            return dict(DEFAULT_LEVEL_BINS)
        try:
            return parse_level_bins(value)
        except ValueError:
            self.defect(self.root / "dataset.json", f"generator level bins: malformed {value!r}")
            return dict(DEFAULT_LEVEL_BINS)

    def _check_models(self) -> None:
        mdir = self.root / "models"
        info_path = mdir / "models_info.json"
        if not mdir.is_dir():
            return
        try:
            data = records.read_json(info_path)
        except RecordError as exc:
            self.record_error(exc, info_path)
            return
        if not isinstance(data, dict):
            self.defect(info_path, "expected an object keyed by obj_id")
            return
        listed = set()
        for key, entry in data.items():
            where = f"[{key}]"
            if not key.isdigit():
                self.defect(info_path, f"{where}: expected an integer obj_id key")
                continue
            obj_id = int(key)
            listed.add(obj_id)
            self.model_ids.add(obj_id)
            if self.info is not None and obj_id not in self.info.models:
                self.defect(info_path, f"{where}: obj_id {obj_id} is not in dataset.json models")
            need = ["diameter"] + [f"{p}_{a}" for p in ("min", "size") for a in "xyz"]
            if not isinstance(entry, dict) or not all(
                isinstance(entry.get(k), int | float) and np.isfinite(entry.get(k)) for k in need
            ):
                self.defect(info_path, f"{where}: expected finite numbers {need}")
                continue
            ply = records.model_path(self.root, obj_id)
            if not ply.is_file():
                self.defect(ply, f"model file of obj_id {obj_id} (in models_info.json) not found")
                continue
            mesh = self._load_ply(ply)
            if mesh is None:
                continue
            v_mm = mesh[0] / METRES_PER_BOP_UNIT
            lo, size = v_mm.min(0), v_mm.max(0) - v_mm.min(0)
            tol = 1e-3 * max(1.0, float(entry["diameter"]))
            want_lo = np.array([entry[f"min_{a}"] for a in "xyz"])
            want_size = np.array([entry[f"size_{a}"] for a in "xyz"])
            if np.abs(lo - want_lo).max() > tol or np.abs(size - want_size).max() > tol:
                self.defect(
                    info_path,
                    f"{where}: bounds min {want_lo.round(3).tolist()} size "
                    f"{want_size.round(3).tolist()} disagree with {ply.name} (min "
                    f"{lo.round(3).tolist()} size {size.round(3).tolist()})",
                )
            self.meshes[obj_id] = mesh
        for ply in sorted(mdir.glob("obj_*.ply")):
            stem = ply.stem[4:]
            if stem.isdigit() and int(stem) not in listed:
                self.defect(ply, "model file without a models_info.json entry")

    def _load_ply(self, ply: Path) -> tuple[np.ndarray, np.ndarray] | None:
        import trimesh

        try:
            mesh = trimesh.load(ply, force="mesh", process=False)
            v = np.asarray(mesh.vertices, dtype=np.float64) * METRES_PER_BOP_UNIT
            f = np.asarray(mesh.faces, dtype=np.int64)
        except Exception as exc:  # trimesh raises many types on bad files
            self.defect(ply, f"cannot read model ({type(exc).__name__}: {exc})")
            return None
        if v.ndim != 2 or len(v) == 0 or len(f) == 0 or not np.all(np.isfinite(v)):
            self.defect(ply, "model has no faces or non-finite vertices")
            return None
        return v, f

    # ------------------------------------------------------------------ scenes

    def _check_scene(self, scene: Path) -> None:
        try:
            frames = records.read_scene_labels(scene)
        except RecordError as exc:
            self.record_error(exc, scene)
            return
        self.report.scenes += 1
        expected = set()
        for fr in frames:
            self.report.images += 1
            for gt_id in range(len(fr.objects)):
                expected.add(f"{fr.im_id:06d}_{gt_id:06d}")
            self._check_frame(scene, fr)
        check_views.check_scene(self, scene, frames)  # the views agree on world poses
        for sub in ("mask", "mask_visib"):
            for p in sorted((scene / sub).glob("*")) if (scene / sub).is_dir() else []:
                if p.name.startswith("."):
                    continue
                self.report.masks += 1
                if p.suffix != ".png" or p.stem not in expected:
                    self.defect(p, "mask file of no object (expected <im_id>_<gt_id>.png)")

    def _check_frame(self, scene: Path, fr: FrameRecord) -> None:
        im = fr.im_id
        cam_file = scene / "scene_camera.json"
        size = None
        try:
            rgb = records.find_rgb(scene, im)
        except RecordError as exc:
            self.record_error(exc, scene / "rgb")
        else:
            size = self._image_size(rgb)
        K = fr.camera.K
        if (
            not (K[0, 0] > 0 and K[1, 1] > 0)
            or abs(K[1, 0]) > 1e-9
            or not np.allclose(K[2], [0, 0, 1])
        ):
            self.defect(cam_file, f"[{im}].cam_K: expected [[fx,0,cx],[0,fy,cy],[0,0,1]]")
            return
        if size is not None:
            self._check_depth(scene, im, size, fr.camera.depth_scale)
            check_label_maps.check_image(self, scene, fr, size)  # NOCS and normal maps
        H, W = (size[1], size[0]) if size else (None, None)
        owner = np.full((H, W), -1, dtype=np.int64) if size else None
        for gt_id, obj in enumerate(fr.objects):
            self.report.objects += 1
            where = f"[{im}][{gt_id}]"
            self._check_identity(scene, where, obj)
            self._check_pose(scene, where, obj, K)
            full = visib = None
            if size is not None:
                full = self._mask(records.mask_path(scene, im, gt_id), (H, W), "mask")
                visib = self._mask(
                    records.mask_path(scene, im, gt_id, visible=True), (H, W), "mask_visib"
                )
            if full is not None and visib is not None:
                outside = int((visib & ~full).sum())
                if outside:
                    self.defect(
                        records.mask_path(scene, im, gt_id, True),
                        f"{outside} visible pixel(s) outside the full mask "
                        f"mask/{im:06d}_{gt_id:06d}.png",
                    )
            if visib is not None and owner is not None:
                taken = visib & (owner >= 0)
                for other in np.unique(owner[taken]):
                    n = int((taken & (owner == other)).sum())
                    self.defect(
                        records.mask_path(scene, im, gt_id, True),
                        f"overlaps mask_visib/{im:06d}_{int(other):06d}.png by {n} pixel(s) "
                        "(visible masks must be disjoint)",
                    )
                owner[visib & (owner < 0)] = gt_id
            self._check_ratios(scene, where, obj, full, visib, len(fr.objects))
            if self.project and obj.cam_from_obj is not None and full is not None:
                self._check_projection(scene, im, gt_id, obj, K, full)

    def _image_size(self, path: Path) -> tuple[int, int] | None:
        from PIL import Image

        try:
            with Image.open(path) as img:
                img.load()  # decode fully: a truncated file fails here, not later in training
                return img.size
        except Exception as exc:  # PIL raises many types on bad files
            self.defect(path, f"cannot decode image ({type(exc).__name__}: {exc})")
            return None

    def _check_depth(self, scene: Path, im: int, size: tuple[int, int], depth_scale: float) -> None:
        p = records.depth_path(scene, im)
        self.wanted["depth"] += 1
        depth = None
        if not p.is_file():
            self._missing(p, "depth")
        else:
            self.found["depth"] += 1
            try:
                depth = records.read_depth(p)
            except RecordError as exc:
                self.record_error(exc, p)
            else:
                if depth.shape != (size[1], size[0]):
                    self.defect(
                        p, f"expected depth of shape {(size[1], size[0])}, got {depth.shape}"
                    )
                    depth = None
                elif not np.all(np.isfinite(depth)) or np.any(depth < 0):
                    self.defect(p, "expected finite depth >= 0 (0 = no surface)")
                    depth = None
        png = records.depth_png_path(scene, im)
        # A PNG is looked for where it belongs: beside an EXR, or where declared (so a
        # dataset without any depth gets one note, "no depth", not two).
        if not (png.is_file() or p.is_file() or self._required("depth_png")):
            return
        self.wanted["depth_png"] += 1
        if not png.is_file():
            self._missing(png, "depth_png")
            return
        self.found["depth_png"] += 1
        try:
            values = records.read_depth_png(png)
        except RecordError as exc:
            self.record_error(exc, png)
            return
        if values.shape != (size[1], size[0]):
            self.defect(png, f"expected depth of shape {(size[1], size[0])}, got {values.shape}")
            return
        if depth is not None:
            self._compare_depth_png(scene, im, png, values, depth, depth_scale)

    def _compare_depth_png(
        self,
        scene: Path,
        im: int,
        png: Path,
        values: np.ndarray,
        depth: np.ndarray,
        depth_scale: float,
    ) -> None:
        """The PNG times depth_scale is the EXR's depth (mm) within one quantum; 0 exactly
        where the EXR is 0."""
        mm = depth.astype(np.float64) / METRES_PER_BOP_UNIT
        decoded = values.astype(np.float64) * depth_scale
        exr_name = records.depth_path(scene, im).name
        where = f"scene_camera.json[{im}].depth_scale {depth_scale:g}"
        holes = (values == 0) != (mm == 0)
        if holes.any():
            n = int(holes.sum())
            self.defect(
                png,
                f"0 (no depth) at other pixels than {exr_name}: {n} pixel(s) differ",
            )
            return
        err = np.abs(decoded - mm)
        bad = err > depth_scale * (1 + 1e-6)
        if bad.any():
            recorded = records.depth_png_scale(png)
            hint = (
                f"; the PNG was written at depth_scale {recorded:g}"
                if recorded is not None and recorded != depth_scale
                else ""
            )
            self.defect(
                png,
                f"times {where} differs from {exr_name} by up to {float(err.max()):.4g} mm "
                f"at {int(bad.sum())} pixel(s) (allowed: one quantum, {depth_scale:g} mm)"
                f"{hint}",
            )

    def _mask(self, path: Path, shape: tuple[int, int], kind: str) -> np.ndarray | None:
        self.wanted[kind] += 1
        if not path.is_file():
            self._missing(path, kind)
            return None
        self.found[kind] += 1
        try:
            return records.read_mask(path, shape)
        except RecordError as exc:
            self.record_error(exc, path)
            return None

    def _check_identity(self, scene: Path, where: str, obj: ObjectRecord) -> None:
        if self.info is None:
            return
        model = self.info.models.get(obj.obj_id)
        if model is None:
            self.defect(
                scene / "scene_gt.json",
                f"{where}.obj_id: {obj.obj_id} is not in dataset.json models",
            )
        elif obj.c2f is not None and obj.c2f.category != model.category:
            self.defect(
                scene / "scene_gt_c2f.json",
                f"{where}.category: {obj.c2f.category!r} but dataset.json says obj_id "
                f"{obj.obj_id} is {model.category!r}",
            )
        if (
            model is not None
            and isinstance(self.info.generator, dict)
            and self.info.generator.get("name") == "c2f synth"
            and obj.cam_from_obj is not None
            and obj.obj_id not in self.model_ids
            and not records.model_path(self.root, obj.obj_id).is_file()
        ):  # c2f synth writes a model of every obj_id it labels (scaled instances included)
            self.defect(
                scene / "scene_gt.json",
                f"{where}.obj_id: {obj.obj_id} has no model (models/obj_{obj.obj_id:06d}.ply "
                "and its models_info.json entry)",
            )

    def _check_pose(self, scene: Path, where: str, obj: ObjectRecord, K: np.ndarray) -> None:
        gt_file = scene / "scene_gt.json"
        T = obj.cam_from_obj
        vp = obj.c2f.viewpoint if obj.c2f is not None else None
        if T is None:
            if obj.c2f is not None and obj.c2f.viewpoint is not None:
                self.defect(
                    scene / "scene_gt_c2f.json",
                    f"{where}.viewpoint: given for an object without cam_R_m2c / cam_t_m2c",
                )
            return
        self.report.labelled += 1
        R, t = T[:3, :3], T[:3, 3]
        if not np.all(np.isfinite(T)):
            self.defect(gt_file, f"{where}: non-finite pose")
            return
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > ROTATION_TOL or np.linalg.det(R) < 0:
            self.defect(gt_file, f"{where}.cam_R_m2c: not a rotation (|R^T R - I| = {err:.3g})")
            return
        if t[2] <= 0:
            self.defect(gt_file, f"{where}.cam_t_m2c: object behind the camera (z = {t[2]:.4g})")
            return
        if vp is not None:
            T2 = to_cam_from_obj(vp, K)
            cos = (np.trace(T2[:3, :3].T @ R) - 1.0) / 2.0
            rot = float(np.arccos(np.clip(cos, -1.0, 1.0)))
            dt = float(np.linalg.norm(T2[:3, 3] - t))
            if rot > VIEWPOINT_ROT_TOL or dt > VIEWPOINT_T_TOL * max(vp.distance, 1e-9):
                self.defect(
                    scene / "scene_gt_c2f.json",
                    f"{where}.viewpoint: disagrees with scene_gt.json's pose by "
                    f"{np.degrees(rot):.4g} deg and {dt:.4g} length units",
                )

    def _check_ratios(
        self,
        scene: Path,
        where: str,
        obj: ObjectRecord,
        full: np.ndarray | None,
        visib: np.ndarray | None,
        n_objects: int,
    ) -> None:
        info_file, c2f_file = scene / "scene_gt_info.json", scene / "scene_gt_c2f.json"
        n_full = int(full.sum()) if full is not None else None
        n_vis = int(visib.sum()) if visib is not None else None
        gi = obj.info
        if gi is not None:
            if n_full is not None and gi.px_count_all != n_full:
                self.defect(
                    info_file, f"{where}.px_count_all: {gi.px_count_all} but the mask has {n_full}"
                )
            if n_vis is not None and gi.px_count_visib != n_vis:
                self.defect(
                    info_file,
                    f"{where}.px_count_visib: {gi.px_count_visib} but mask_visib has {n_vis}",
                )
            if visib is not None and list(gi.bbox_visib) != _bbox(visib):
                self.defect(
                    info_file,
                    f"{where}.bbox_visib: {gi.bbox_visib} but mask_visib's box is {_bbox(visib)}",
                )
            if full is not None and n_full:
                x, y, w, h = _bbox(full)
                bx, by, bw, bh = gi.bbox_obj
                if bw < 0 or bx > x or by > y or bx + bw < x + w or by + bh < y + h:
                    self.defect(
                        info_file,
                        f"{where}.bbox_obj: {gi.bbox_obj} does not hold the mask's box "
                        f"{[x, y, w, h]}",
                    )
            if gi.px_count_valid > gi.px_count_all or gi.px_count_visib > gi.px_count_all:
                self.defect(
                    info_file, f"{where}: px_count_valid / px_count_visib exceed px_count_all"
                )
            if gi.px_count_all > 0:
                want = gi.px_count_visib / gi.px_count_all
                if abs(gi.visib_fract - want) > RATIO_TOL:
                    self.defect(
                        info_file,
                        f"{where}.visib_fract: {gi.visib_fract:.4f} but px_count_visib / "
                        f"px_count_all = {want:.4f}",
                    )
        c = obj.c2f
        if c is None:
            return
        for name in ("occ_ratio", "trunc_ratio"):
            v = getattr(c, name)
            if v is not None and not 0.0 <= v <= 1.0:
                self.defect(c2f_file, f"{where}.{name}: {v} is outside [0, 1]")
        if c.occ_ratio is not None:
            want, source = None, ""
            if n_full and visib is not None:
                want = (n_full - int((visib & full).sum())) / n_full
                source = "the masks"
            elif gi is not None and gi.px_count_all > 0 and full is None:
                want, source = 1.0 - gi.px_count_visib / gi.px_count_all, "scene_gt_info.json"
            if want is not None and abs(c.occ_ratio - want) > RATIO_TOL:
                self.defect(
                    c2f_file, f"{where}.occ_ratio: {c.occ_ratio:.4f} but {source} give {want:.4f}"
                )
            level = level_of(c.occ_ratio, self.level_bins)
            if c.level != level:
                bins = {k: list(v) for k, v in sorted(self.level_bins.items())}
                self.defect(
                    c2f_file,
                    f"{where}.level: {c.level} but occ_ratio {c.occ_ratio:.4f} is in level "
                    f"{level} (bins {bins})",
                )
        for k, v in c.occluders.items():
            if not 0 <= k < n_objects or v < 0 or (n_full is not None and v > n_full):
                self.defect(
                    c2f_file,
                    f"{where}.occluders: entry {k}: {v} (expected an other gt_id and "
                    "a pixel count within the mask)",
                )

    # ------------------------------------------------------------------ projection

    def _mesh_of(self, obj: ObjectRecord) -> tuple[str, tuple[np.ndarray, np.ndarray]] | None:
        if obj.obj_id in self.meshes:
            return "model IoU", self.meshes[obj.obj_id]
        if self.info is None or obj.obj_id not in self.info.models:
            return None
        cat = self.info.models[obj.obj_id].category
        if cat not in self.cuboids:
            from posecore.cuboid import make_cuboid

            c = self.info.categories[cat]
            cub = make_cuboid(c.cuboid_lower, c.cuboid_upper, n_vertices=24)
            self.cuboids[cat] = (cub.vertices, cub.faces)
        return "cuboid coverage", self.cuboids[cat]

    def _check_projection(
        self, scene: Path, im: int, gt_id: int, obj: ObjectRecord, K: np.ndarray, full: np.ndarray
    ) -> None:
        import torch

        from posecore.diff import rasterize

        found = self._mesh_of(obj)
        if found is None:
            return
        kind, (v, f) = found
        T = obj.cam_from_obj
        assert T is not None
        # c2f synth renders occluders as scaled copies of their models. It now writes each as
        # a model of its own (scale 1.0 here); datasets written before keep the pool model
        # with the scale in scene_gt_c2f (extra "scale"), applied in the model's own frame.
        scale = float(obj.c2f.extra.get("scale", 1.0)) if obj.c2f is not None else 1.0
        v_cam = (v * scale) @ T[:3, :3].T + T[:3, 3]
        H, W = full.shape
        frags = rasterize(
            torch.from_numpy(v_cam)[None],
            torch.from_numpy(f),
            torch.from_numpy(np.ascontiguousarray(K)),
            (H, W),
        )
        proj = frags.mask[0].numpy()
        inter, union, n = int((proj & full).sum()), int((proj | full).sum()), int(full.sum())
        if kind == "model IoU":
            score, need = (inter / union if union else 1.0), self.min_iou
        else:
            score, need = (inter / n if n else 1.0), self.min_coverage
        self.report.projections.append((kind, score))
        assert need is not None
        if score < need:
            self.defect(
                records.mask_path(scene, im, gt_id),
                f"the label does not project onto the mask: {kind} {score:.3f} < {need} "
                f"(obj_id {obj.obj_id} at scene_gt.json[{im}][{gt_id}])",
            )


def run_check(
    root: str | Path,
    *,
    project: bool = True,
    level_bins: dict[int, tuple[float, float]] | None = None,
    min_iou: float | None = None,
    show_progress: bool = False,
) -> CheckReport:
    """Validate the dataset at `root`; see the module docstring for what is checked.

    Args:
        project: rasterize labelled objects and compare with their full masks.
        level_bins: occlusion level bins {level: (lo, hi)} (default: those recorded in
            dataset.json's generator, else posecore.levels.DEFAULT_LEVEL_BINS).
        min_iou: model projection IoU threshold (default 0.9, or 0.5 for approximate models).
        show_progress: a progress bar over scenes (when stderr is a terminal).
    """
    bins = dict(level_bins) if level_bins is not None else None
    checker = _Checker(Path(root), project, bins, min_iou)
    try:
        return checker.run(show_progress)
    except Exception as exc:  # noqa: BLE001 - the last guard (scenes have their own): no input
        # makes check raise; what was found so far is kept
        checker.defect(checker.root, f"unreadable ({type(exc).__name__}: {exc})")
        return checker.report


def check_dataset(root: str | Path, **kwargs: Any) -> list[Defect]:
    """The defects of the dataset at `root` (empty when it is valid); see `run_check`."""
    return run_check(root, **kwargs).defects


def _not_a_dataset(root: Path) -> str | None:
    """Why `root` is no dataset at all (bad input, not a defect), or None."""
    if not root.exists():
        return f"{root}: dataset folder not found"
    if not root.is_dir():
        return f"{root}: expected a dataset folder, got a file"
    if (root / "dataset.json").exists():
        return None
    for split in root.iterdir():
        if split.is_dir() and any(p.is_dir() and p.name.isdigit() for p in split.iterdir()):
            return None  # scenes without dataset.json: a dataset with a defect
    return f"{root}: not a dataset (no dataset.json and no <split>/<scene_id>/ folders)"


def main(argv: list[str] | None = None) -> int:
    """`c2f check DIR`: exit 0 with an OK summary, 1 with a defect report, 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog="c2f check",
        description="Validate a dataset: files, JSON, poses, masks, ratios, and that the "
        "labels project onto the masks. Exit 1 with a report on any defect, 2 when DIR is "
        "not a dataset.",
    )
    parser.add_argument("dir", type=Path, help="the dataset folder (holds dataset.json)")
    parser.add_argument(
        "--no-projection",
        action="store_true",
        help="skip rasterizing labels against masks (faster; needs no torch)",
    )
    parser.add_argument(
        "--min-iou",
        type=float,
        default=None,
        help=f"model projection IoU threshold in (0, 1] (default {MIN_IOU}, "
        f"{MIN_IOU_APPROXIMATE} for datasets with approximate CAD models such as PASCAL3D+)",
    )
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), printed by argparse
        return int(exc.code or 0)
    problem = _not_a_dataset(args.dir)
    if problem is None and args.min_iou is not None and not 0.0 < args.min_iou <= 1.0:
        problem = f"--min-iou: expected a number in (0, 1], got {args.min_iou}"
    if problem is not None:
        print(f"c2f check: error: {problem}", file=sys.stderr)
        return 2
    report = run_check(
        args.dir, project=not args.no_projection, min_iou=args.min_iou, show_progress=True
    )
    print(report.format())
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
