"""Generic occluder shapes (boxes, cylinders, spheres, capsules, cones, plates), bpy-free.

Each shape is centred at its bounding-box centre with a bounding-sphere radius of about 0.5 m
(the renderer scales it to the size an occlusion level needs), deterministic for its seed.
"""

from __future__ import annotations

import numpy as np
import trimesh

GENERIC_SHAPES = ("box", "cylinder", "sphere", "capsule", "cone", "plate")


def make_generic(shape: str, seed: int) -> trimesh.Trimesh:
    """A generic occluder mesh of the given shape with random proportions."""
    if shape not in GENERIC_SHAPES:
        raise ValueError(f"shape: expected one of {GENERIC_SHAPES}, got {shape!r}")
    rng = np.random.default_rng([seed, GENERIC_SHAPES.index(shape)])
    if shape == "box":
        mesh = trimesh.creation.box(extents=rng.uniform(0.3, 1.0, 3))
    elif shape == "cylinder":
        mesh = trimesh.creation.cylinder(
            radius=rng.uniform(0.15, 0.4), height=rng.uniform(0.4, 1.0), sections=24
        )
    elif shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
        mesh.apply_scale(rng.uniform(0.6, 1.0, 3))
    elif shape == "capsule":
        mesh = trimesh.creation.capsule(
            height=rng.uniform(0.3, 0.7), radius=rng.uniform(0.1, 0.3), count=[16, 8]
        )
    elif shape == "cone":
        mesh = trimesh.creation.cone(
            radius=rng.uniform(0.2, 0.45), height=rng.uniform(0.5, 1.0), sections=24
        )
    else:  # plate: a thin slab, like a sign or a board
        mesh = trimesh.creation.box(
            extents=[rng.uniform(0.5, 1.0), rng.uniform(0.03, 0.08), rng.uniform(0.4, 0.9)]
        )
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    radius = float(np.linalg.norm(mesh.vertices, axis=1).max())
    mesh.apply_scale(0.5 / radius)
    return mesh
