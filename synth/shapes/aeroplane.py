"""Aeroplane (PASCAL3D+ "aeroplane"): airliner, regional turboprop, light aircraft or
fighter, 7-62 m long, with its lifting surfaces and propellers.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The fuselage runs along y (nose at -y), the wings along x, the fin up.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import _DARK_METAL, _GLASS, _METAL, _RUBBER
from synth.shapes.primitives import (
    _X,
    _Y,
    _Z,
    _beam,
    _box_lohi,
    _cone,
    _cyl,
    _ellipsoid,
    _frustum,
    _hull,
    _loft_y,
)

_PLANE_PAINT = (
    (0.95, 0.95, 0.95),
    (0.88, 0.89, 0.91),
    (0.52, 0.55, 0.58),
    (0.15, 0.25, 0.55),
    (0.70, 0.10, 0.08),
)

_PLANE_SPECS = {
    # length, fuselage radius / length, span / length, wing root chord / length, taper,
    # leading-edge sweep (deg), dihedral (deg), wing height / radius, wing root LE / length
    "airliner": dict(L=(30.0, 62.0), R=(0.045, 0.055), span=(0.9, 1.05), cr=(0.16, 0.2),
                     taper=(0.25, 0.35), sweep=(25.0, 35.0), dih=(4.0, 7.0), zw=(-0.5, -0.4),
                     yw=(0.36, 0.44)),
    "regional": dict(L=(20.0, 28.0), R=(0.048, 0.056), span=(1.0, 1.15), cr=(0.09, 0.11),
                     taper=(0.5, 0.6), sweep=(0.0, 5.0), dih=(0.0, 3.0), zw=(0.8, 0.9),
                     yw=(0.38, 0.44)),
    "light": dict(L=(7.0, 9.0), R=(0.065, 0.075), span=(1.25, 1.4), cr=(0.17, 0.2),
                  taper=(0.7, 1.0), sweep=(0.0, 3.0), dih=(1.5, 5.0), zw=(0.0, 0.0),
                  yw=(0.22, 0.28)),  # zw: a high or a low wing, chosen in _aeroplane
    "fighter": dict(L=(14.0, 20.0), R=(0.04, 0.05), span=(0.55, 0.75), cr=(0.3, 0.42),
                    taper=(0.1, 0.3), sweep=(38.0, 55.0), dih=(-3.0, 0.0), zw=(-0.2, 0.1),
                    yw=(0.42, 0.5)),
}  # fmt: skip


def _surface(le0, c0: float, t0: float, le1, c1: float, t1: float, thick_dir) -> trimesh.Trimesh:
    """A lifting surface (wing, fin, stabiliser) between two sections whose chords run along +y
    from their leading edges le0, le1; a thin lens of thickness t along `thick_dir`."""
    n = np.asarray(thick_dir, float)
    pts = []
    for le, cc, t in ((np.asarray(le0, float), c0, t0), (np.asarray(le1, float), c1, t1)):
        pts += [le, le + cc * _Y + 0.05 * t * n, le + cc * _Y - 0.05 * t * n]
        pts += [le + 0.3 * cc * _Y + 0.5 * t * n, le + 0.3 * cc * _Y - 0.5 * t * n]
    return _hull(pts)


def _propeller(b: _Builder, hub, radius: float, n_blades: int, phase: float) -> None:
    """Spinner and blades turning about y, in front of `hub` (blades in the plane y = hub y)."""
    hub = np.asarray(hub, float)
    b.add("propeller", _cone(hub + (0, 0.05, 0), hub - (0, 0.25 * radius, 0), 0.14 * radius, 12))
    for k in range(n_blades):
        a = phase + 2 * math.pi * k / n_blades
        d = np.array([math.cos(a), 0.0, math.sin(a)])
        tangent = np.array([-math.sin(a), 0.0, math.cos(a)])
        tip = hub - (0, 0.08 * radius, 0) + radius * d
        b.add(
            "propeller",
            _beam(hub - (0, 0.08 * radius, 0), tip, 0.1 * radius, 0.03 * radius, tangent),
        )


def _aeroplane(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Aeroplane: fuselage along y (nose at -y), wings along x, fin up; 7-62 m long. Landing
    gear down or up; the fin is always the highest part."""
    s = {k: _u(rng, *v) for k, v in _PLANE_SPECS[variant].items()}
    L = s["L"]
    R = s["R"] * L
    span, cr = s["span"] * L, s["cr"] * L
    y0, y1 = -L / 2, L / 2
    fighter = variant == "fighter"
    palette = ((0.52, 0.55, 0.58), (0.4, 0.43, 0.45), (0.3, 0.33, 0.3)) if fighter else _PLANE_PAINT
    paint = _color(rng, palette, 0.02)
    b.part("fuselage", "paint", paint)
    b.part("wing", "paint", _pick(rng, (paint, (0.75, 0.76, 0.78))))
    b.part("tail", "paint", _color(rng, palette + ((0.1, 0.2, 0.5), (0.7, 0.1, 0.1))))
    b.part("cockpit", "glass", _GLASS)
    b.part("engine", "metal", _pick(rng, (_METAL, paint)))
    b.part("intake", "metal", _DARK_METAL)
    b.part("propeller", "metal", _DARK_METAL)
    aspect = 1.15 if variant == "light" else 1.0  # light aircraft: a taller cabin
    # Fuselage: one convex loft of rings, nose to upswept tail.
    nose_l = _u(rng, 0.25, 0.3) * L if fighter else _u(rng, 1.5, 2.2) * R
    tail_l = _u(rng, 0.22, 0.3) * L
    up, tr = _u(rng, 0.3, 0.6) * R, _u(rng, 0.1, 0.2)
    secs = []
    for t in (0.0, 0.06, 0.2, 0.45, 0.75, 1.0):
        rad = R * (max(t, 0.03) ** 0.8 if fighter else math.sqrt(max(1 - (1 - t) ** 2, 0.003)))
        secs.append((y0 + t * nose_l, -0.12 * R * (1 - t), rad, rad * aspect))
    for t in (0.0, 0.4, 0.75, 1.0):
        rad = R * (1 - t * (1 - tr))
        secs.append((y1 - tail_l * (1 - t), up * t**1.5, rad, rad * aspect))
    b.add("fuselage", _loft_y(secs, 16))
    if fighter:
        b.add(
            "cockpit",
            _ellipsoid((0, y0 + nose_l + 0.02 * L, 0.75 * R), (0.45 * R, 0.12 * L, 0.5 * R)),
        )
    else:  # windows: an upper arc of the fuselage, raised a little (cabin or cockpit)
        ya, yb = (
            (y0 + 0.3 * L * 0.4, y0 + 0.3 * L * 0.75)
            if variant == "light"
            else (y0 + 0.55 * nose_l, y0 + 0.85 * nose_l)
        )
        arcs = []
        for y in (ya, yb):
            t = min(1.0, (y - y0) / nose_l)
            rad = R * math.sqrt(max(1 - (1 - t) ** 2, 0.003)) * 1.03
            a = np.radians(np.linspace(20, 160, 8))
            zc = -0.12 * R * (1 - t)
            arcs += [(rad * math.cos(q), y, zc + rad * aspect * math.sin(q)) for q in a]
        b.add("cockpit", _hull(arcs))
    # Wings.
    zw, yw = s["zw"] * R * aspect, y0 + s["yw"] * L
    if variant == "light":
        zw = 0.85 * R * aspect if _chance(rng, 0.7) else -0.6 * R * aspect  # high or low wing
    tan_sw, tan_dh = math.tan(math.radians(s["sweep"])), math.tan(math.radians(s["dih"]))
    ct = s["taper"] * cr
    t_rel = 0.05 if fighter else 0.13
    for sx in (-1.0, 1.0):
        tip = (sx * span / 2, yw + tan_sw * span / 2, zw + tan_dh * span / 2)
        b.add("wing", _surface((0, yw, zw), cr, t_rel * cr, tip, ct, t_rel * ct, _Z))

    def wing_at(x):  # leading edge y, height and chord of the wing at span position |x|
        f = abs(x) / (span / 2)
        return yw + tan_sw * abs(x), zw + tan_dh * abs(x), cr + f * (ct - cr)

    # Engines.
    if variant == "airliner":
        xs = (0.34,) if _chance(rng, 0.75) else (0.3, 0.62)
        Re = R * (_u(rng, 0.45, 0.65) if len(xs) == 1 else _u(rng, 0.35, 0.45))
        le = Re * _u(rng, 3.0, 4.0)
        for f in xs:
            for sx in (-1.0, 1.0):
                x = sx * f * span / 2
                wy, wz, wc = wing_at(x)
                yc, zc = wy - 0.25 * le, wz - 1.15 * Re
                b.add("engine", _cyl((x, yc - le / 2, zc), (x, yc + le / 2, zc), Re, 16))
                b.add(
                    "intake",
                    _cyl((x, yc - le / 2 - 0.01, zc), (x, yc - le / 2 + 0.05, zc), 0.85 * Re, 16),
                )
                b.add(
                    "engine",
                    _cone((x, yc + le / 2, zc), (x, yc + le / 2 + 0.8 * Re, zc), 0.6 * Re, 12),
                )
                b.add(
                    "engine",
                    _box_lohi(
                        (x - 0.12 * Re, yc - 0.2 * le, zc + 0.5 * Re),
                        (x + 0.12 * Re, wy + 0.5 * wc, wz),
                    ),
                )
    elif variant == "regional":
        n_bl = int(rng.integers(4, 7))
        for sx in (-1.0, 1.0):
            x = sx * 0.3 * span / 2
            wy, wz, wc = wing_at(x)
            Re, le = 0.45 * R, 0.2 * L
            yc, zc = wy + 0.15 * le, wz - 0.6 * Re
            b.add("engine", _cyl((x, yc - le / 2, zc), (x, yc + le / 2, zc), Re, 16))
            _propeller(b, (x, yc - le / 2, zc), 0.075 * span, n_bl, _u(rng, 0, math.pi))
    elif variant == "light":
        _propeller(
            b,
            (0.0, y0, -0.05 * R),
            _u(rng, 0.85, 1.0),
            int(rng.integers(2, 4)),
            _u(rng, 0, math.pi),
        )
        if zw > 0:  # struts from the lower fuselage to the high wing
            b.part("strut", "metal", _METAL)
            for sx in (-1.0, 1.0):
                x = sx * 0.45 * span / 2
                wy, wz, wc = wing_at(x)
                b.add(
                    "strut",
                    _cyl(
                        (sx * 0.8 * R, yw + 0.3 * cr, -0.6 * R),
                        (x, wy + 0.3 * wc, wz - 0.05),
                        0.03,
                        6,
                    ),
                )
    else:  # fighter: side intakes and a nozzle
        for sx in (-1.0, 1.0):
            b.add(
                "intake",
                _box_lohi(
                    (sx * 0.75 * R, yw - 0.12 * L, -0.45 * R),
                    (sx * 1.25 * R, yw + 0.1 * L, 0.35 * R),
                ),
            )
        b.add(
            "engine",
            _frustum(
                (0, y1 - 0.05 * L, 0.1 * up),
                0.75 * tr * R + 0.2 * R,
                (0, y1 + 0.03 * L, 0.15 * up),
                0.5 * R,
                14,
            ),
        )
    # Landing gear, sized so the lowest part clears the ground.
    if variant == "light" or _chance(rng, 0.6):
        b.part("gear", "metal", _METAL)
        b.part("tyre", "rubber", _RUBBER)
        clearance = 0.25 if variant == "light" else (0.4 * R if fighter else 0.5 * R)
        ground = float(b.bounds()[0][2]) - clearance
        rw = 0.16 if variant == "light" else (0.22 * R if fighter else 0.28 * R)
        y_nose = y0 + (0.9 * nose_l if fighter else nose_l + 0.02 * L)
        legs = [(0.0, y_nose, 0.7)]
        y_main = yw + 0.6 * cr
        x_main = (2.0 if variant == "light" else 1.0) * R
        legs += [(sx * x_main, y_main, 1.0) for sx in (-1.0, 1.0)]
        for x, y, k in legs:
            w = rw * k
            top = (0.35 * x, y, -0.5 * R)  # inside the fuselage
            b.add("gear", _cyl(top, (x, y, ground + w), max(0.03, 0.06 * R), 8))
            pair = (-0.12 * R, 0.12 * R) if variant != "light" else (0.0,)
            for dx in pair:
                xa = x + dx
                b.add(
                    "tyre",
                    _cyl((xa - 0.35 * w, y, ground + w), (xa + 0.35 * w, y, ground + w), w, 14),
                )
    # Tail: fin (sized to be the highest part), then the stabilisers.
    cf = _u(rng, 0.15, 0.2) * L if fighter else _u(rng, 0.12, 0.18) * L
    fin_sweep = math.tan(math.radians(_u(rng, 10, 30) if variant == "light" else _u(rng, 35, 48)))
    z_root = 0.2 * R + 0.5 * up
    y_root = y1 - cf - 0.02 * L
    # Fin tips sit 0.17-0.21 L above the fuselage axis (A320, F-16, Cessna 172 alike), and
    # always above every other part.
    top_needed = float(b.bounds()[1][2]) + 0.02 * L
    fin_top = max(_u(rng, 0.17, 0.21) * L, z_root + 0.5 * R, top_needed)
    h = fin_top - z_root
    ctf = _u(rng, 0.35, 0.6) * cf
    # The swept tip ends at most 2% of the length behind the tail cone.
    tip_le = (0.0, min(y_root + fin_sweep * h, y1 + 0.02 * L - ctf), fin_top)
    fin_x = (-0.6 * R, 0.6 * R) if fighter and _chance(rng, 0.5) else (0.0,)
    for x in fin_x:
        b.add(
            "tail",
            _surface(
                (x, y_root, z_root), cf, 0.1 * cf, (x, tip_le[1], fin_top), ctf, 0.1 * ctf, _X
            ),
        )
    if not (fighter and _chance(rng, 0.5)):  # delta fighters have no stabiliser
        sh = _u(rng, 0.3, 0.4) * span if not fighter else _u(rng, 0.35, 0.45) * span
        chr_ = _u(rng, 0.08, 0.12) * L
        t_tail = variant in ("regional", "airliner") and _chance(rng, 0.3)
        if t_tail:  # on top of the fin: its thickness stays below the fin's tip
            base = (0.0, tip_le[1], fin_top - 0.06 * ctf)
            chr_ = min(chr_, ctf)
        else:
            base = (0.0, y1 - chr_ - 0.01 * L, 0.25 * R + 0.5 * up)
        # Swept back 25-35 deg, the tips' trailing edges at most 2% of the length behind the tail.
        tip_y = base[1] + math.tan(math.radians(_u(rng, 25.0, 35.0))) * sh / 2
        tip_y = min(tip_y, y1 + 0.02 * L - 0.5 * chr_)
        tip_z = base[2] if t_tail else base[2] + 0.03 * sh
        for sx in (-1.0, 1.0):
            tip = (sx * sh / 2, tip_y, tip_z)
            b.add("tail", _surface(base, chr_, 0.1 * chr_, tip, 0.5 * chr_, 0.05 * chr_, _Z))
