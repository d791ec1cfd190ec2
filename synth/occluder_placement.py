"""Occlusion measurement and occluder placement (bpy-free; numpy + opencv).

Measurement is exact: ID masks from the renderer's label pass against each target's own
full-silhouette (amodal) mask rendered alone on an expanded canvas. Placement search is cheap:
an occluder's image footprint is estimated by the convex hull of its projected vertices, and
its lateral offset from the camera-target ray is bisected until the estimated covered share of
the target's full mask reaches the goal; one exact label pass then verifies it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np
import trimesh

from posecore import se3


@dataclass
class TargetOcclusion:
    """Exact occlusion figures of one target in one image.

    full_in: pixels of its full silhouette inside the image; full_total: on the expanded
    canvas (inside + outside); visible: pixels where it is the front surface.
    """

    gt_id: int
    full_in: int
    full_total: int
    visible: int
    occ_ratio: float
    trunc_ratio: float
    occluders: dict[int, int] = field(default_factory=dict)


def measure(
    id_map: np.ndarray, full_masks: dict[int, np.ndarray], full_totals: dict[int, int]
) -> dict[int, TargetOcclusion]:
    """Occlusion of each target from the label pass.

    Args:
        id_map: (H, W) int, gt_id + 1 of the front object per pixel, 0 for background.
        full_masks: gt_id -> (H, W) bool full silhouette inside the image.
        full_totals: gt_id -> pixel count of the full silhouette on the expanded canvas.
    """
    out = {}
    for gid, full in full_masks.items():
        full_in = int(full.sum())
        visible = int(((id_map == gid + 1) & full).sum())
        covering = id_map[full & (id_map != gid + 1)]
        ids, counts = np.unique(covering, return_counts=True)
        occluders = {int(i) - 1: int(c) for i, c in zip(ids, counts, strict=True) if i > 0}
        total = max(full_totals[gid], full_in)
        out[gid] = TargetOcclusion(
            gt_id=gid,
            full_in=full_in,
            full_total=total,
            visible=visible,
            occ_ratio=(full_in - visible) / full_in if full_in else 1.0,
            trunc_ratio=(total - full_in) / total if total else 1.0,
            occluders=occluders,
        )
    return out


def hull_mask(points_cam: np.ndarray, K: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W) bool: the convex hull of points (N, 3) in front of the camera, projected with K.

    An over-estimate of a mesh's silhouette (exact for convex meshes up to edge pixels).
    """
    pts = points_cam[points_cam[:, 2] > 1e-6]
    mask = np.zeros((height, width), np.uint8)
    if len(pts) < 3:
        return mask.astype(bool)
    uv = pts[:, :2] / pts[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    hull = cv2.convexHull(np.round(uv * 16).astype(np.int32))
    cv2.fillConvexPoly(mask, hull, 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


@dataclass(frozen=True)
class Placement:
    """Where an occluder sits relative to the camera-target ray.

    lam: depth fraction along the ray from the camera centre to the target centre; phi:
    direction of the lateral offset in the image plane (radians); offset: lateral distance in
    units of the target's apparent radius at that depth; size: occluder radius over the
    target's apparent radius at that depth; rotvec: occluder orientation (axis-angle, world).
    """

    lam: float
    phi: float
    offset: float
    size: float
    rotvec: tuple[float, float, float]
    #: physical layouts: which resting pose (a share in [0, 1) of the mesh's stable poses) and
    #: the turn about world z (radians) of an occluder standing on the ground
    rest: float = 0.0
    yaw: float = 0.0

    def with_offset(self, offset: float) -> Placement:
        return dataclasses.replace(self, offset=float(offset))


#: depth fractions (lam) of a random placement: floating occluders anywhere between camera and
#: target; occluders standing on the ground near the target, where a camera looking down on
#: the scene sees them in front of it (midway they would project below it)
LAM_RANGE = {"stress": (0.35, 0.75), "physical": (0.7, 0.95)}


def random_placement(rng: np.random.Generator, upright: bool, layout: str = "stress") -> Placement:
    """A random placement; `upright` occluders (category shapes) only turn about world z."""
    if upright:
        rotvec = (0.0, 0.0, float(rng.uniform(-math.pi, math.pi)))
    else:
        rotvec = tuple(float(x) for x in se3.matrix_to_axis_angle(se3.random_rotation(rng)))
    return Placement(
        lam=float(rng.uniform(*LAM_RANGE[layout])),
        phi=float(rng.uniform(0, 2 * math.pi)),
        offset=0.0,
        size=float(rng.uniform(0.6, 1.1)),
        rotvec=rotvec,
        rest=float(rng.uniform()),
        yaw=float(rng.uniform(-math.pi, math.pi)),
    )


def occluder_pose(
    placement: Placement,
    world_from_cam: np.ndarray,
    target_centre: np.ndarray,
    target_radius: float,
    mesh_radius: float,
    fixed_scale: float | None = None,
) -> tuple[np.ndarray, float]:
    """(world_from_obj (4, 4), mesh scale) of an occluder at `placement`.

    The occluder's centre is lam of the way from the camera to the target centre, moved
    sideways (perpendicular to that ray, along image direction phi) by offset * lam * r_t; its
    bounding radius is size * lam * r_t, so at lam its image is `size` times the target's
    (with `fixed_scale`, e.g. 1 for a same-category occluder, size is ignored).
    """
    cam_centre = world_from_cam[:3, 3]
    ray = target_centre - cam_centre
    r_at = placement.lam * target_radius
    right, down = world_from_cam[:3, 0], world_from_cam[:3, 1]
    # make the lateral axes exactly perpendicular to the ray
    n = ray / np.linalg.norm(ray)
    right = right - n * np.dot(right, n)
    right /= np.linalg.norm(right)
    down = np.cross(n, right)
    lateral = math.cos(placement.phi) * right + math.sin(placement.phi) * down
    centre = cam_centre + placement.lam * ray + placement.offset * r_at * lateral
    scale = placement.size * r_at / mesh_radius if fixed_scale is None else fixed_scale
    R = se3.axis_angle_to_matrix(np.asarray(placement.rotvec))
    return se3.make_transform(R, centre), float(scale)


def rest_rotations(vertices: np.ndarray, faces: np.ndarray, key: str) -> tuple[np.ndarray, ...]:
    """The rotations (3, 3) that set a mesh on a horizontal plane in one of its stable resting
    poses (trimesh.poses.compute_stable_poses: faces of the convex hull under which the centre
    of mass falls), most probable first; cached per `key` (the mesh source)."""
    return _rest_rotations(key, vertices.tobytes(), faces.tobytes(), vertices.shape, faces.shape)


@lru_cache(maxsize=256)
def _rest_rotations(key, v_bytes, f_bytes, v_shape, f_shape) -> tuple[np.ndarray, ...]:
    del key  # the cache key; the bytes below are the mesh itself
    v = np.frombuffer(v_bytes, np.float64).reshape(v_shape)
    f = np.frombuffer(f_bytes, np.int64).reshape(f_shape)
    mesh = trimesh.Trimesh(v, f, process=False)
    transforms, _probs = trimesh.poses.compute_stable_poses(mesh.convex_hull)
    rots = tuple(np.asarray(T[:3, :3], float) for T in transforms)
    return rots or (np.eye(3),)


def footprint_radius(points: np.ndarray, centre: np.ndarray | None = None) -> float:
    """Radius of the footprint circle of points (N, 3) in world axes (z up): the largest
    horizontal distance from `centre` (its x, y; default the middle of the points' x-y box)."""
    flat = np.asarray(points, float)[:, :2]
    mid = (flat.min(axis=0) + flat.max(axis=0)) / 2 if centre is None else np.asarray(centre)[:2]
    return float(np.linalg.norm(flat - mid, axis=1).max())


def ground_pose(
    placement: Placement,
    world_from_cam: np.ndarray,
    target_centre: np.ndarray,
    target_radius: float,
    vertices: np.ndarray,
    mesh_radius: float,
    rest: np.ndarray,
    target_footprint: float = 0.0,
    fixed_scale: float | None = None,
) -> tuple[np.ndarray, float]:
    """(world_from_obj (4, 4), mesh scale) of an occluder standing on the ground (z = 0).

    Physical layouts: the occluder rests on the ground in the resting rotation `rest` (3, 3),
    turned by placement.yaw about world z; its bounding-box centre stands over the ground
    point lam of the way from the camera's foot to the target's foot, moved sideways
    (horizontally, to the side cos(phi) points at) by offset * lam * r_t; its size is as in
    `occluder_pose` (at lam its image is about `size` times the target's). lam is lowered
    until the occluder's footprint circle clears the target's (`target_footprint`, metres,
    about the target centre), so the two never interpenetrate. vertices (N, 3): the mesh in
    its own frame (metres at scale 1). `fixed_scale`: as in `occluder_pose`.
    """
    cam_ground = np.array([world_from_cam[0, 3], world_from_cam[1, 3], 0.0])
    target_ground = np.array([target_centre[0], target_centre[1], 0.0])
    ray = target_ground - cam_ground
    dist = max(float(np.linalg.norm(ray)), 1e-9)
    n = ray / dist
    side = np.array([-n[1], n[0], 0.0]) * (1.0 if math.cos(placement.phi) >= 0 else -1.0)
    R = se3.rotation_about("z", placement.yaw) @ rest
    turned = vertices @ R.T
    flat_radius = footprint_radius(turned)  # at scale 1
    lam = float(np.clip(placement.lam, 0.1, 0.98))
    for _ in range(2):  # lam only falls, and the scale with it: the clearance only grows
        scale = placement.size * lam * target_radius / mesh_radius
        scale = scale if fixed_scale is None else fixed_scale
        # the footprint circles of occluder and target stay apart (no interpenetration)
        room = (dist - target_footprint - 1.05 * flat_radius * scale) / dist
        lam = float(min(lam, max(room, 0.1)))
    r_at = lam * target_radius
    scale = placement.size * r_at / mesh_radius if fixed_scale is None else fixed_scale
    pts = turned * scale
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    foot = cam_ground + lam * ray + placement.offset * r_at * side
    t = np.array([foot[0] - (lo[0] + hi[0]) / 2, foot[1] - (lo[1] + hi[1]) / 2, -lo[2]])
    return se3.make_transform(R, t), float(scale)


class CollisionWorld:
    """Meshes kept between collision queries (trimesh's CollisionManager on FCL): an object's
    bounding-volume hierarchy is built once per (name, key), e.g. per scale, and a later
    `set` with the same key only moves it; the occlusion search asks again after every step."""

    def __init__(self) -> None:
        self._manager = trimesh.collision.CollisionManager()
        self._keys: dict[str, object] = {}

    def set(self, name: str, vertices, faces, world_from_obj, key: object = None) -> None:
        """Place object `name`: vertices (N, 3) already scaled, faces (F, 3), world_from_obj
        (4, 4); the mesh is rebuilt only when `key` differs from its last one."""
        T = np.asarray(world_from_obj, float)
        if name in self._keys and self._keys[name] == key:
            self._manager.set_transform(name, T)
            return
        if name in self._keys:
            self._manager.remove_object(name)
        self._manager.add_object(name, trimesh.Trimesh(vertices, faces, process=False), T)
        self._keys[name] = key

    def keep_only(self, names: set[str]) -> None:
        """Drop the objects not named (e.g. a ladder's occluders of other images)."""
        for name in [n for n in self._keys if n not in names]:
            self._manager.remove_object(name)
            del self._keys[name]

    def pairs(self) -> set:
        """Pairs of names of objects whose meshes interpenetrate. Touching counts only where
        FCL reports contact; the ground is not an object here."""
        hit, names = self._manager.in_collision_internal(return_names=True)
        return set(names) if hit else set()


def colliding_pairs(objects: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> set:
    """Pairs of names of objects whose meshes interpenetrate, asked once. objects: (name,
    vertices (N, 3) already scaled, faces (F, 3), world_from_obj (4, 4))."""
    world = CollisionWorld()
    for name, v, f, T in objects:
        world.set(name, v, f, T)
    return world.pairs()


def bisect_offset(coverage, goal: float, hi: float, iters: int = 12) -> float:
    """The offset in [0, hi] whose coverage(offset) (non-increasing) is closest to goal."""
    lo_o, hi_o = 0.0, hi
    if coverage(lo_o) <= goal:
        return lo_o  # even centred the occluder covers too little: best effort
    for _ in range(iters):
        mid = 0.5 * (lo_o + hi_o)
        if coverage(mid) > goal:
            lo_o = mid
        else:
            hi_o = mid
    return 0.5 * (lo_o + hi_o)
