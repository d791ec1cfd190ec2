"""The category cuboid: the neural mesh's geometry (docs/method.md section 2).

A category is one axis-aligned cuboid in the object frame whose bounds per axis are the shortest
interval holding 99% of all vertices of the category's models. Its surface is sampled as six
independent regular grids, one per side (edge vertices are duplicated on purpose: each side's
features are learned apart), with two outward-facing triangles per grid cell.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from posecore.checks import as_array

# Each side: (normal axis, sign, u axis, v axis). u x v points along the outward normal, so the
# triangles (a, b, c) built below with that order are counter-clockwise seen from outside.
_SIDES = (
    (0, -1.0, 2, 1),  # -x: u = z, v = y  (z x y = -x)
    (0, +1.0, 1, 2),  # +x: u = y, v = z  (y x z = +x)
    (1, -1.0, 0, 2),  # -y: u = x, v = z  (x x z = -y)
    (1, +1.0, 2, 0),  # +y: u = z, v = x  (z x x = +y)
    (2, -1.0, 1, 0),  # -z: u = y, v = x  (y x x = -z)
    (2, +1.0, 0, 1),  # +z: u = x, v = y  (x x y = +z)
)
SIDE_NAMES = ("-x", "+x", "-y", "+y", "-z", "+z")


@dataclass(frozen=True)
class CuboidMesh:
    """A cuboid neural-mesh geometry in the object frame (length units of the dataset).

    Attributes:
        vertices: (V, 3) float64 vertex positions.
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        side_ranges: six (start, stop) vertex index ranges, in SIDE_NAMES order.
        lower, upper: (3,) the cuboid's bounds per axis.
    """

    vertices: np.ndarray
    faces: np.ndarray
    side_ranges: tuple[tuple[int, int], ...]
    lower: np.ndarray
    upper: np.ndarray

    @property
    def extents(self) -> np.ndarray:
        """(3,) side lengths."""
        return self.upper - self.lower

    @property
    def diameter(self) -> float:
        """Length of the cuboid's space diagonal (the ADD-0.1d reference length)."""
        return diagonal(self.lower, self.upper)

    @property
    def keypoints(self) -> np.ndarray:
        """(26, 3) ADD keypoints of this cuboid (see `add_keypoints`)."""
        return add_keypoints(self.lower, self.upper)

    @property
    def vertex_side(self) -> np.ndarray:
        """(V,) index into SIDE_NAMES of the side each vertex lies on."""
        out = np.empty(len(self.vertices), dtype=np.int64)
        for i, (a, b) in enumerate(self.side_ranges):
            out[a:b] = i
        return out


def shortest_interval(values, coverage: float = 0.99) -> tuple[float, float]:
    """The shortest interval [lo, hi] holding at least `coverage` of `values` (N,)."""
    x = np.sort(as_array(values, "values", (None,)))
    if x.size == 0:
        raise ValueError("values: expected at least one value, got none")
    if not 0.0 < coverage <= 1.0:
        raise ValueError(f"coverage: expected a value in (0, 1], got {coverage!r}")
    k = max(1, math.ceil(coverage * x.size - 1e-9))
    widths = x[k - 1 :] - x[: x.size - k + 1]
    i = int(np.argmin(widths))  # first of the shortest: deterministic
    return float(x[i]), float(x[i + k - 1])


def cuboid_bounds(
    model_vertices: Iterable, coverage: float = 0.99
) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis bounds (lower (3,), upper (3,)) holding `coverage` of all models' vertices.

    Args:
        model_vertices: iterable of (Ni, 3) vertex arrays, one per CAD model, in the object frame.
    """
    arrays = [as_array(v, f"model_vertices[{i}]", (None, 3)) for i, v in enumerate(model_vertices)]
    if not arrays:
        raise ValueError("model_vertices: expected at least one model, got none")
    allv = np.concatenate(arrays, axis=0)
    bounds = [shortest_interval(allv[:, axis], coverage) for axis in range(3)]
    lower = np.array([b[0] for b in bounds])
    upper = np.array([b[1] for b in bounds])
    if np.any(upper - lower <= 0):
        raise ValueError(
            f"model_vertices: the models are flat along an axis, extents {upper - lower}"
        )
    return lower, upper


def make_cuboid(lower, upper, n_vertices: int = 1100) -> CuboidMesh:
    """Sample the cuboid [lower, upper] with about `n_vertices` vertices.

    Grid spacing h starts at sqrt(surface area / n_vertices); each side of lengths (Lu, Lv) gets
    round(L / h) + 1 (at least 2) points per direction, and h is then adjusted by bisection so
    that the total (edge vertices counted on every side they bound) is as close to n_vertices
    as the rounding allows. Deterministic.
    """
    lower = as_array(lower, "lower", (3,))
    upper = as_array(upper, "upper", (3,))
    ext = upper - lower
    if np.any(ext <= 0):
        raise ValueError(f"upper: expected upper > lower on every axis, got extents {ext}")
    if int(n_vertices) != n_vertices or n_vertices < 24:
        raise ValueError(f"n_vertices: expected an integer >= 24, got {n_vertices!r}")
    area = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])

    def counts(h: float) -> list[tuple[int, int]]:
        return [
            (max(2, int(round(ext[u] / h)) + 1), max(2, int(round(ext[v] / h)) + 1))
            for _, _, u, v in _SIDES
        ]

    def total(h: float) -> int:
        return sum(nu * nv for nu, nv in counts(h))

    h0 = math.sqrt(area / n_vertices)
    lo, hi = h0 * 0.5, h0 * 4.0  # total(lo) > n_vertices >= total(hi) for any box
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if total(mid) > n_vertices else (lo, mid)
    h = min((lo, hi), key=lambda x: (abs(total(x) - n_vertices), x))
    verts, faces, ranges = [], [], []
    start = 0
    for (normal, sign, u, v), (nu, nv) in zip(_SIDES, counts(h), strict=True):
        gu = np.linspace(lower[u], upper[u], nu)
        gv = np.linspace(lower[v], upper[v], nv)
        GU, GV = np.meshgrid(gu, gv, indexing="ij")  # (nu, nv)
        P = np.empty((nu * nv, 3))
        P[:, u] = GU.ravel()
        P[:, v] = GV.ravel()
        P[:, normal] = upper[normal] if sign > 0 else lower[normal]
        idx = start + np.arange(nu * nv).reshape(nu, nv)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()  # (i, j), (i+1, j)
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()  # (i+1, j+1), (i, j+1)
        # Steps along +u then +v turn counter-clockwise about u x v = the outward normal.
        faces.append(np.stack([a, b, c], axis=1))
        faces.append(np.stack([a, c, d], axis=1))
        verts.append(P)
        ranges.append((start, start + nu * nv))
        start += nu * nv
    return CuboidMesh(
        vertices=np.concatenate(verts, axis=0),
        faces=np.concatenate(faces, axis=0).astype(np.int64),
        side_ranges=tuple(ranges),
        lower=lower.copy(),
        upper=upper.copy(),
    )


def diagonal(lower, upper) -> float:
    """Length of the space diagonal of the box [lower, upper] (each (3,)): a category's
    diameter, the ADD-0.1d reference length and the gate of `c2f eval`'s matching."""
    return float(np.linalg.norm(as_array(upper, "upper", (3,)) - as_array(lower, "lower", (3,))))


def add_keypoints(lower, upper) -> np.ndarray:
    """The 26 ADD points (26, 3): the 3x3x3 grid of {min, mid, max} per axis without the centre."""
    lower = as_array(lower, "lower", (3,))
    upper = as_array(upper, "upper", (3,))
    levels = np.stack([lower, (lower + upper) / 2.0, upper], axis=0)  # (3 levels, 3 axes)
    ii, jj, kk = np.meshgrid(range(3), range(3), range(3), indexing="ij")
    grid = np.stack([levels[ii.ravel(), 0], levels[jj.ravel(), 1], levels[kk.ravel(), 2]], axis=1)
    return np.delete(grid, 13, axis=0)  # index 13 = (1, 1, 1), the centre


def mirror_vertex_map(mesh: CuboidMesh, axis: int = 0) -> np.ndarray:
    """(V,) index of the vertex nearest to each vertex mirrored about the cuboid's centre plane
    normal to `axis` (0 = x: a horizontal image flip of a front view). Used to re-index vertex
    labels when an image is flipped.
    """
    if axis not in (0, 1, 2):
        raise ValueError(f"axis: expected 0, 1 or 2, got {axis!r}")
    centre = (mesh.lower + mesh.upper) / 2.0
    mirrored = mesh.vertices.copy()
    mirrored[:, axis] = 2.0 * centre[axis] - mirrored[:, axis]
    # Nearest neighbour among vertices of the mirrored side only (sides are separate grids).
    side = mesh.vertex_side
    mirror_side = side.copy()
    if axis == 0:
        mirror_side = np.where(side == 0, 1, np.where(side == 1, 0, side))
    elif axis == 1:
        mirror_side = np.where(side == 2, 3, np.where(side == 3, 2, side))
    else:
        mirror_side = np.where(side == 4, 5, np.where(side == 5, 4, side))
    out = np.empty(len(mesh.vertices), dtype=np.int64)
    for s in range(6):
        src = np.flatnonzero(side == s)
        a, b = mesh.side_ranges[int(mirror_side[src[0]])]
        cand = mesh.vertices[a:b]
        d2 = ((mirrored[src, None, :] - cand[None, :, :]) ** 2).sum(-1)
        out[src] = a + np.argmin(d2, axis=1)
    return out
