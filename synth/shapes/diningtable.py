"""Dining table (PASCAL3D+ "diningtable"): rectangular, square, round, oval or trestle.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The long side runs along x; the top is at 0.71-0.78 m.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import _METAL, _WOOD
from synth.shapes.parts import _leg
from synth.shapes.primitives import _beam, _box_lohi, _cyl, _frustum


def _diningtable(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Dining table: the long side along x (x extent >= y extent), top at 0.71-0.78 m."""
    top_z, tt = _u(rng, 0.71, 0.78), _u(rng, 0.025, 0.05)
    wood = _color(rng, _WOOD)
    glass_top = variant in ("rectangular", "round") and _chance(rng, 0.15)
    b.part("top", "glass" if glass_top else "wood", (0.55, 0.65, 0.62) if glass_top else wood)
    leg_mat = "metal" if glass_top or _chance(rng, 0.25) else "wood"
    b.part("leg", leg_mat, _METAL if leg_mat == "metal" else wood)
    b.part("frame", leg_mat, _METAL if leg_mat == "metal" else wood)
    z_under = top_z - tt
    if variant in ("rectangular", "square", "oval"):
        if variant == "square":
            L = Wd = _u(rng, 0.8, 1.0)
        elif variant == "oval":
            L, Wd = _u(rng, 1.5, 2.2), _u(rng, 0.9, 1.1)
        else:
            L, Wd = _u(rng, 1.2, 2.4), _u(rng, 0.75, 1.0)
        if variant == "oval":
            cyl = trimesh.creation.cylinder(radius=1.0, height=tt, sections=40)
            v = cyl.vertices * (L / 2, Wd / 2, 1.0) + (0.0, 0.0, top_z - tt / 2)
            b.add("top", trimesh.Trimesh(v, cyl.faces, process=False))
            lx, ly = 0.3 * L, 0.28 * Wd
        else:
            b.add("top", _box_lohi((-L / 2, -Wd / 2, z_under), (L / 2, Wd / 2, top_z)))
            inset = _u(rng, 0.04, 0.12)
            lx, ly = L / 2 - inset, Wd / 2 - inset
        lt = _u(rng, 0.04, 0.08)
        style = _pick(rng, ("square", "round", "tapered"))
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                b.add("leg", _leg((sx * lx, sy * ly, 0.0), (sx * lx, sy * ly, z_under), lt, style))
        if _chance(rng, 0.7):  # apron under the top, between the legs
            ah = _u(rng, 0.06, 0.1)
            for sy in (-1.0, 1.0):
                b.add(
                    "frame",
                    _box_lohi((-lx, sy * ly - 0.01, z_under - ah), (lx, sy * ly + 0.01, z_under)),
                )
            for sx in (-1.0, 1.0):
                b.add(
                    "frame",
                    _box_lohi((sx * lx - 0.01, -ly, z_under - ah), (sx * lx + 0.01, ly, z_under)),
                )
    elif variant == "round":
        Dm = _u(rng, 0.9, 1.3)
        b.add("top", _cyl((0, 0, z_under), (0, 0, top_z), Dm / 2, 36))
        if _chance(rng, 0.6):  # pedestal and foot
            rc = _u(rng, 0.05, 0.1)
            b.add("leg", _frustum((0, 0, 0.03), rc * _u(rng, 0.8, 1.4), (0, 0, z_under), rc, 16))
            if _chance(rng, 0.5):
                b.add("leg", _cyl((0, 0, 0.0), (0, 0, 0.035), _u(rng, 0.25, 0.35), 24))
            else:
                for k in range(4):
                    a = math.pi / 4 + k * math.pi / 2
                    tip = (0.33 * Dm * math.cos(a), 0.33 * Dm * math.sin(a), 0.0)
                    b.add(
                        "leg",
                        _beam(
                            (0, 0, 0.04),
                            (tip[0], tip[1], 0.02),
                            0.06,
                            0.04,
                            (-math.sin(a), math.cos(a), 0),
                        ),
                    )
        else:  # splayed legs
            n = int(rng.integers(3, 5))
            for k in range(n):
                a = 2 * math.pi * k / n + math.pi / 4
                top = (0.28 * Dm * math.cos(a), 0.28 * Dm * math.sin(a), z_under)
                foot = (0.38 * Dm * math.cos(a), 0.38 * Dm * math.sin(a), 0.0)
                b.add("leg", _cyl(foot, top, 0.022, 10))
    else:  # trestle: two end supports joined by a stretcher
        L, Wd = _u(rng, 1.6, 2.4), _u(rng, 0.8, 1.0)
        b.add("top", _box_lohi((-L / 2, -Wd / 2, z_under), (L / 2, Wd / 2, top_z)))
        xe = L / 2 - _u(rng, 0.2, 0.35)
        for sx in (-1.0, 1.0):
            x = sx * xe
            th = _u(rng, 0.05, 0.08)
            b.add(
                "leg",
                _box_lohi((x - th / 2, -0.3 * Wd, 0.06), (x + th / 2, 0.3 * Wd, z_under - 0.04)),
            )
            b.add("leg", _box_lohi((x - 0.04, -0.4 * Wd, 0.0), (x + 0.04, 0.4 * Wd, 0.06)))
            b.add(
                "frame",
                _box_lohi((x - 0.04, -0.42 * Wd, z_under - 0.05), (x + 0.04, 0.42 * Wd, z_under)),
            )
        zs = _u(rng, 0.2, 0.35)
        b.add("frame", _box_lohi((-xe, -0.03, zs), (xe, 0.03, zs + 0.1)))
