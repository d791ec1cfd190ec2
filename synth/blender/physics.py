"""Rigid-body settling of a dropped layout with Blender's own Bullet (bpy 5.0.1, headless).

`settle` releases objects from given poses onto a passive ground box whose top face is the
ground z = 0, steps the simulation one frame at a time (`scene.frame_set`; FPS frames per
simulated second, SUBSTEPS_PER_FRAME Bullet steps each), reads every object's matrix_world
after each frame, stops once every object has stayed below the rest speed for the last
REST_FRAMES frames (synth.drop.speed_bound) or the time limit has passed, and then takes the
simulation down again (the rigid-body world and the ground box removed, the frame back to 1)
and sets each object to its settled pose (synth.drop.rigid_pose: the rotation made exactly
orthonormal in double precision), so that the label passes and the RGB pass render exactly
the poses returned, which are what the labels say.

Collision shapes: convex hulls (Bullet's btConvexHullShape of the mesh's vertices). A
triangle-mesh shape for moving bodies (GImpact) is slow and unstable: thin parts tunnel,
contacts jitter and piles take long to come to rest; the hull of a car or a box is its own
resting surface, and a concave shape (a chair) rests on its hull's faces (no object enters
its concavities). The ground is a Bullet box (its margin lies inside the box, so contacts
are at z = 0). Measured in bpy 5.0.1 (docs/blender.md): the same releases give bit-identical
poses, in one process and across processes.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
import trimesh

from synth.blender.scene import set_object_pose
from synth.drop import FPS, REST_FRAMES, SUBSTEPS_PER_FRAME, rigid_pose, speed_bound

#: Bullet solver iterations per step (Blender's default is 10; stacks settle better with more)
SOLVER_ITERATIONS = 20
#: material of every dropped body: friction and bounce (restitution) of Bullet contacts
FRICTION = 0.6
RESTITUTION = 0.0
#: damping per second of linear and angular velocity: also what stops shapes rolling (Blender
#: exposes no rolling friction), so that a round shape comes to rest within the time limit
LINEAR_DAMPING = 0.3
ANGULAR_DAMPING = 0.6
#: Bullet's sleeping of a body slower than these (m/s, rad/s) for 2 s (its own timer): ends
#: the slow creep of bodies leaning on others (25 of 36 drops of the tiny preset at rest
#: within 6 s with it, 24 without; the rest rule itself is the speed bound's)
DEACTIVATE: tuple[float, float] | None = (0.05, 0.1)
#: kg per cubic metre of every body (the mass of a body is its hull's volume times this)
DENSITY = 500.0
#: the ground box: half its side and its thickness (metres), its top face at z = 0
GROUND_HALF = 500.0
GROUND_THICKNESS = 2.0


@dataclass
class Settled:
    """A simulated drop: each object's settled world_from_obj (4, 4, orthonormal rotation,
    metres) and scale in the order given, whether all came to rest (and after how many
    frames), and the largest speed bound (m/s) over the last REST_FRAMES frames."""

    poses: list[np.ndarray]
    scales: list[float]
    rested: bool
    frames: int
    speed: float

    @property
    def seconds(self) -> float:
        """Simulated time (s)."""
        return self.frames / FPS


def _ground():
    """A passive box, top face at z = 0, hidden from every render."""
    mesh = bpy.data.meshes.new("c2f_drop_ground")
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    mesh.from_pydata(np.asarray(box.vertices).tolist(), [], np.asarray(box.faces).tolist())
    mesh.update()
    obj = bpy.data.objects.new("c2f_drop_ground", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.scale = (2 * GROUND_HALF, 2 * GROUND_HALF, GROUND_THICKNESS)
    obj.location = (0.0, 0.0, -GROUND_THICKNESS / 2)
    obj.hide_render = True
    return obj


def _add_body(obj, kind: str, shape: str) -> None:
    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj]):
        result = bpy.ops.rigidbody.object_add(type=kind)
    if result != {"FINISHED"}:
        raise RuntimeError(f"bpy.ops.rigidbody.object_add failed for {obj.name}: {result}")
    obj.rigid_body.collision_shape = shape


def _hull_volume(obj, scale: float) -> float:
    """Volume (m^3) of the convex hull of the object's mesh at `scale`."""
    v = np.array([p.co[:] for p in obj.data.vertices], float) * scale
    try:
        return max(float(trimesh.convex.convex_hull(v).volume), 1e-9)
    except Exception:  # a flat or degenerate mesh (qhull refuses it): its box, thickened
        ext = np.maximum(v.max(0) - v.min(0), 1e-3)
        return float(np.prod(ext))


def settle(
    objs: list,
    starts: list[np.ndarray],
    scales: list[float],
    radii: list[float],
    settle_s: float,
    rest_speed: float,
) -> Settled:
    """Drop the bpy mesh objects `objs` from world_from_obj `starts` (4, 4 each, metres) at
    uniform `scales` onto the ground and let them settle (module docstring).

    radii: each object's bounding radius about its origin at its scale (metres), for the
    speed bound; settle_s: the simulated time limit (s); rest_speed: m/s. The objects are
    left at their settled poses (or where they were at the time limit) and the scene holds
    no rigid-body world afterwards."""
    scene = bpy.context.scene
    if scene.rigidbody_world is not None:
        bpy.ops.rigidbody.world_remove()
    scene.frame_set(1)
    for obj, T, s in zip(objs, starts, scales, strict=True):
        set_object_pose(obj, T, s)
    ground = _ground()
    if bpy.ops.rigidbody.world_add() != {"FINISHED"}:
        raise RuntimeError("bpy.ops.rigidbody.world_add failed")
    world = scene.rigidbody_world
    world.substeps_per_frame = SUBSTEPS_PER_FRAME
    world.solver_iterations = SOLVER_ITERATIONS
    world.time_scale = 1.0
    scene.render.fps, scene.render.fps_base = FPS, 1.0
    max_frames = int(np.ceil(settle_s * FPS))
    world.point_cache.frame_start = 1
    world.point_cache.frame_end = max_frames + 1
    _add_body(ground, "PASSIVE", "BOX")
    ground.rigid_body.friction = FRICTION
    for obj, s in zip(objs, scales, strict=True):
        _add_body(obj, "ACTIVE", "CONVEX_HULL")
        rb = obj.rigid_body
        rb.mesh_source = "BASE"
        rb.friction, rb.restitution = FRICTION, RESTITUTION
        rb.linear_damping, rb.angular_damping = LINEAR_DAMPING, ANGULAR_DAMPING
        rb.mass = DENSITY * _hull_volume(obj, s)
        rb.use_deactivation = DEACTIVATE is not None
        if DEACTIVATE is not None:
            rb.deactivate_linear_velocity, rb.deactivate_angular_velocity = DEACTIVATE
    try:
        history: list[float] = []
        prev = [rigid_pose(np.array(o.matrix_world))[0] for o in objs]
        frame = 1
        rested = False
        while frame < max_frames + 1:
            frame += 1
            scene.frame_set(frame)
            cur = [rigid_pose(np.array(o.matrix_world))[0] for o in objs]
            history.append(
                max(
                    (speed_bound(a, b, r) for a, b, r in zip(prev, cur, radii, strict=True)),
                    default=0.0,
                )
            )
            prev = cur
            if len(history) >= REST_FRAMES and max(history[-REST_FRAMES:]) < rest_speed:
                rested = True
                break
        settled = [rigid_pose(np.array(o.matrix_world)) for o in objs]
    finally:
        bpy.ops.rigidbody.world_remove()
        mesh = ground.data
        bpy.data.objects.remove(ground, do_unlink=True)
        bpy.data.meshes.remove(mesh)
        scene.frame_set(1)
    poses = [T for T, _ in settled]
    for obj, T, s in zip(objs, poses, scales, strict=True):
        set_object_pose(obj, T, s)  # the simulation's pose, exactly as the labels hold it
    return Settled(
        poses, [float(s) for s in scales], rested, frame - 1,
        max(history[-REST_FRAMES:], default=0.0),
    )  # fmt: skip
