"""A scene's labels: scene_camera.json, scene_gt.json, scene_gt_info.json (BOP) and
scene_gt_c2f.json (ours, per gt, see C2FInfo), as FrameRecords in metres; the BOP
scene_gt_info entry of a pair of masks.

`write_scene_labels` writes each image's depth PNG scale into scene_camera.json, so the PNG
and its depth_scale always agree whatever CameraRecord.depth_scale the caller passed;
`read_scene_labels` validates every file against the others.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.pascal3d import Viewpoint
from posecore.records.fields import _field, _numbers, _opt_number, _rotation_field
from posecore.records.files import RecordError, atomic_write_json, read_json
from posecore.records.images import depth_png_scale
from posecore.records.layout import depth_png_path

__all__ = [
    "C2FInfo",
    "CameraRecord",
    "FrameRecord",
    "GTInfo",
    "ObjectRecord",
    "ROLES",
    "bbox_of_mask",
    "gt_info_from_masks",
    "read_scene_labels",
    "write_scene_labels",
]


#: distractor: a free object of another category placed by the generator (labelled, not a target)
ROLES = ("target", "occluder", "distractor")


@dataclass
class CameraRecord:
    """One image's camera. K (3, 3) in pixels; world_from_cam (4, 4) metres when known.
    depth_scale: BOP's, millimetres per depth PNG unit (write_scene_labels replaces it by the
    one a depth PNG written by write_depth records)."""

    K: np.ndarray
    depth_scale: float = 1.0
    world_from_cam: np.ndarray | None = None


@dataclass
class GTInfo:
    """BOP scene_gt_info entry (bboxes are [x, y, w, h] in pixels, -1s when empty)."""

    bbox_obj: list[int]
    bbox_visib: list[int]
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float


@dataclass
class C2FInfo:
    """Our per-object extension (scene_gt_c2f.json).

    occ_ratio: (full silhouette inside the image - visible) / full silhouette inside the image.
    trunc_ratio: share of the full silhouette outside the image. level: 0-3 or None.
    occluders: {gt_id of the occluder: pixels of this object it covers}.
    """

    category: str
    instance: str = ""
    role: str = "target"
    viewpoint: Viewpoint | None = None
    occ_ratio: float | None = None
    trunc_ratio: float | None = None
    level: int | None = None
    occluders: dict[int, int] = field(default_factory=dict)
    seed: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def bbox_of_mask(mask: np.ndarray) -> list[int]:
    """BOP bounding box [x, y, w, h] (pixels) of a boolean mask (H, W); -1s when empty."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()), int(ys.min())
    return [x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1]


def gt_info_from_masks(
    full: np.ndarray, visible: np.ndarray, px_count_valid: int | None = None
) -> GTInfo:
    """BOP scene_gt_info entry from a full (amodal, in-image) and a visible mask (H, W).

    px_count_valid: pixels of the full mask with valid depth; None = all of them (synthetic
    depth, or no depth at all).
    """
    n_all, n_vis = int(full.sum()), int(visible.sum())
    return GTInfo(
        bbox_obj=bbox_of_mask(full),
        bbox_visib=bbox_of_mask(visible),
        px_count_all=n_all,
        px_count_valid=n_all if px_count_valid is None else int(px_count_valid),
        px_count_visib=n_vis,
        visib_fract=float(n_vis / n_all) if n_all else 0.0,
    )


@dataclass
class ObjectRecord:
    """One annotated object of an image. cam_from_obj (4, 4) in metres (None: unlabelled)."""

    obj_id: int
    cam_from_obj: np.ndarray | None
    info: GTInfo | None = None
    c2f: C2FInfo | None = None


@dataclass
class FrameRecord:
    """One image of a scene with its camera and objects (gt_id = index in `objects`)."""

    im_id: int
    camera: CameraRecord
    objects: list[ObjectRecord] = field(default_factory=list)


def _flt(x) -> list[float]:
    return [float(v) for v in np.ravel(x)]


def write_scene_labels(scene: str | os.PathLike, frames: list[FrameRecord]) -> None:
    """Write the four label JSON files of a scene folder (atomically each).

    Unlabelled objects (cam_from_obj None) are written to scene_gt.json without
    cam_R_m2c / cam_t_m2c; readers return them with cam_from_obj None.

    depth_scale: an image whose depth/<im_id>.png in `scene` was written by write_depth (or
    write_depth_png) gets the depth_scale recorded in that PNG, so that scene_camera.json
    decodes it; other images get their CameraRecord.depth_scale.
    """
    scene = Path(scene)
    cams: dict[str, dict] = {}
    gts: dict[str, list] = {}
    infos: dict[str, list] = {}
    c2fs: dict[str, list] = {}
    any_info = any(o.info is not None for f in frames for o in f.objects)
    any_c2f = any(o.c2f is not None for f in frames for o in f.objects)
    for fr in frames:
        key = str(int(fr.im_id))
        png_scale = depth_png_scale(depth_png_path(scene, fr.im_id))
        cam: dict[str, Any] = {
            "cam_K": _flt(fr.camera.K),
            "depth_scale": float(fr.camera.depth_scale if png_scale is None else png_scale),
        }
        if fr.camera.world_from_cam is not None:
            cam_from_world = np.linalg.inv(fr.camera.world_from_cam)
            cam["cam_R_w2c"] = _flt(cam_from_world[:3, :3])
            cam["cam_t_w2c"] = _flt(cam_from_world[:3, 3] / METRES_PER_BOP_UNIT)
        cams[key] = cam
        gts[key], infos[key], c2fs[key] = [], [], []
        for gt_id, o in enumerate(fr.objects):
            g: dict[str, Any] = {"obj_id": int(o.obj_id)}
            if o.cam_from_obj is not None:
                T = np.asarray(o.cam_from_obj, float)
                if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                    raise ValueError(
                        f"frames[im_id={fr.im_id}].objects[{gt_id}].cam_from_obj: "
                        f"expected a finite (4, 4), got {T.shape}"
                    )
                g["cam_R_m2c"] = _flt(T[:3, :3])
                g["cam_t_m2c"] = _flt(T[:3, 3] / METRES_PER_BOP_UNIT)
            gts[key].append(g)
            if any_info:
                if o.info is None:
                    raise ValueError(
                        f"frames[im_id={fr.im_id}].objects[{gt_id}].info: missing "
                        "while other objects have scene_gt_info"
                    )
                infos[key].append({k: getattr(o.info, k) for k in GTInfo.__dataclass_fields__})
            if any_c2f:
                c = o.c2f or C2FInfo(category="")
                if c.role not in ROLES:
                    raise ValueError(
                        f"frames[im_id={fr.im_id}].objects[{gt_id}].c2f.role: "
                        f"expected one of {ROLES}, got {c.role!r}"
                    )
                c2fs[key].append(
                    {
                        "category": c.category,
                        "instance": c.instance,
                        "role": c.role,
                        "viewpoint": c.viewpoint.to_dict() if c.viewpoint else None,
                        "occ_ratio": c.occ_ratio,
                        "trunc_ratio": c.trunc_ratio,
                        "level": c.level,
                        "occluders": {str(k): int(v) for k, v in c.occluders.items()},
                        "seed": c.seed,
                        **c.extra,
                    }
                )
    scene.mkdir(parents=True, exist_ok=True)
    atomic_write_json(scene / "scene_camera.json", cams)
    atomic_write_json(scene / "scene_gt.json", gts)
    if any_info:
        atomic_write_json(scene / "scene_gt_info.json", infos)
    if any_c2f:
        atomic_write_json(scene / "scene_gt_c2f.json", c2fs)


def read_scene_labels(scene: str | os.PathLike) -> list[FrameRecord]:
    """Read and validate a scene's label files; frames sorted by im_id."""
    scene = Path(scene)
    cam_path, gt_path = scene / "scene_camera.json", scene / "scene_gt.json"
    info_path, c2f_path = scene / "scene_gt_info.json", scene / "scene_gt_c2f.json"
    cams = read_json(cam_path)
    gts = read_json(gt_path)
    infos = read_json(info_path) if info_path.exists() else None
    c2fs = read_json(c2f_path) if c2f_path.exists() else None
    for path, d in ((cam_path, cams), (gt_path, gts), (info_path, infos), (c2f_path, c2fs)):
        if d is not None and not isinstance(d, dict):
            raise RecordError(f"{path}: expected an object keyed by im_id, got {type(d).__name__}")
    frames = []
    for key in sorted(cams, key=lambda k: int(k) if k.isdigit() else -1):
        if not key.isdigit():
            raise RecordError(f"{cam_path}: expected integer im_id keys, got {key!r}")
        cw = f"{cam_path}[{key}]"
        c = cams[key]
        K = _numbers(c, "cam_K", cw, 9).reshape(3, 3)
        world_from_cam = None
        if isinstance(c, dict) and "cam_R_w2c" in c:
            R = _rotation_field(c, "cam_R_w2c", cw)
            t = _numbers(c, "cam_t_w2c", cw, 3) * METRES_PER_BOP_UNIT
            world_from_cam = np.eye(4)
            world_from_cam[:3, :3] = R.T
            world_from_cam[:3, 3] = -R.T @ t
        depth_scale = _opt_number(c, "depth_scale", cw)
        if depth_scale is not None and depth_scale <= 0:
            raise RecordError(f"{cw}.depth_scale: expected a number > 0, got {depth_scale}")
        camera = CameraRecord(K, 1.0 if depth_scale is None else depth_scale, world_from_cam)
        if key not in gts:
            raise RecordError(f"{gt_path}[{key}]: missing (scene_camera.json has this image)")
        objs_json = gts[key]
        if not isinstance(objs_json, list):
            raise RecordError(f"{gt_path}[{key}]: expected a list, got {type(objs_json).__name__}")
        objects = []
        for gt_id, g in enumerate(objs_json):
            gw = f"{gt_path}[{key}][{gt_id}]"
            obj_id = _field(g, "obj_id", gw, int)
            T = None
            if "cam_R_m2c" in g or "cam_t_m2c" in g:
                T = np.eye(4)
                T[:3, :3] = _rotation_field(g, "cam_R_m2c", gw)
                T[:3, 3] = _numbers(g, "cam_t_m2c", gw, 3) * METRES_PER_BOP_UNIT
            objects.append(ObjectRecord(obj_id, T))
        for path, d, attach in ((info_path, infos, _attach_info), (c2f_path, c2fs, _attach_c2f)):
            if d is None:
                continue
            entries = d.get(key)
            if not isinstance(entries, list) or len(entries) != len(objects):
                n = len(entries) if isinstance(entries, list) else entries
                raise RecordError(
                    f"{path}[{key}]: expected a list of {len(objects)} entries "
                    f"(one per scene_gt object), got {n!r:.40}"
                )
            for gt_id, e in enumerate(entries):
                attach(objects[gt_id], e, f"{path}[{key}][{gt_id}]")
        frames.append(FrameRecord(int(key), camera, objects))
    extra = set(gts) - set(cams)
    if extra:
        raise RecordError(
            f"{gt_path}: im_id(s) {sorted(extra)[:5]} have no entry in {cam_path.name}"
        )
    return frames


def _attach_info(obj: ObjectRecord, e: dict, where: str) -> None:
    obj.info = GTInfo(
        bbox_obj=[int(x) for x in _numbers(e, "bbox_obj", where, 4)],
        bbox_visib=[int(x) for x in _numbers(e, "bbox_visib", where, 4)],
        px_count_all=int(_field(e, "px_count_all", where, int)),
        px_count_valid=int(_field(e, "px_count_valid", where, int)),
        px_count_visib=int(_field(e, "px_count_visib", where, int)),
        visib_fract=float(_field(e, "visib_fract", where, (int, float))),
    )


_C2F_KEYS = {
    "category",
    "instance",
    "role",
    "viewpoint",
    "occ_ratio",
    "trunc_ratio",
    "level",
    "occluders",
    "seed",
}


def _attach_c2f(obj: ObjectRecord, e: dict, where: str) -> None:
    role = _field(e, "role", where, str)
    if role not in ROLES:
        raise RecordError(f"{where}.role: expected one of {ROLES}, got {role!r}")
    vp = e.get("viewpoint")
    if vp is not None:
        try:
            vp = Viewpoint.from_dict(vp)
        except (TypeError, ValueError) as exc:
            raise RecordError(f"{where}.viewpoint: {exc}") from None
    level = e.get("level")
    if level is not None and level not in (0, 1, 2, 3):
        raise RecordError(f"{where}.level: expected 0-3 or null, got {level!r}")
    occluders = e.get("occluders") or {}
    if not isinstance(occluders, dict):
        raise RecordError(f"{where}.occluders: expected an object, got {type(occluders).__name__}")
    obj.c2f = C2FInfo(
        category=_field(e, "category", where, str),
        instance=str(e.get("instance", "")),
        role=role,
        viewpoint=vp,
        occ_ratio=_opt_number(e, "occ_ratio", where),
        trunc_ratio=_opt_number(e, "trunc_ratio", where),
        level=level,
        occluders={int(k): int(v) for k, v in occluders.items()},
        seed=e.get("seed"),
        extra={k: v for k, v in e.items() if k not in _C2F_KEYS},
    )
