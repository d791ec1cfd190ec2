"""`c2f check` of the label maps (posecore.records.label_maps): nocs/<im_id>.exr and
normal/<im_id>.exr, wherever they exist, and for every image where dataset.json declares them.

NOCS, closed through depth and pose: every pixel of a target's visible mask (role target in
scene_gt_c2f.json; every labelled object of a dataset without it) is back-projected with its
depth and K to the camera frame, mapped by the inverse of its pose (and of a recorded model
scale) into the object frame and normalised by its category's cuboid (dataset.json); the stored
NOCS must equal that within NOCS_TOL in every coordinate. NOCS is finite exactly on those
pixels and NaN elsewhere, in all three channels at once.

Normals: finite exactly where depth > 0 (NaN elsewhere); unit length within NORMAL_UNIT_TOL;
facing the camera: n . r <= FACING_TOL for the unit ray r through the pixel centre.

Each problem is a defect of the map's file. `check_image` is called by datasets.check once per
image, with the checker whose report, counters and `files` declaration it uses.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from posecore import records
from posecore.records import FrameRecord, RecordError

__all__ = ["FACING_TOL", "KIND_NAMES", "NOCS_TOL", "NORMAL_UNIT_TOL", "check_image"]

#: Largest allowed |stored NOCS - re-projected NOCS| per coordinate (units of the category
#: cuboid's diagonal: 1e-3 is 1 mm for a 1 m diagonal). Measured on c2f synth renders (tiny
#: preset, cars and a box): below 2e-5 (the label pass samples within 0.005 px of the pixel
#: centre, and depth is float32).
NOCS_TOL = 1e-3
#: Largest allowed | |n| - 1 | of a normal.
NORMAL_UNIT_TOL = 1e-3
#: Largest allowed cosine between a normal and the ray from the camera through its pixel
#: (a surface seen edge-on has cosine 0; the rays are at most 0.005 px off the centre).
FACING_TOL = 1e-3

#: What the summary calls each kind, and what it is counted over (datasets.check's notes).
KIND_NAMES = {"nocs": ("NOCS maps", "image(s)"), "normal": ("normal maps", "image(s)")}


def _rays(K: np.ndarray, H: int, W: int) -> np.ndarray:
    """K^-1 (u, v, 1) of every pixel centre, (H, W, 3) (camera frame, z = 1)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    pix = np.stack([u, v, np.ones_like(u)], axis=-1)
    return pix @ np.linalg.inv(K).T


def _read(checker: Any, path: Path, kind: str, shape: tuple[int, int]) -> np.ndarray | None:
    """The map at `path` (H, W, 3), or None after reporting a missing file (a defect where
    declared), an unreadable one, one of another size, or one with partly NaN pixels. Maps
    are counted for the summary's notes only where declared or present, so a dataset without
    any gets no note (label maps are an opt-in extra, not a kind every dataset lacks)."""
    if not path.is_file():
        if checker._required(kind):
            checker.wanted[kind] += 1
            checker.defect(path, f"file not found (dataset.json declares {kind!r} for every image)")
        return None
    checker.wanted[kind] += 1
    checker.found[kind] += 1
    try:
        values = records.read_label_map(path, kind)
    except RecordError as exc:
        checker.record_error(exc, path)
        return None
    if values.shape != (*shape, 3):
        checker.defect(path, f"expected a map of shape {(*shape, 3)}, got {values.shape}")
        return None
    finite = np.isfinite(values)
    mixed = finite.any(-1) & ~finite.all(-1)
    if mixed.any():
        checker.defect(path, f"{int(mixed.sum())} pixel(s) with some but not all channels NaN")
        return None
    return values


def _depth(checker: Any, scene: Path, im: int, shape: tuple[int, int]) -> np.ndarray | None:
    """The image's depth EXR when it is readable and of the image's size (datasets.check
    reports it otherwise)."""
    path = records.depth_path(scene, im)
    if not path.is_file():
        return None
    try:
        depth = records.read_depth(path)
    except RecordError:
        return None
    ok = depth.shape == shape and np.all(np.isfinite(depth)) and np.all(depth >= 0)
    return depth if ok else None


def _is_target(obj: records.ObjectRecord) -> bool:
    return obj.cam_from_obj is not None and (obj.c2f is None or obj.c2f.role == "target")


def _check_nocs(
    checker: Any, scene: Path, fr: FrameRecord, path: Path, nocs: np.ndarray, depth
) -> None:
    im = fr.im_id
    if depth is None:
        checker.defect(path, f"cannot be verified: no readable depth/{im:06d}.exr")
        return
    H, W = depth.shape
    rays = _rays(fr.camera.K, H, W)
    finite = np.isfinite(nocs).all(-1)
    expected = np.zeros((H, W), dtype=bool)
    info = checker.info
    for gt_id, obj in enumerate(fr.objects):
        if not _is_target(obj):
            continue
        mpath = records.mask_path(scene, im, gt_id, visible=True)
        try:
            visib = records.read_mask(mpath, (H, W))
        except RecordError:
            checker.defect(path, f"cannot be verified: no readable {mpath.relative_to(scene)}")
            return
        expected |= visib
        if info is None or obj.obj_id not in info.models:
            continue  # datasets.check reports the obj_id
        cat = info.categories[info.models[obj.obj_id].category]
        pix = visib & finite & (depth > 0)
        if not pix.any():
            continue
        T = obj.cam_from_obj
        assert T is not None
        scale = float(obj.c2f.extra.get("scale", 1.0)) if obj.c2f is not None else 1.0
        p_cam = rays[pix] * depth[pix][:, None].astype(np.float64)
        p_obj = (p_cam - T[:3, 3]) @ T[:3, :3] / scale  # inverse rigid pose, then the scale
        want = records.nocs_from_points(p_obj, cat.cuboid_lower, cat.cuboid_upper)
        err = np.abs(nocs[pix].astype(np.float64) - want).max(axis=-1)
        bad = err > NOCS_TOL
        if bad.any():
            checker.defect(
                path,
                f"gt {gt_id} (scene_gt.json[{im}][{gt_id}]): NOCS differs from the point "
                f"re-projected through depth and pose by up to {float(err.max()):.4g} at "
                f"{int(bad.sum())} of {int(pix.sum())} pixel(s) (allowed: {NOCS_TOL:g})",
            )
    extra, missing = int((finite & ~expected).sum()), int((expected & ~finite).sum())
    if extra or missing:
        checker.defect(
            path,
            f"NOCS at {extra} pixel(s) outside the targets' visible masks and NaN at {missing} "
            "pixel(s) inside them (expected finite exactly on the targets' mask_visib)",
        )
    no_depth = int((expected & (depth <= 0)).sum())
    if no_depth:
        checker.defect(path, f"{no_depth} target pixel(s) without depth (depth/{im:06d}.exr)")


def _check_normals(fr: FrameRecord, checker: Any, path: Path, normals: np.ndarray, depth) -> None:
    finite = np.isfinite(normals).all(-1)
    H, W = finite.shape
    if depth is not None:
        surface = depth > 0
        extra, missing = int((finite & ~surface).sum()), int((surface & ~finite).sum())
        if extra or missing:
            checker.defect(
                path,
                f"normals at {extra} pixel(s) without depth and NaN at {missing} pixel(s) with "
                f"depth (expected finite exactly where depth/{fr.im_id:06d}.exr > 0)",
            )
    n = normals[finite].astype(np.float64)
    length = np.linalg.norm(n, axis=-1)
    off = np.abs(length - 1.0) > NORMAL_UNIT_TOL
    if off.any():
        checker.defect(
            path,
            f"{int(off.sum())} normal(s) not of unit length (|n| from {length.min():.4g} to "
            f"{length.max():.4g}, allowed 1 +- {NORMAL_UNIT_TOL:g})",
        )
    rays = _rays(fr.camera.K, H, W)[finite]
    cos = (n * rays).sum(-1) / (np.linalg.norm(rays, axis=-1) * np.maximum(length, 1e-12))
    away = cos > FACING_TOL
    if away.any():
        checker.defect(
            path,
            f"{int(away.sum())} normal(s) facing away from the camera (n . ray up to "
            f"{float(cos.max()):.4g}, allowed <= {FACING_TOL:g})",
        )


def check_image(checker: Any, scene: Path, fr: FrameRecord, size: tuple[int, int]) -> None:
    """Check the label maps of one image (`size` = the rgb's (W, H)); defects go to
    `checker` (datasets.check._Checker: its report, `wanted` / `found` counters, `info`)."""
    W, H = size
    kinds = records.LABEL_MAP_FILES
    paths = {k: records.label_map_path(k, scene, fr.im_id) for k in kinds}
    maps = {k: _read(checker, paths[k], k, (H, W)) for k in kinds}
    if all(v is None for v in maps.values()):
        return
    depth = _depth(checker, scene, fr.im_id, (H, W))
    if maps["nocs"] is not None:
        _check_nocs(checker, scene, fr, paths["nocs"], maps["nocs"], depth)
    if maps["normal"] is not None:
        _check_normals(fr, checker, paths["normal"], maps["normal"], depth)
