"""Per-pixel label maps: NOCS and camera-frame surface normals, float32 EXRs beside depth.

    DATASET/<split>/<scene_id:06d>/nocs/<im_id:06d>.exr     channels R, G, B = NOCS x, y, z
    DATASET/<split>/<scene_id:06d>/normal/<im_id:06d>.exr   channels X, Y, Z = unit normal

NOCS (normalised object coordinate space, Wang et al. CVPR 2019): a pixel of a target object
holds its surface point p (object frame of its category, length units) mapped into the unit
cube by the category cuboid [lower, upper] of dataset.json, as NOCS does, centred and scaled
by the cuboid's diagonal (one scale for all three axes, so shapes keep their proportions):

    nocs = (p - (lower + upper) / 2) / |upper - lower| + 0.5

The cuboid itself spans [0.5 - e / 2d, 0.5 + e / 2d] per axis (e its extent, d its diagonal),
inside [0, 1]^3; a point of an instance that sticks out of the category cuboid (cuboids hold 99%
of the surface) is not clipped. The axes are the project's object frame (z up, front -y), not
NOCS's y-up one. Every other pixel (background, ground, occluders and distractors that are not
targets) is NaN in all three channels.

Normals: the unit surface normal (the shading normal, which is the face normal of our flat-shaded
meshes) in the OpenCV camera frame (x right, y down, z forward; posecore.conventions), turned to
face the camera (n . ray < 0). NaN where there is no surface (depth 0).

`nocs_from_points` / `points_from_nocs` are the one definition of the normalisation.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from posecore.records.files import RecordError
from posecore.records.images import write_exr_channels

__all__ = [
    "LABEL_MAP_CHANNELS",
    "camera_normals",
    "label_map_path",
    "nocs_from_points",
    "nocs_map",
    "nocs_path",
    "normal_path",
    "points_from_nocs",
    "read_label_map",
    "read_nocs",
    "read_normals",
    "write_label_map",
]

#: The EXR channels of each label map kind (x, y, z in this order).
LABEL_MAP_CHANNELS = {"nocs": ("R", "G", "B"), "normal": ("X", "Y", "Z")}


def label_map_path(kind: str, scene: Path, im_id: int) -> Path:
    """`<scene>/<kind>/<im_id:06d>.exr` of a label map kind ("nocs" or "normal")."""
    if kind not in LABEL_MAP_CHANNELS:
        raise ValueError(f"kind: expected one of {list(LABEL_MAP_CHANNELS)}, got {kind!r}")
    return Path(scene) / kind / f"{int(im_id):06d}.exr"


def nocs_path(scene: Path, im_id: int) -> Path:
    return label_map_path("nocs", scene, im_id)


def normal_path(scene: Path, im_id: int) -> Path:
    return label_map_path("normal", scene, im_id)


def _cuboid(lower, upper) -> tuple[np.ndarray, float]:
    lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
        raise ValueError(f"cuboid: expected lower < upper (3,), got {lo.tolist()}, {hi.tolist()}")
    return (lo + hi) / 2, float(np.linalg.norm(hi - lo))


def nocs_from_points(points: np.ndarray, lower, upper) -> np.ndarray:
    """NOCS (N, 3) of object-frame points (N, 3) (length units) of a category whose cuboid is
    [lower, upper] (3,): (p - centre) / diagonal + 0.5 (module docstring)."""
    centre, diag = _cuboid(lower, upper)
    return (np.asarray(points, np.float64) - centre) / diag + 0.5


def points_from_nocs(nocs: np.ndarray, lower, upper) -> np.ndarray:
    """The inverse of nocs_from_points: object-frame points (N, 3) of NOCS values (N, 3)."""
    centre, diag = _cuboid(lower, upper)
    return (np.asarray(nocs, np.float64) - 0.5) * diag + centre


def nocs_map(
    id_map: np.ndarray, object_coords: np.ndarray, cuboids: dict[int, tuple]
) -> np.ndarray:
    """The NOCS map (H, W, 3) float32 of a label pass: at each pixel whose id (id_map (H, W),
    e.g. a pass index) is a key of `cuboids` {id: (lower (3,), upper (3,))}, the NOCS of its
    object-frame point (object_coords (H, W, 3), length units); NaN elsewhere."""
    out = np.full(object_coords.shape, np.nan, dtype=np.float32)
    for key, (lower, upper) in cuboids.items():
        pix = id_map == key
        out[pix] = nocs_from_points(object_coords[pix], lower, upper)
    return out


def camera_normals(
    normals_world: np.ndarray, cam_from_world: np.ndarray, surface: np.ndarray
) -> np.ndarray:
    """Camera-frame normals (H, W, 3) float32 of world-frame ones (H, W, 3): rotated by
    cam_from_world (4, 4; OpenCV camera axes) where `surface` (H, W) bool, NaN elsewhere."""
    R = np.asarray(cam_from_world, np.float64)[:3, :3]
    out = np.full(normals_world.shape, np.nan, dtype=np.float32)
    out[surface] = normals_world[surface].astype(np.float64) @ R.T
    return out


def write_label_map(path: str | os.PathLike, kind: str, values: np.ndarray) -> None:
    """Write a label map (H, W, 3) float32 (NaN = no value) as a ZIP-compressed float32 EXR
    with the kind's channels (LABEL_MAP_CHANNELS), atomically."""
    values = np.asarray(values, dtype=np.float32)
    if values.ndim != 3 or values.shape[2] != 3:
        raise ValueError(f"{kind}: expected shape (H, W, 3), got {values.shape}")
    names = LABEL_MAP_CHANNELS[kind]
    write_exr_channels(path, {n: values[..., k] for k, n in enumerate(names)})


def read_label_map(path: str | os.PathLike, kind: str) -> np.ndarray:
    """Read a label map EXR of `kind` as (H, W, 3) float32 (NaN = no value); RecordError
    naming the file when it is missing, unreadable or lacks the kind's channels."""
    import OpenEXR

    path = Path(path)
    names = LABEL_MAP_CHANNELS[kind]
    if not path.is_file():
        raise RecordError(f"{path}: file not found")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            found = {n: ch for p in f.parts for n, ch in p.channels.items()}
            if not all(n in found for n in names):
                raise RecordError(
                    f"{path}: expected {kind} channels {list(names)}, got {sorted(found)}"
                )
            planes = [np.asarray(found[n].pixels, dtype=np.float32) for n in names]
    except RuntimeError as exc:
        raise RecordError(f"{path}: cannot read EXR ({exc})") from None
    if any(p.ndim != 2 or p.shape != planes[0].shape for p in planes):
        raise RecordError(f"{path}: channels of different shapes")
    return np.stack(planes, axis=-1)


def read_nocs(scene: str | os.PathLike, im_id: int) -> np.ndarray:
    """NOCS of an image (H, W, 3) float32 in [0, 1]-ish units of its category cuboid, NaN off
    the targets (module docstring); `scene` is the scene folder."""
    return read_label_map(nocs_path(Path(scene), im_id), "nocs")


def read_normals(scene: str | os.PathLike, im_id: int) -> np.ndarray:
    """Camera-frame unit normals of an image (H, W, 3) float32 (OpenCV axes), NaN where there
    is no surface; `scene` is the scene folder."""
    return read_label_map(normal_path(Path(scene), im_id), "normal")
