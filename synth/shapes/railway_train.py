"""Railway train (PASCAL3D+ "train"): a diesel, high-speed, steam or metro locomotive or
leading car on standard gauge, 12-26 m long, with its bogies, pantograph and the steam
locomotive's boiler, wheels and tender.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The length runs along y (front at -y); the wheels touch the lowest plane.
"""

from __future__ import annotations

import math

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _u
from synth.shapes.palette import (
    _BLACK,
    _BUS_PAINT,
    _DARK_METAL,
    _GLASS,
    _HEADLIGHT,
    _METAL,
    _TAILLIGHT,
)
from synth.shapes.parts import _side_panes
from synth.shapes.primitives import (
    _beam,
    _box,
    _box_lohi,
    _cyl,
    _ellipsoid,
    _frustum,
    _hull,
    _panel,
    _prism_x,
)

_RAILWAY_TRAIN_PAINT = _BUS_PAINT + ((0.92, 0.45, 0.08), (0.20, 0.20, 0.22))

_RAILWAY_TRAIN_SPECS = {
    "diesel": dict(L=(15.0, 22.0), W=(2.9, 3.1), H=(3.9, 4.3), r=(0.48, 0.52), c=(1.05, 1.2)),
    "highspeed": dict(L=(18.0, 26.0), W=(2.9, 3.0), H=(3.6, 4.0), r=(0.43, 0.46), c=(0.95, 1.05)),
    "steam": dict(L=(12.0, 20.0), W=(2.8, 3.0), H=(3.9, 4.4), r=(0.75, 0.9), c=(0.0, 0.0)),
    "metro": dict(L=(15.0, 20.0), W=(2.7, 3.0), H=(3.4, 3.8), r=(0.41, 0.45), c=(0.95, 1.05)),
}

_GAUGE_X = 0.72  # wheel treads at +-0.72 m: standard gauge (1.435 m)


def _rail_wheels(b: _Builder, y: float, r: float) -> None:
    """One axle: two flat wheels on standard gauge, touching z = 0, and the axle."""
    for sx in (-1.0, 1.0):
        b.add("wheel", _cyl((sx * (_GAUGE_X - 0.03), y, r), (sx * (_GAUGE_X + 0.1), y, r), r, 16))
    b.add("bogie", _cyl((-(_GAUGE_X - 0.03), y, r), (_GAUGE_X - 0.03, y, r), 0.08, 8))


def _bogie(b: _Builder, y: float, n_axles: int, r: float, spacing: float) -> None:
    ys = y + spacing * (np.arange(n_axles) - (n_axles - 1) / 2)
    for ya in ys:
        _rail_wheels(b, float(ya), r)
    half = (n_axles - 1) * spacing / 2 + r + 0.15
    for sx in (-1.0, 1.0):  # side frames outside the wheels
        b.add("bogie", _box_lohi((sx * 0.86, y - half, r - 0.15), (sx * 1.0, y + half, r + 0.3)))
    b.add("bogie", _box_lohi((-1.0, y - 0.3, r + 0.1), (1.0, y + 0.3, r + 0.38)))


def _section_pts(y: float, hw: float, zb: float, zt: float, ch: float) -> list:
    """A carriage cross-section at y: sides +-hw from zb up, the roof corners chamfered by ch."""
    return [(sx * w, y, z) for sx in (-1, 1) for w, z in ((hw, zb), (hw, zt - ch), (hw - ch, zt))]


def _railway_train(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Train (one locomotive or leading car): length along y (front at -y), 12-26 m long, on
    standard gauge; the wheels touch the lowest plane."""
    s = {k: _u(rng, *v) for k, v in _RAILWAY_TRAIN_SPECS[variant].items()}
    L, W, H, r, c = s["L"], s["W"], s["H"], s["r"], s["c"]
    y0, y1 = -L / 2, L / 2
    paint = _color(rng, _RAILWAY_TRAIN_PAINT)
    b.part("body", "paint", paint)
    b.part("window", "glass", _GLASS)
    b.part("wheel", "metal", _DARK_METAL)
    b.part("bogie", "metal", (0.12, 0.12, 0.13))
    b.part("headlight", "light", _HEADLIGHT)
    b.part("taillight", "light", _TAILLIGHT)
    b.part("roof", "metal", _METAL)
    if variant == "steam":
        _steam_loco(rng, b, L, W, H, r)
        return
    if variant == "highspeed":
        nose_l = _u(rng, 4.0, 7.0)
        hw_t, z_tb = _u(rng, 0.25, 0.5), c + 0.05
        z_tt = z_tb + _u(rng, 0.45, 0.8)
        p = _u(rng, 0.55, 0.75)
        secs = []
        for t in (0.0, 0.1, 0.3, 0.55, 0.8, 1.0):
            hw = hw_t + (W / 2 - hw_t) * math.sqrt(t)
            secs.append(
                (
                    y0 + t * nose_l,
                    hw,
                    c + 0.05 * (1 - t),
                    z_tt + (H - z_tt) * t**p,
                    0.35 * hw / (W / 2),
                )
            )
        b.add("body", _hull([q for sec in secs for q in _section_pts(*sec)]))
        b.add("body", _hull(_section_pts(*secs[-1]) + _section_pts(y1, *secs[-1][1:])))
        # The windscreen lies on the nose's top face between two of its sections.
        (ya, hwa, _, zta, cha), (yb, hwb, _, ztb, chb) = secs[2], secs[3]
        n = np.array([0.0, -(ztb - zta), yb - ya])
        n /= np.linalg.norm(n)
        corners = [(sx * 0.85 * (hwa - cha), ya, zta) for sx in (-1, 1)]
        corners += [(sx * 0.85 * (hwb - chb), yb, ztb) for sx in (-1, 1)]
        b.add("window", _panel(np.array(corners) + 0.003 * n, n, 0.02))
        _side_panes(b, "window", y0 + nose_l + 0.5, y1 - 1.8, c + 1.0, c + 1.8, W / 2,
                    _u(rng, 0.9, 1.3), _u(rng, 0.3, 0.6))  # fmt: skip
        b.part("door", "paint", _color(rng, ((0.3, 0.3, 0.32), (0.7, 0.7, 0.72))))
        for sx in (-1.0, 1.0):
            b.add(
                "door",
                _box_lohi(
                    (sx * (W / 2 - 0.002), y1 - 1.6, c + 0.05),
                    (sx * (W / 2 + 0.012), y1 - 0.7, c + 2.0),
                ),
            )
            b.add(
                "headlight",
                _box((sx * hw_t * 0.55, y0 - 0.01, z_tb + 0.15), (min(0.2, hw_t * 0.8), 0.04, 0.1)),
            )
        bogies = [(y0 + 0.7 * nose_l + 1.5, 2), (y1 - 2.5, 2)]
        spacing = 2.5
        if _chance(rng, 0.6):  # a lowered pantograph
            _pantograph(b, y1 - 4.0, H)
    elif variant == "metro":
        profile = [
            (y0, c),
            (y1, c),
            (y1, H - 0.2),
            (y1 - 0.25, H),
            (y0 + _u(rng, 0.3, 0.6), H),
            (y0, H - 0.45),
        ]
        b.add("body", _prism_x(profile, W / 2))
        b.add(
            "window",
            _box_lohi(
                (-(W / 2 - 0.15), y0 - 0.01, c + _u(rng, 0.9, 1.1)),
                (W / 2 - 0.15, y0 + 0.003, H - 0.7),
            ),
        )
        b.part("sign", "light", (0.95, 0.62, 0.12))
        b.add("sign", _box_lohi((-0.6, y0 - 0.01, H - 0.65), (0.6, y0 + 0.003, H - 0.5)))
        b.part("door", "paint", _color(rng, ((0.3, 0.3, 0.32), (0.7, 0.7, 0.72), paint)))
        n_doors = int(rng.integers(3, 5))
        dw = 1.3
        centres = [y0 + L * (k + 0.5) / n_doors for k in range(n_doors)]
        for k, yd in enumerate(centres):
            for sx in (-1.0, 1.0):
                b.add(
                    "door",
                    _box_lohi(
                        (sx * (W / 2 - 0.002), yd - dw / 2, c + 0.05),
                        (sx * (W / 2 + 0.012), yd + dw / 2, c + 2.0),
                    ),
                )
            nxt = centres[k + 1] - dw / 2 - 0.3 if k + 1 < n_doors else y1 - 0.6
            _side_panes(
                b,
                "window",
                yd + dw / 2 + 0.3,
                nxt,
                c + 0.95,
                c + 1.85,
                W / 2,
                _u(rng, 1.0, 1.6),
                0.15,
            )
        for sx in (-1.0, 1.0):
            b.add("headlight", _box((sx * (W / 2 - 0.35), y0 - 0.01, c + 0.6), (0.25, 0.04, 0.12)))
        bogies = [(y0 + 0.18 * L, 2), (y1 - 0.18 * L, 2)]
        spacing = 2.2
        if _chance(rng, 0.5):
            _pantograph(b, y0 + 0.3 * L, H)
    else:  # diesel
        if _chance(rng, 0.5):  # cowl unit: full-width body, cab at the front
            profile = [
                (y0, c),
                (y1, c),
                (y1, H - 0.25),
                (y1 - 0.25, H),
                (y0 + 0.5, H),
                (y0, H - 0.6),
            ]
            b.add("body", _prism_x(profile, W / 2))
            y_front, z_ws = y0, (H - 1.35, H - 0.7)
            _side_panes(b, "window", y0 + 0.4, y0 + 1.6, H - 1.3, H - 0.7, W / 2, 1.1, 0.1)
            b.part("grille", "plastic", _BLACK)
            _side_panes(b, "grille", y0 + 3.0, y1 - 2.0, H - 1.2, H - 0.5, W / 2,
                        _u(rng, 1.0, 2.0), _u(rng, 0.3, 0.8))  # fmt: skip
            roof_y = (y0 + 3.0, y1 - 2.0)
        else:  # hood unit: a cab behind a short hood, a long hood behind, an open walkway
            nose_l, cab_l = _u(rng, 1.8, 2.6), _u(rng, 2.2, 2.8)
            yc0, yc1 = y0 + nose_l, y0 + nose_l + cab_l
            cab = [
                (yc0, c),
                (yc1, c),
                (yc1, H - 0.1),
                (yc1 - 0.1, H),
                (yc0 + 0.15, H),
                (yc0, H - 0.2),
            ]
            b.add("body", _prism_x(cab, W / 2 - 0.05))
            hood_w = W / 2 - 0.45
            b.add("body", _box_lohi((-hood_w, y0 + 0.1, c), (hood_w, yc0, H - 1.4)))
            b.add("body", _box_lohi((-hood_w, yc1, c), (hood_w, y1 - 0.2, H - 0.45)))
            b.add("body", _box_lohi((-W / 2, y0, c - 0.05), (W / 2, y1, c + 0.2)))
            b.part("rail", "metal", _color(rng, ((0.9, 0.75, 0.1), _METAL)))
            for sx in (-1.0, 1.0):
                x = sx * (W / 2 - 0.05)
                b.add("rail", _cyl((x, y0 + 0.2, c + 1.0), (x, y1 - 0.2, c + 1.0), 0.02, 6))
                for yp in np.linspace(y0 + 0.2, y1 - 0.2, 6):
                    b.add("rail", _cyl((x, yp, c + 0.2), (x, yp, c + 1.0), 0.015, 6))
            _side_panes(
                b, "window", yc0 + 0.3, yc1 - 0.3, H - 1.2, H - 0.55, W / 2 - 0.05, 0.8, 0.2
            )
            y_front, z_ws = yc0, (H - 1.3, H - 0.55)
            roof_y = (yc1 + 0.5, y1 - 1.0)
        for sx in (-1.0, 1.0):
            b.add(
                "window",
                _box_lohi(
                    (sx * 0.08, y_front - 0.01, z_ws[0]),
                    (sx * (W / 2 - 0.25), y_front + 0.003, z_ws[1]),
                ),
            )
        hl_y = y0 + (0.1 if y_front > y0 else 0.0) - 0.01
        for sx in (-1.0, 1.0):
            b.add("headlight", _box((sx * (W / 2 - 0.4), hl_y, c + 0.5), (0.2, 0.04, 0.15)))
        n_fans = int(rng.integers(2, 5))
        top = H - 0.45 if y_front > y0 else H
        for yf in np.linspace(roof_y[0] + 0.6, roof_y[1] - 0.6, n_fans):
            b.add("roof", _cyl((0, yf, top - 0.02), (0, yf, top + 0.1), _u(rng, 0.35, 0.5), 16))
        n_axles = 3 if _chance(rng, 0.5) else 2
        bogies = [(y0 + 0.22 * L, n_axles), (y1 - 0.22 * L, n_axles)]
        spacing = 2 * r + 0.85
        gap = (bogies[1][0] - bogies[0][0]) - (n_axles - 1) * spacing - 2 * r - 1.0
        if gap > 1.5:  # a fuel tank between the bogies
            mid = (bogies[0][0] + bogies[1][0]) / 2
            b.add(
                "bogie",
                _box_lohi(
                    (-(W / 2 - 0.5), mid - gap / 2, r + 0.1), (W / 2 - 0.5, mid + gap / 2, c)
                ),
            )
    for yb, n_axles in bogies:
        _bogie(b, yb, n_axles, r, spacing)
    for sx in (-1.0, 1.0):
        b.add("taillight", _box((sx * (W / 2 - 0.35), y1 + 0.01, c + 0.5), (0.18, 0.04, 0.12)))
    for ya, yb in ((y0 - 0.35, y0 + 0.05), (y1 - 0.05, y1 + 0.35)):  # couplers
        b.add("bogie", _box_lohi((-0.2, ya, c - 0.12), (0.2, yb, c + 0.15)))


def _pantograph(b: _Builder, y: float, H: float) -> None:
    """A lowered pantograph on the roof at y: base, folded arms and the collector head."""
    b.add("roof", _box_lohi((-0.6, y - 0.8, H - 0.02), (0.6, y + 0.8, H + 0.12)))
    b.add("roof", _beam((0, y + 0.6, H + 0.12), (0, y - 0.7, H + 0.38), 0.06, 0.06))
    b.add("roof", _beam((0, y - 0.7, H + 0.38), (0, y + 0.3, H + 0.44), 0.05, 0.05))
    b.add("roof", _box((0, y + 0.3, H + 0.47), (1.6, 0.08, 0.06)))


def _steam_loco(rng: np.random.Generator, b: _Builder, L: float, W: float, H: float, r_d: float):
    """A steam locomotive: boiler, chimney, dome, cab, driving wheels with coupling rods, a
    pilot and buffers at the front; a tender behind (50%) or side tanks and a bunker."""
    y0, y1 = -L / 2, L / 2
    tender = _chance(rng, 0.5)
    cab_l = _u(rng, 2.0, 2.8)
    back_l = _u(rng, 0.3, 0.4) * L + 0.3 if tender else _u(rng, 1.0, 1.5)
    y_cab = y1 - back_l - cab_l
    z_fp = 2 * r_d + 0.12  # footplate above the driving wheels
    R_b = min(_u(rng, 0.8, 0.95), (H - z_fp - 0.36) / 2)
    z_b = z_fp + 0.06 + R_b - 0.05
    smoke = (0.09, 0.09, 0.1)
    b.part(
        "boiler", "paint", _color(rng, ((0.05, 0.05, 0.06), (0.1, 0.25, 0.12), (0.45, 0.08, 0.06)))
    )
    b.add("boiler", _cyl((0, y0 + 1.3, z_b), (0, y_cab + 0.1, z_b), R_b, 20))
    b.part("smokebox", "metal", smoke)
    b.add("smokebox", _cyl((0, y0 + 0.55, z_b), (0, y0 + 1.4, z_b), R_b + 0.04, 20))
    b.add(
        "smokebox",
        _frustum((0, y0 + 1.0, z_b + R_b - 0.1), _u(rng, 0.2, 0.28), (0, y0 + 1.0, H), 0.26, 12),
    )
    dome_y = _u(rng, 0.4, 0.6) * (y_cab - y0 - 1.3) + y0 + 1.3
    dome_top = min(H - 0.1, z_b + R_b + 0.55)
    b.add("boiler", _cyl((0, dome_y, z_b + R_b - 0.1), (0, dome_y, dome_top - 0.2), 0.3, 12))
    b.add("boiler", _ellipsoid((0, dome_y, dome_top - 0.2), (0.3, 0.3, 0.2)))
    # Footplate, frames, cab with its roof, windows and rear lamp.
    b.add(
        "body",
        _box_lohi((-(W / 2 - 0.15), y0 + 0.3, z_fp), (W / 2 - 0.15, y_cab + cab_l, z_fp + 0.06)),
    )
    b.add("bogie", _box_lohi((-0.6, y0 + 0.35, 0.45), (0.6, y_cab + cab_l, z_fp)))
    b.add("body", _box_lohi((-(W / 2 - 0.1), y_cab, z_fp), (W / 2 - 0.1, y_cab + cab_l, H - 0.15)))
    b.add(
        "roof",
        _box_lohi(
            (-(W / 2 - 0.02), y_cab - 0.15, H - 0.15), (W / 2 - 0.02, y_cab + cab_l + 0.15, H)
        ),
    )
    _side_panes(
        b, "window", y_cab + 0.2, y_cab + cab_l - 0.2, H - 1.1, H - 0.5, W / 2 - 0.1, 0.7, 0.2
    )
    if tender:
        yt0 = y_cab + cab_l + 0.3
        b.add("body", _box_lohi((-(W / 2 - 0.15), yt0, 1.2), (W / 2 - 0.15, y1, H - 0.6)))
        t_axles = int(rng.integers(2, 4))
        for ya in np.linspace(yt0 + 0.8, y1 - 0.8, t_axles):
            _rail_wheels(b, float(ya), 0.5)
        b.add("bogie", _box_lohi((-0.9, yt0 + 0.2, 0.35), (0.9, y1 - 0.2, 1.2)))
    else:
        for sx in (-1.0, 1.0):  # side tanks along the boiler
            b.add(
                "body",
                _box_lohi(
                    (sx * (R_b * 0.7), y0 + 2.2, z_fp), (sx * (W / 2 - 0.1), y_cab, z_b + 0.3)
                ),
            )
        b.add("body", _box_lohi((-(W / 2 - 0.1), y_cab + cab_l, z_fp), (W / 2 - 0.1, y1, H - 0.9)))
        b.add("bogie", _box_lohi((-0.6, y_cab + cab_l, 0.45), (0.6, y1, z_fp)))
    # Wheels: leading pony truck, coupled driving wheels.
    n_lead = int(rng.integers(0, 3))
    r_l = _u(rng, 0.42, 0.5)
    y = y0 + 1.25
    for _ in range(n_lead):
        _rail_wheels(b, y, r_l)
        y += 2 * r_l + 0.25
    y_d = (y - 2 * r_l - 0.25 + r_l + r_d + 0.3) if n_lead else y0 + 1.2 + r_d
    room = (y_cab + cab_l * 0.6) - y_d
    n_drive = int(max(2, min(int(rng.integers(2, 5)), room // (2 * r_d + 0.15) + 1)))
    ys = [y_d + k * (2 * r_d + 0.15) for k in range(n_drive)]
    for ya in ys:
        _rail_wheels(b, ya, r_d)
    for sx in (-1.0, 1.0):
        x = sx * (_GAUGE_X + 0.16)
        b.add("bogie", _beam((x, ys[0], r_d * 0.75), (x, ys[-1], r_d * 0.75), 0.05, 0.12))
        b.add(
            "bogie",
            _cyl(
                (sx * (W / 2 - 0.3), y0 + 0.7, r_d + 0.25),
                (sx * (W / 2 - 0.3), y0 + 1.7, r_d + 0.25),
                0.3,
                12,
            ),
        )
        b.add("bogie", _cyl((sx * 0.85, y0 + 0.25, 1.05), (sx * 0.85, y0 - 0.25, 1.05), 0.16, 10))
    b.add("body", _box_lohi((-(W / 2 - 0.2), y0 + 0.25, 0.8), (W / 2 - 0.2, y0 + 0.45, 1.3)))
    b.add(
        "bogie",
        _hull(
            [
                (sx * 0.95, y, z)
                for sx in (-1, 1)
                for y, z in ((y0 + 0.05, 0.12), (y0 + 0.7, 0.12), (y0 + 0.7, 0.85))
            ]
        ),
    )
    b.add(
        "headlight",
        _cyl((0, y0 + 0.55, z_b + R_b + 0.1), (0, y0 + 0.35, z_b + R_b + 0.1), 0.15, 12),
    )
    b.add("taillight", _box((0.0, y1 + 0.01, 1.5), (0.18, 0.04, 0.12)))
