"""The coarse stage's pose grid and its per-(rotation, distance) vertex cache.

A hypothesis is (rotation, distance, image location). Rotations are PASCAL3D+ angle triples
(azimuth x elevation x theta); distances are expressed as apparent object size (the cuboid's
diameter over the feature-map width), so one grid serves every category and camera; locations
are the object origin's pixel on the feature map. For every (rotation, distance) the cuboid is
projected once with the object on the optical axis (the virtual camera of posecore.pascal3d):
vertex 2D offsets from the origin's pixel and exact z-buffer visibility are cached; a location
is then a shift of those offsets. Cached on disk, keyed by a hash of everything it depends on.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from infer.config import GridConfig
from posecore import pascal3d
from posecore.cuboid import CuboidMesh
from posecore.diff import rasterize, transform_points, vertex_visibility

CACHE_VERSION = 1


@dataclass
class PoseCache:
    """Per (rotation r, distance k): vertex offsets (R, D, V, 2) from the origin's pixel, in
    units of the feature-map WIDTH, and visibility (R, D, V) bool (self-occlusion); the grid's
    angles (R, 3) radians and apparent sizes (D,); the camera shape it holds for
    (fx / W, fy / W), bucketed by FOV_BUCKET.

    The cache depends on the camera only through its field of view (perspective strength):
    at runtime offsets scale with the map width and distances follow from the focal,
    d = fx * diameter / (size * W) (`distances`).
    """

    angles: np.ndarray
    sizes: np.ndarray
    offsets: np.ndarray
    visible: np.ndarray
    fx_over_w: float
    fy_over_w: float
    diameter: float

    def distances(self, fx: float, width: int) -> np.ndarray:
        """(D,) object distances of the apparent sizes for a map of `width` with focal fx."""
        return fx * self.diameter / (self.sizes * width)

    @functools.cached_property
    def silhouette_areas(self) -> np.ndarray:
        """(R, D) silhouette area of each grid pose, in units of the map width squared: the
        cuboid is convex, so its silhouette is the convex hull of its projected vertices.
        Computed once per cache (about 0.1 s for the paper grid), not per image."""
        R, D, V, _ = self.offsets.shape
        flat = self.offsets.reshape(R * D, V, 2).astype(np.float32)
        areas = [cv2.contourArea(cv2.convexHull(o)) for o in flat]
        return np.asarray(areas, dtype=np.float64).reshape(R, D)


#: relative width of the field-of-view buckets sharing one cache (perspective changes little)
FOV_BUCKET = 0.05


def fov_bucket(x: float) -> float:
    """The bucket centre of a focal-over-width ratio (caches are shared within a bucket)."""
    return float(np.exp(np.round(np.log(x) / FOV_BUCKET) * FOV_BUCKET))


def _key(mesh: CuboidMesh, grid: GridConfig, fxw: float, fyw: float) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"v": CACHE_VERSION, "grid": asdict(grid), "fov": [fxw, fyw]}).encode())
    for arr in (mesh.vertices, mesh.faces):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:20]


#: width (pixels) of the virtual camera the cache is computed with
_REF_WIDTH = 64


def build_cache(
    mesh: CuboidMesh,
    grid: GridConfig,
    K: np.ndarray,
    width: int,
    cache_dir: Path | None = None,
    device: torch.device | str = "cpu",
) -> PoseCache:
    """The vertex cache of a category mesh and grid for feature maps of this camera shape
    (K (3, 3) of a map `width` pixels wide); loaded from `cache_dir` when present there.

    device: where the projections and z-buffers of a cache not on disk are computed (the
    estimator passes the model's); the cache itself is numpy, on the host and on disk, the
    same whichever device made it (float64 throughout, offsets stored as float32)."""
    fxw, fyw = fov_bucket(K[0, 0] / width), fov_bucket(K[1, 1] / width)
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"{_key(mesh, grid, fxw, fyw)}.npz"
        if path.is_file():
            with np.load(path) as z:
                return PoseCache(
                    z["angles"], z["sizes"], z["offsets"], z["visible"],
                    float(z["fxw"]), float(z["fyw"]), float(z["diameter"]),
                )  # fmt: skip
    W = _REF_WIDTH
    fx, fy = fxw * W, fyw * W
    angles, sizes = grid.angles(), grid.sizes()
    distances = fx * mesh.diameter / (sizes * W)
    # The virtual camera: object origin on the axis at the centre of a canvas large enough
    # for the biggest size, so that visibility is self-occlusion only (the in-map test depends
    # on the location and is made when scoring).
    side = int(3 * W * max(1.0, float(sizes.max())))
    dev = torch.device(device)
    Kc = torch.tensor([[fx, 0.0, (side - 1) / 2], [0.0, fy, (side - 1) / 2], [0.0, 0.0, 1.0]],
                      dtype=torch.float64, device=dev)  # fmt: skip
    Rs = np.stack([pascal3d.rotation_from_angles(*a) for a in angles])  # (R, 3, 3)
    verts = torch.tensor(mesh.vertices, dtype=torch.float64, device=dev)
    faces = torch.tensor(mesh.faces, device=dev)
    focal = torch.tensor([fx, fy], dtype=torch.float64, device=dev)
    n_r, n_d, V = len(Rs), len(distances), len(mesh.vertices)
    offsets = np.zeros((n_r, n_d, V, 2), np.float32)
    visible = np.zeros((n_r, n_d, V), bool)
    for k, d in enumerate(distances):
        for r0 in range(0, n_r, 128):
            R = torch.tensor(Rs[r0 : r0 + 128], device=dev)
            t = torch.tensor([0.0, 0.0, d], dtype=torch.float64, device=dev).expand(len(R), 3)
            vc = transform_points(R, t, verts)
            frag = rasterize(vc, faces, Kc, (side, side), cull_backfaces=True)
            vis = vertex_visibility(vc, faces, Kc, (side, side), frag)
            uv = vc[..., :2] / vc[..., 2:3] * focal
            offsets[r0 : r0 + 128, k] = (uv / W).cpu().numpy()
            visible[r0 : r0 + 128, k] = vis.cpu().numpy()
    cache = PoseCache(angles, sizes, offsets, visible, fxw, fyw, mesh.diameter)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.npz")
        np.savez_compressed(tmp, angles=angles, sizes=sizes, offsets=offsets, visible=visible,
                            fxw=fxw, fyw=fyw, diameter=mesh.diameter)  # fmt: skip
        os.replace(tmp, path)
    return cache
