"""Mesh primitives and the generic geometry behind them: boxes, cylinders, capsules, cones,
ellipsoids, tori, frusta, beams, thin panels, lofts of elliptic rings, surfaces of revolution,
convex hulls, (y, z) profiles swept across x and the arched vehicle body, with the vector and
2-D polygon (clipping, area) helpers they use. Each mesh is a closed trimesh wound outward,
placed by rigid motions and positive scalings only (no boolean operations, no mirroring).

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


def _translation(offset) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = offset
    return m


def _align_z(p0, p1) -> tuple[np.ndarray, float]:
    """(4, 4) rotation taking +z to the direction p0 -> p1, and the length |p1 - p0|."""
    d = np.asarray(p1, float) - np.asarray(p0, float)
    length = float(np.linalg.norm(d))
    return trimesh.geometry.align_vectors(_Z, d / length), length


def _box(center, size) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=np.asarray(size, float), transform=_translation(center))


def _box_lohi(a, b) -> trimesh.Trimesh:
    """The axis-aligned box spanned by two opposite corners (in any order)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return _box((a + b) / 2.0, np.abs(b - a))


def _cyl(p0, p1, r: float, sections: int = 16) -> trimesh.Trimesh:
    segment = np.array([p0, p1], dtype=float)
    return trimesh.creation.cylinder(radius=r, segment=segment, sections=sections)


def _capsule(p0, p1, r: float, count=(8, 6)) -> trimesh.Trimesh:
    T, length = _align_z(p0, p1)
    T[:3, 3] = (np.asarray(p0, float) + np.asarray(p1, float)) / 2.0
    return trimesh.creation.capsule(height=length, radius=r, count=list(count), transform=T)


def _cone(base, tip, r: float, sections: int = 16) -> trimesh.Trimesh:
    T, length = _align_z(base, tip)
    T[:3, 3] = base
    return trimesh.creation.cone(radius=r, height=length, sections=sections, transform=T)


def _ellipsoid(center, radii, subdivisions: int = 1) -> trimesh.Trimesh:
    s = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = s.vertices * np.asarray(radii, float) + np.asarray(center, float)
    return trimesh.Trimesh(v, s.faces, process=False)


def _hull(points) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=float))


def _sym(rows) -> list[tuple[float, float, float]]:
    """Points (+-w, y, z) for rows (w, y, z): a set symmetric about the plane x = 0."""
    return [(sx * w, y, z) for sx in (-1.0, 1.0) for w, y, z in rows]


def _torus_x(center, major: float, minor: float, n_major: int = 24, n_minor: int = 6):
    """A torus around the x axis (a wheel's tyre rolling along y)."""
    T = trimesh.transformations.rotation_matrix(math.pi / 2, _Y)  # z -> x
    T[:3, 3] = center
    return trimesh.creation.torus(major, minor, n_major, n_minor, transform=T)


def _perp(d: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Unit vector perpendicular to unit `d`, as close to `hint` as possible."""
    u = hint - np.dot(hint, d) * d
    if np.linalg.norm(u) < 1e-9:
        alt = _Z if abs(d[2]) < 0.9 else _X
        u = alt - np.dot(alt, d) * d
    return u / np.linalg.norm(u)


def _beam(p0, p1, a: float, b: float, a_dir=_X) -> trimesh.Trimesh:
    """A rectangular bar from p0 to p1 with side `a` along `a_dir` (made perpendicular to the
    bar) and side `b` along the third direction."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = _perp(d, np.asarray(a_dir, float))
    v = np.cross(d, u)
    offs = [su * a / 2 * u + sv * b / 2 * v for su in (-1, 1) for sv in (-1, 1)]
    return _hull([p + o for p in (p0, p1) for o in offs])


def _ring(center, u, v, ru: float, rv: float, n: int) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return (
        np.asarray(center, float)
        + np.cos(t)[:, None] * ru * np.asarray(u, float)
        + np.sin(t)[:, None] * rv * np.asarray(v, float)
    )


def _frustum(p0, r0: float, p1, r1: float, sections: int = 16) -> trimesh.Trimesh:
    """A truncated cone from a disc of radius r0 at p0 to one of radius r1 at p1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = _perp(d, _X)
    v = np.cross(d, u)
    pts = [_ring(p0, u, v, r0, r0, sections)]
    pts.append(_ring(p1, u, v, r1, r1, sections) if r1 > 0 else p1[None])
    return _hull(np.concatenate(pts))


def _loft_y(sections: Sequence[tuple[float, float, float, float]], n: int = 16):
    """Convex hull of elliptic rings in planes y = const: (y, z_centre, radius_x, radius_z)."""
    pts = [_ring((0.0, y, zc), _X, _Z, rx, rz, n) for y, zc, rx, rz in sections]
    return _hull(np.concatenate(pts))


def _revolve_z(profile_rz, sections: int = 24, z0: float = 0.0) -> trimesh.Trimesh:
    """Surface of revolution about z of a (radius, z) polyline from the axis back to the axis."""
    line = np.asarray(profile_rz, float) + (0.0, z0)
    return trimesh.creation.revolve(line, sections=sections)


def _clip(poly, axis: int, lo: float, hi: float) -> list[tuple[float, float]]:
    """Clip a 2-D polygon [(a, b), ...] to lo <= coordinate[axis] <= hi (Sutherland-Hodgman)."""
    out = [tuple(p) for p in poly]
    for bound, keep in ((lo, lambda c: c >= lo - 1e-12), (hi, lambda c: c <= hi + 1e-12)):
        if not math.isfinite(bound) or not out:
            continue
        src, out = out, []
        for i, cur in enumerate(src):
            prev = src[i - 1]
            if keep(cur[axis]):
                if not keep(prev[axis]):
                    out.append(_cross_at(prev, cur, axis, bound))
                out.append(cur)
            elif keep(prev[axis]):
                out.append(_cross_at(prev, cur, axis, bound))
    return out


def _cross_at(p, q, axis: int, value: float) -> tuple[float, float]:
    t = (value - p[axis]) / (q[axis] - p[axis])
    return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))


def _poly_area(poly) -> float:
    a = np.asarray(poly, float)
    return 0.5 * abs(
        float(np.dot(a[:, 0], np.roll(a[:, 1], -1)) - np.dot(a[:, 1], np.roll(a[:, 0], -1)))
    )


def _prism_x(poly_yz, half_width: float | Callable[[float], float]) -> trimesh.Trimesh:
    """Hull of a (y, z) profile swept across x in [-w(z), w(z)] (w may vary with height)."""
    w = half_width if callable(half_width) else (lambda z, c=float(half_width): c)
    return _hull([(s * w(z), y, z) for y, z in poly_yz for s in (-1.0, 1.0)])


def _panel(corners, normal, t: float) -> trimesh.Trimesh:
    """A thin plate: the polygon `corners` (K, 3) thickened by t along `normal`."""
    c = np.asarray(corners, float)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    return _hull(np.concatenate([c, c + t * n]))


def _arched_body(profile, half_width, arches, arch_top, core_half_width, cap=None):
    """A vehicle body: the (y, z) `profile` swept across x, split along y so that over each
    wheel arch (y_centre, half_length) only the part above `arch_top` remains; a narrower core
    closes the arches from inside, so the wheels show from the side. `cap` = (y_start, z_max)
    cuts the body down to z_max behind y_start (a pickup's bed). Returns the hulls."""
    ys = [p[0] for p in profile]
    cuts = {min(ys), max(ys)}
    for yc, a in arches:
        cuts.update((yc - a, yc + a))
    if cap is not None:
        cuts.add(cap[0])
    cuts = sorted(c for c in cuts if min(ys) <= c <= max(ys))
    out = []

    def add(lo, hi, zlo, w):
        zhi = cap[1] if cap is not None and (lo + hi) / 2 > cap[0] else math.inf
        poly = _clip(_clip(profile, 0, lo, hi), 1, zlo, zhi)
        if len(poly) >= 3 and _poly_area(poly) > 1e-6:
            out.append(_prism_x(poly, w))

    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        if hi - lo < 1e-6:
            continue
        mid = (lo + hi) / 2
        over_wheel = any(abs(mid - yc) < a for yc, a in arches)
        add(lo, hi, arch_top if over_wheel else -math.inf, half_width)
    core_cuts = [min(ys), cap[0], max(ys)] if cap is not None else [min(ys), max(ys)]
    for lo, hi in zip(core_cuts[:-1], core_cuts[1:], strict=True):
        add(lo, hi, -math.inf, core_half_width)
    return out
