"""Boat (PASCAL3D+ "boat"): motorboat, sailboat, rowboat or ship, 2.6-30 m long.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The length runs along y (bow at -y); the keel is the lowest part.
"""

from __future__ import annotations

import math

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import _GLASS, _METAL, _PLASTIC, _WOOD
from synth.shapes.parts import _side_panes
from synth.shapes.primitives import _box, _box_lohi, _capsule, _cyl, _frustum, _hull, _panel

_HULL_PAINT = ((0.95, 0.95, 0.95), (0.10, 0.15, 0.35), (0.65, 0.10, 0.08), (0.15, 0.35, 0.25))

_BOAT_SPECS = {
    # length, beam / length, depth (keel to deck) / length, transom width share, widest point
    "motorboat": dict(L=(5.0, 10.0), B=(0.33, 0.4), D=(0.14, 0.18), tb=(0.8, 0.95), sm=(0.4, 0.5)),
    "sailboat": dict(L=(6.0, 12.0), B=(0.3, 0.36), D=(0.12, 0.15), tb=(0.7, 0.9), sm=(0.45, 0.55)),
    "rowboat": dict(L=(2.6, 4.5), B=(0.38, 0.45), D=(0.14, 0.18), tb=(0.55, 0.7), sm=(0.4, 0.5)),
    "ship": dict(L=(15.0, 30.0), B=(0.25, 0.32), D=(0.12, 0.15), tb=(0.75, 0.9), sm=(0.35, 0.45)),
}


def _boat(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Boat: bow at -y (narrow), stern (a wide transom) at +y, 2.6-30 m long; the keel is the
    lowest part; deck at the top of the hull, superstructure and masts above."""
    s = {k: _u(rng, *v) for k, v in _BOAT_SPECS[variant].items()}
    L = s["L"]
    B, D, tb, sm = s["B"] * L, s["D"] * L, s["tb"], s["sm"]
    if variant == "rowboat":
        D = max(D, 0.5)
    y0, y1 = -L / 2, L / 2
    hull_paint = _color(rng, _HULL_PAINT + ((0.5, 0.33, 0.18),))
    b.part("hull", "paint", hull_paint)
    if variant in ("rowboat", "sailboat"):
        b.part("deck", "wood", _color(rng, _WOOD))
    else:
        b.part("deck", "paint", (0.85, 0.85, 0.82))

    def half_beam(t):  # t = 0 at the bow, 1 at the stern; concave, so the hull stays fair
        return B / 2 * (math.sqrt(t / sm) if t < sm else 1 - (1 - tb) * (t - sm) / (1 - sm))

    ts = np.linspace(0.0, 1.0, 13)
    rake, chine = _u(rng, 0.12, 0.22), _u(rng, 0.25, 0.4) * D
    deck_z = D * 0.6 if variant == "rowboat" else D
    sheer = _u(rng, 0.05, 0.15) * D  # the deck line rises toward the bow

    def outline(z_top):
        pts = []
        for t in ts:
            y = y0 + t * L
            w = half_beam(t)
            zt = z_top + sheer * (1 - t) ** 2
            pts += [(w, y, zt), (-w, y, zt)]
            if t >= rake:
                pts += [(0.8 * w, y, chine), (-0.8 * w, y, chine), (0.0, y, 0.0)]
        return pts

    b.add("hull", _hull(outline(deck_z)))
    # A deck plank set into the top (the hull shows as a rim around it).
    deck = [(0.93 * x, y, z + 0.01) for x, y, z in outline(deck_z) if z > chine + 1e-9]
    b.add("deck", _hull(deck + [(x, y, z - 0.03) for x, y, z in deck]))
    if variant == "rowboat":  # open: gunwales round a low floor, thwarts across
        top = []
        for t0, t1 in zip(ts[:-1], ts[1:], strict=True):
            for sx in (-1.0, 1.0):
                pa, pb = [(sx * half_beam(t), y0 + t * L) for t in (t0, t1)]
                za, zb = (deck_z + sheer * (1 - t) ** 2 for t in (t0, t1))
                pts = [(x, y, z) for (x, y), zl in ((pa, za), (pb, zb)) for z in (zl, zl + 0.4 * D)]
                inner = [(x - sx * 0.03, y, z) for x, y, z in pts]
                if abs(pa[0]) + abs(pb[0]) > 0.06:
                    top.append(_hull(pts + inner))
        b.add("hull", top)
        b.add(
            "hull",
            _box_lohi((-half_beam(1.0), y1 - 0.04, deck_z), (half_beam(1.0), y1, deck_z + 0.4 * D)),
        )
        for t in np.linspace(0.35, 0.8, int(rng.integers(2, 4))):
            w = half_beam(t) - 0.03
            b.add(
                "deck",
                _box_lohi(
                    (-w, y0 + t * L - 0.12, deck_z + 0.25 * D),
                    (w, y0 + t * L + 0.12, deck_z + 0.3 * D),
                ),
            )
        if _chance(rng, 0.5):  # oars lying inside
            b.part("oar", "wood", _color(rng, _WOOD))
            for sx in (-0.3, 0.3):
                b.add(
                    "oar",
                    _cyl(
                        (sx * B / 2, y0 + 0.25 * L, deck_z + 0.05),
                        (sx * B / 2, y0 + 0.85 * L, deck_z + 0.05),
                        0.02,
                        6,
                    ),
                )
        return
    b.part("cabin", "paint", _pick(rng, ((0.93, 0.93, 0.92), (0.8, 0.8, 0.78), hull_paint)))
    b.part("window", "glass", _GLASS)
    if variant == "motorboat":
        ya, yb = y0 + _u(rng, 0.35, 0.45) * L, y0 + _u(rng, 0.65, 0.75) * L
        w = 0.8 * half_beam((ya - y0) / L)
        hc = _u(rng, 0.5, 1.1)
        cabin = [
            (sx * w, y, z)
            for sx in (-1, 1)
            for y, z in (
                (ya, deck_z),
                (yb, deck_z),
                (yb, deck_z + hc),
                (ya + 0.5 * hc, deck_z + hc),
            )
        ]
        b.add("cabin", _hull(cabin))
        d = np.array([0.0, 0.5 * hc, hc])
        n = np.array([0.0, -d[2], d[1]]) / np.linalg.norm(d)
        corners = [
            (sx * 0.85 * w, ya + t * d[1], deck_z + t * d[2])
            for t in (0.25, 0.92)
            for sx in (-1, 1)
        ]
        b.add("window", _panel(np.array(corners) + 0.003 * n, n, 0.015))
        b.part("engine", "plastic", _color(rng, _PLASTIC))
        eh = _u(rng, 0.5, 0.8)
        b.add("engine", _box((0.0, y1 + 0.15, deck_z + eh / 2 - 0.1), (0.3, 0.35, eh)))
        b.add("engine", _box((0.0, y1 + 0.12, (chine + deck_z) / 2), (0.1, 0.12, deck_z - chine)))
    elif variant == "sailboat":
        ya, yb = y0 + _u(rng, 0.3, 0.38) * L, y0 + _u(rng, 0.6, 0.7) * L
        w = 0.65 * half_beam(0.5)
        hc = _u(rng, 0.35, 0.6)
        cabin = [
            (sx * w, y, z)
            for sx in (-1, 1)
            for y, z in ((ya, deck_z), (yb, deck_z), (yb, deck_z + hc), (ya + 0.4, deck_z + hc))
        ]
        b.add("cabin", _hull(cabin))
        _side_panes(
            b, "window", ya + 0.5, yb - 0.3, deck_z + 0.4 * hc, deck_z + 0.8 * hc, w, 0.35, 0.25
        )
        b.part("mast", "metal", _METAL)
        ym = y0 + _u(rng, 0.32, 0.4) * L
        mast_h = _u(rng, 1.2, 1.5) * L
        b.add("mast", _cyl((0, ym, deck_z), (0, ym, deck_z + mast_h), 0.012 * L, 10))
        zb_ = deck_z + hc + _u(rng, 0.6, 1.0)
        y_boom = y0 + _u(rng, 0.82, 0.9) * L
        b.add("mast", _cyl((0, ym, zb_), (0, y_boom, zb_), 0.008 * L, 8))
        b.add(
            "hull",
            _hull(
                [
                    (sx * 0.02 * L, y, z)
                    for sx in (-1, 1)
                    for y, z in (
                        (ym - 0.1 * L, 0.0),
                        (ym + 0.1 * L, 0.0),
                        (ym, -_u(rng, 0.1, 0.18) * L),
                        (ym + 0.15 * L, -_u(rng, 0.1, 0.15) * L),
                    )
                ]
            ),
        )
        if _chance(rng, 0.6):  # sails set
            b.part("sail", "fabric", _color(rng, ((0.95, 0.95, 0.92), (0.9, 0.88, 0.8)), 0.02))
            t = 0.01
            main = [
                (0.0, ym + 0.05, zb_ + 0.05),
                (0.0, ym + 0.05, deck_z + 0.95 * mast_h),
                (0.0, y_boom, zb_ + 0.05),
            ]
            b.add("sail", _hull([(x + sx * t, y, z) for x, y, z in main for sx in (-1, 1)]))
            jib = [
                (0.0, y0 + 0.02 * L, deck_z + 0.05),
                (0.0, ym - 0.05, deck_z + 0.85 * mast_h),
                (0.0, ym - 0.05, deck_z + 0.3),
            ]
            b.add("sail", _hull([(x + sx * t, y, z) for x, y, z in jib for sx in (-1, 1)]))
    else:  # ship: stacked deckhouses, bridge windows, funnel, mast
        n_tiers = int(rng.integers(1, 4))
        ya, yb = y0 + _u(rng, 0.35, 0.5) * L, y0 + _u(rng, 0.75, 0.85) * L
        w = 0.85 * half_beam(0.6)
        z = deck_z
        for k in range(n_tiers):
            th = _u(rng, 2.2, 2.8)
            b.add("cabin", _box_lohi((-w, ya, z), (w, yb, z + th)))
            if k == n_tiers - 1:  # bridge windows face forward, and along the sides
                b.add(
                    "window",
                    _box_lohi((-0.9 * w, ya - 0.01, z + 0.9), (0.9 * w, ya + 0.003, z + 1.9)),
                )
            _side_panes(b, "window", ya + 0.5, yb - 0.5, z + 1.0, z + 1.7, w, 1.0, 0.8)
            z += th
            ya += _u(rng, 0.5, 1.5)
            yb -= _u(rng, 0.8, 2.0)
            w *= _u(rng, 0.75, 0.95)
        b.part(
            "funnel", "paint", _color(rng, ((0.75, 0.1, 0.08), (0.1, 0.1, 0.1), (0.9, 0.7, 0.1)))
        )
        yfun = (ya + yb) / 2 + _u(rng, 0.5, 2.0)
        b.add(
            "funnel",
            _frustum(
                (0, yfun, z - 0.1),
                0.6 * w * 0.5,
                (0, yfun + 0.5, z + _u(rng, 2.0, 3.5)),
                0.45 * w * 0.5,
                14,
            ),
        )
        b.part("mast", "metal", _METAL)
        ym = ya + 0.3
        b.add("mast", _cyl((0, ym, z - 0.1), (0, ym, z + _u(rng, 3.0, 6.0)), 0.08, 8))
        b.add("mast", _box((0, ym, z + 2.5), (1.6, 0.15, 0.15)))
        if _chance(rng, 0.6):
            b.part("lifeboat", "plastic", (0.95, 0.45, 0.05))
            for sx in (-1.0, 1.0):
                b.add(
                    "lifeboat",
                    _capsule(
                        (sx * (w + 0.6), yb - 3.0, deck_z + 3.2),
                        (sx * (w + 0.6), yb - 0.8, deck_z + 3.2),
                        0.6,
                    ),
                )
