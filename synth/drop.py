"""Dropped layouts (`layout: drop`), the bpy-free half: where each object is released, how
a simulated drop is judged at rest, how its rotations are read back, and how the occlusion
search adapts from one drop to the next. synth/blender/physics.py runs the simulation.

Frames: world z up, the ground z = 0, metres; poses world_from_obj (4, 4) with a separate
uniform mesh scale, as in synth.spec.

Release (`release_poses`, drop k of a scene attempt, stream aspect_rng(seed, "drop", k)):
targets and distractors over the sampler's standing poses, tilted by up to tilt_deg about a
random horizontal axis; each occluder over a ground point between the camera and its target
(synth.occluder_placement.ground_pose of a random physical placement, its lateral offset
within `spread` target radii, its size times `size`), generic occluders at any turn,
category ones tilted as the targets. Objects are released in that order (targets,
distractors, occluders), each with its lowest point a gap of `height` bounding radii above
the ground or above the highest object released before it whose footprint circle meets its
own: no two start interpenetrating, and objects dropped over others land on them (stacks).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from posecore import se3
from synth.occluder_placement import footprint_radius, ground_pose, random_placement
from synth.pool import build_mesh
from synth.sampler import aspect_rng
from synth.spec import DropSpec, ObjectSpec, SceneSpec

#: frames per simulated second (Blender's default scene rate; Bullet steps
#: SUBSTEPS_PER_FRAME times per frame)
FPS = 24
SUBSTEPS_PER_FRAME = 10
#: the frames over which every object must stay below the rest speed (0.25 s)
REST_FRAMES = 6
#: the largest occluder size factor the search grows to (times the sampled size)
MAX_SIZE = 2.5
#: occluders' lateral spread about the camera-target ray at the first drop (target radii)
FIRST_SPREAD = 1.5


@dataclass
class Release:
    """Where one object starts its fall: world_from_obj (4, 4, a rotation and a translation,
    metres) and its uniform mesh scale."""

    world_from_obj: np.ndarray
    scale: float


def _points(obj: ObjectSpec, R: np.ndarray, scale: float) -> np.ndarray:
    """The mesh's vertices (N, 3) scaled and turned by R (3, 3), not yet moved."""
    return build_mesh(obj.source).vertices * scale @ R.T


def _tilt(rng: np.random.Generator, tilt_deg: float) -> np.ndarray:
    """A turn (3, 3) by up to tilt_deg about a random horizontal axis (two draws)."""
    axis_angle, u = rng.uniform(0.0, 2 * math.pi), rng.uniform()
    axis = np.array([math.cos(axis_angle), math.sin(axis_angle), 0.0])
    return se3.axis_angle_to_matrix(axis * math.radians(tilt_deg) * u)


def release_poses(
    spec: SceneSpec, drop: int, spread: dict[int, float], size: dict[int, float]
) -> dict[int, Release]:
    """gt_id -> Release of every object of the scene for drop `drop` (module docstring).

    spread: target gt_id -> the occluders' largest lateral offset from the camera-target
    ray (target radii at their depth; FIRST_SPREAD when absent); size: target gt_id -> a
    factor on its occluders' sampled sizes (1 when absent). Deterministic for (spec.seed,
    drop, spread, size)."""
    params = spec.drop or DropSpec()
    rng = aspect_rng(spec.seed, "drop", drop)
    world_from_cam = np.asarray(spec.world_from_cam, float)
    by_gt = {o.gt_id: o for o in spec.objects}
    order = spec.targets() + spec.distractors()
    order += [o for o in spec.objects if o.role == "occluder"]
    placed: list[tuple[np.ndarray, float, float]] = []  # footprint centre, radius, top z
    out: dict[int, Release] = {}
    for obj in order:
        built = build_mesh(obj.source)
        lo, hi = built.vertices.min(0), built.vertices.max(0)
        mesh_centre = (lo + hi) / 2
        mesh_radius = float(np.linalg.norm(built.vertices - mesh_centre, axis=1).max())
        tilt = _tilt(rng, params.tilt_deg)
        if obj.role == "occluder":
            aimed = obj.aimed_at
            assert aimed is not None  # every occluder of a scene is aimed at a target
            target = by_gt[aimed]
            T_t = np.asarray(target.world_from_obj, float)
            t_built = build_mesh(target.source)
            t_lo, t_hi = t_built.vertices.min(0), t_built.vertices.max(0)
            t_centre = (t_lo + t_hi) / 2
            t_radius = float(np.linalg.norm(t_built.vertices - t_centre, axis=1).max())
            world_centre = se3.transform_points(T_t, t_centre[None])[0]
            t_pts = (t_built.vertices - t_centre) @ T_t[:3, :3].T
            p = random_placement(rng, obj.category != "generic", "physical")
            reach = spread.get(aimed, FIRST_SPREAD)
            p = p.with_offset(rng.uniform(0.0, reach))
            grow = 1.0 if obj.rigid else size.get(aimed, 1.0)
            p = dataclasses.replace(p, size=p.size * grow)
            turn = se3.random_rotation(rng) if obj.category == "generic" else tilt
            T, scale = ground_pose(
                p, world_from_cam, world_centre, t_radius, built.vertices, mesh_radius, turn,
                footprint_radius(t_pts, np.zeros(2)), 1.0 if obj.rigid else None,
            )  # fmt: skip
            R, foot = T[:3, :3], T[:3, 3]
        else:
            T = np.asarray(obj.world_from_obj, float)
            scale = float(obj.scale)
            R = tilt @ T[:3, :3]
            foot = T[:3, 3] + T[:3, :3] @ (mesh_centre * scale) - R @ (mesh_centre * scale)
        pts = _points(obj, R, scale) + foot
        mid = (pts[:, :2].min(0) + pts[:, :2].max(0)) / 2
        r_flat = footprint_radius(pts, mid)
        base = max([top for c, r, top in placed if np.linalg.norm(mid - c) < r + r_flat] + [0.0])
        gap = rng.uniform(*params.height) * mesh_radius * scale
        t = foot + [0.0, 0.0, base + gap - pts[:, 2].min()]
        placed.append((mid, r_flat, float(pts[:, 2].max() - pts[:, 2].min() + base + gap)))
        out[obj.gt_id] = Release(se3.make_transform(R, t), float(scale))
    return out


def speed_bound(prev: np.ndarray, cur: np.ndarray, radius: float, fps: float = FPS) -> float:
    """An upper bound (m/s) on the speed of every point of a rigid object within `radius`
    metres of its origin between two frames' world_from_obj (4, 4, rotation part unscaled):
    its origin's displacement plus the turn angle times the radius, per frame time. The
    angle is 2 asin(|R1 - R0|_F / sqrt(8)), exact for rotations and well conditioned near 0
    (acos of the trace would turn float32 rounding of 1e-7 into 3e-4 rad)."""
    diff = float(np.linalg.norm(cur[:3, :3] - prev[:3, :3]))
    angle = 2.0 * math.asin(min(1.0, diff / math.sqrt(8.0)))
    return float((np.linalg.norm(cur[:3, 3] - prev[:3, 3]) + angle * radius) * fps)


def rigid_pose(matrix_world: np.ndarray) -> tuple[np.ndarray, float]:
    """(world_from_obj (4, 4) float64 with an orthonormal rotation, uniform scale) of a
    Blender matrix_world (4, 4; rotation times scale, single precision): the scale is the
    mean column norm, the rotation the nearest one (SVD) to the unscaled part, the
    translation kept as read."""
    M = np.asarray(matrix_world, float)
    A = M[:3, :3]
    scale = float(np.linalg.norm(A, axis=0).mean())
    U, _, Vt = np.linalg.svd(A / scale)
    R = U @ Vt
    if np.linalg.det(R) < 0:  # a reflection cannot come out of the simulation; guard anyway
        U[:, -1] *= -1
        R = U @ Vt
    return se3.make_transform(R, M[:3, 3]), scale


@dataclass
class DropSearch:
    """What the occlusion search changes from one drop to the next, per target gt_id: the
    occluders' lateral spread (target radii) and a factor on their sizes. A target that
    measures less cover than its level's bin brings its occluders nearer to the ray (spread
    x 0.6) and, once they are on it, grows them (x 1.25, at most MAX_SIZE); one with more
    cover spreads them (x 1.5 + 0.3)."""

    spread: dict[int, float] = field(default_factory=dict)
    size: dict[int, float] = field(default_factory=dict)

    def update(self, gt_id: int, occ_ratio: float, bin_: tuple[float, float]) -> None:
        """Adapt target gt_id's occluders to its measured occlusion ratio and level bin."""
        spread = self.spread.get(gt_id, FIRST_SPREAD)
        if occ_ratio < bin_[0]:
            if spread < 0.3:
                self.size[gt_id] = min(MAX_SIZE, self.size.get(gt_id, 1.0) * 1.25)
            self.spread[gt_id] = spread * 0.6
        elif occ_ratio >= bin_[1]:
            self.spread[gt_id] = spread * 1.5 + 0.3
