"""Motorbike (PASCAL3D+ "motorbike"): sport bike, cruiser, dirt bike or scooter.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The length runs along y (front wheel at -y); the tyres touch the lowest plane.
"""

from __future__ import annotations

import math

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import (
    _BLACK,
    _CAR_PAINT,
    _DARK_METAL,
    _GLASS,
    _HEADLIGHT,
    _LEATHER,
    _METAL,
    _RUBBER,
    _TAILLIGHT,
)
from synth.shapes.primitives import _beam, _box, _box_lohi, _cyl, _ellipsoid, _hull, _sym

_MOTO_SPECS = {
    # front / rear wheel radius, tyre widths, wheelbase, rake (deg from vertical), bar height,
    # bar width, seat height
    "sport": dict(rf=(0.30, 0.32), rr=(0.31, 0.33), twf=(0.12, 0.13), twr=(0.18, 0.2),
                  wb=(1.36, 1.45), rake=(23.0, 25.0), bar=(0.82, 0.92), bw=(0.65, 0.72),
                  seat=(0.80, 0.85)),
    "cruiser": dict(rf=(0.33, 0.35), rr=(0.32, 0.34), twf=(0.12, 0.14), twr=(0.15, 0.2),
                    wb=(1.60, 1.75), rake=(30.0, 34.0), bar=(1.0, 1.15), bw=(0.85, 0.95),
                    seat=(0.65, 0.72)),
    "dirt": dict(rf=(0.35, 0.37), rr=(0.33, 0.35), twf=(0.08, 0.09), twr=(0.11, 0.12),
                 wb=(1.45, 1.50), rake=(26.0, 28.0), bar=(1.1, 1.2), bw=(0.80, 0.85),
                 seat=(0.90, 0.96)),
    "scooter": dict(rf=(0.21, 0.25), rr=(0.21, 0.25), twf=(0.10, 0.12), twr=(0.11, 0.13),
                    wb=(1.25, 1.35), rake=(25.0, 28.0), bar=(0.95, 1.05), bw=(0.68, 0.75),
                    seat=(0.76, 0.82)),
}  # fmt: skip


def _motorbike(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Motorbike: length along y (front wheel at -y), 1.6-2.4 m long; the tyres touch the
    lowest plane; the exhaust is on the rider's right (-x)."""
    s = {k: _u(rng, *v) for k, v in _MOTO_SPECS[variant].items()}
    rf, rr, wb = s["rf"], s["rr"], s["wb"]
    yf, yr = -wb / 2, wb / 2
    paint = _color(rng, _CAR_PAINT)
    b.part("body", "paint", paint)
    b.part("tyre", "rubber", _RUBBER)
    b.part("hub", "metal", _pick(rng, (_METAL, _DARK_METAL)))
    b.part("frame", "metal", _pick(rng, (_DARK_METAL, _METAL, paint)))
    b.part("engine", "metal", _pick(rng, (_METAL, _DARK_METAL)))
    b.part("seat", "leather", _color(rng, _LEATHER[1:2] + _LEATHER))
    b.part("handlebar", "metal", _METAL)
    b.part("headlight", "light", _HEADLIGHT)
    b.part("taillight", "light", _TAILLIGHT)
    b.part("exhaust", "metal", _pick(rng, (_METAL, (0.2, 0.2, 0.2))))
    for y, r, tw in ((yf, rf, s["twf"]), (yr, rr, s["twr"])):
        b.add("tyre", _cyl((-tw / 2, y, r), (tw / 2, y, r), r, 20))
        b.add("hub", _cyl((-tw / 2 - 0.005, y, r), (tw / 2 + 0.005, y, r), 0.6 * r, 14))
    rake = math.radians(s["rake"])
    steer = np.array([0.0, math.sin(rake), math.cos(rake)])  # up the fork, leaning back
    axle_f = np.array([0.0, yf, rf])
    fork_top = axle_f + (s["bar"] - 0.08 - rf) / math.cos(rake) * steer
    for sx in (-1.0, 1.0):
        b.add("frame", _cyl(axle_f + (sx * 0.09, 0, 0), fork_top + (sx * 0.09, 0, 0), 0.025, 10))
    head = fork_top - 0.12 * steer
    seat_z = s["seat"]
    z_eng = 0.22 if variant != "dirt" else 0.32
    eng_h = _u(rng, 0.3, 0.42)
    y_eng = _u(rng, -0.1, 0.02) * wb
    eng_l = _u(rng, 0.4, 0.52) * (0.8 if variant == "scooter" else 1.0)
    if variant == "scooter":  # the engine swings with the rear wheel, under the body
        y_eng = yr - 0.35
    b.add("engine", _box((0.0, y_eng, z_eng + eng_h / 2), (_u(rng, 0.3, 0.42), eng_l, eng_h)))
    if variant == "cruiser":  # V-twin cylinders
        for a in (-0.45, 0.45):
            base = np.array([0.0, y_eng, z_eng + eng_h])
            top = base + 0.28 * np.array([0.0, math.sin(a), math.cos(a)])
            b.add("engine", _cyl(base, top, 0.075, 12))
    pivot = np.array([0.0, y_eng + eng_l / 2 + 0.05, z_eng + 0.5 * eng_h])
    for sx in (-1.0, 1.0):  # swingarm
        b.add("frame", _beam(pivot + (sx * 0.1, 0, 0), (sx * 0.1, yr, rr), 0.04, 0.06))
    if variant == "scooter":
        floor_z = _u(rng, 0.22, 0.28)
        b.add("body", _box_lohi((-0.17, yf + 0.4, floor_z), (0.17, yr - 0.45, floor_z + 0.05)))
        hy, hz = head[1], head[2]
        shield = [(0.2, yf + 0.35, floor_z), (0.22, yf + 0.45, floor_z)]
        shield += [(0.2, hy - 0.08, hz - 0.05), (0.2, hy + 0.05, hz - 0.05)]
        b.add("body", _hull(_sym(shield)))
        rear = [(0.17, yr - 0.5, floor_z), (0.17, yr - 0.5, seat_z - 0.1)]
        rear += [(0.2, yr + 0.1, seat_z - 0.1), (0.15, yr + 0.3, seat_z - 0.2)]
        rear += [(0.15, yr - 0.05, 1.5 * rr)]
        b.add("body", _hull(_sym(rear)))
        seat_y = (yr - 0.5, yr + 0.2)
        b.add("frame", _beam(head, (0.0, yf + 0.5, floor_z), 0.05, 0.05))
    else:
        tank_c = np.array([0.0, head[1] + _u(rng, 0.22, 0.3), seat_z + _u(rng, -0.02, 0.04)])
        tank_r = (_u(rng, 0.14, 0.19), _u(rng, 0.2, 0.28), _u(rng, 0.09, 0.13))
        b.add("body", _ellipsoid(tank_c, tank_r))
        # Side covers fill the frame between the engine and the tank and seat.
        z_top = z_eng + eng_h
        covers = [(0.11, tank_c[1] - 0.1, z_top - 0.02), (0.11, pivot[1], z_top - 0.02)]
        covers += [(0.1, tank_c[1], tank_c[2] - 0.5 * tank_r[2])]
        covers += [(0.1, pivot[1] + 0.1, seat_z - 0.06)]
        b.add("frame", _hull(_sym(covers)))
        b.add("frame", _beam(head, pivot + (0, 0, 0.12), 0.06, 0.06))
        b.add("frame", _beam(head, (0.0, y_eng - eng_l / 2, z_eng + 0.3 * eng_h), 0.05, 0.05))
        seat_y = (
            tank_c[1] + tank_r[1] * 0.8,
            yr + (_u(rng, -0.05, 0.1) if variant != "cruiser" else -0.15),
        )
        b.add("frame", _beam(pivot + (0, 0, 0.1), (0.0, seat_y[1], seat_z - 0.08), 0.05, 0.05))
    seat = [(0.13, seat_y[0], seat_z - 0.08), (0.16, seat_y[0] + 0.1, seat_z)]
    seat += [(0.15, seat_y[1] - 0.05, seat_z), (0.12, seat_y[1], seat_z - 0.07)]
    b.add("seat", _hull(_sym(seat)))
    b.add("taillight", _box((0.0, seat_y[1] + 0.03, seat_z - 0.1), (0.12, 0.04, 0.05)))
    # Handlebar across the fork top, grips at the ends.
    bw = s["bw"] / 2
    bar = fork_top + (
        0.0,
        0.06 if variant == "cruiser" else 0.02,
        0.06 if variant == "cruiser" else 0.02,
    )
    b.add("handlebar", _cyl((-bw + 0.1, bar[1], bar[2]), (bw - 0.1, bar[1], bar[2]), 0.012, 8))
    b.part("grip", "rubber", _BLACK)
    for sx in (-1.0, 1.0):
        b.add("grip", _cyl((sx * (bw - 0.11), bar[1], bar[2]), (sx * bw, bar[1], bar[2]), 0.018, 8))
    if variant == "sport":  # a full fairing with the headlights in its nose and a windscreen
        nose = np.array([0.0, head[1] - 0.32, head[2] - 0.12])
        hy, hz, ny, nz = head[1], head[2], nose[1], nose[2]
        fairing = [(0.24, hy - 0.02, hz - 0.02), (0.22, y_eng + 0.15, z_eng + 0.08)]
        fairing += [(0.2, y_eng - 0.28, z_eng + 0.1), (0.14, ny + 0.05, nz - 0.05)]
        b.add("body", _hull([tuple(nose), tuple(nose + (0, 0.02, -0.15))] + _sym(fairing)))
        for sx in (-1.0, 1.0):
            b.add("headlight", _box((sx * 0.07, nose[1] + 0.04, nose[2] - 0.06), (0.1, 0.04, 0.05)))
        b.part("windscreen", "glass", _GLASS)
        screen = [(0.14, ny + 0.04, nz + 0.02), (0.11, hy + 0.02, hz + 0.14)]
        screen += [(0.11, hy + 0.04, hz + 0.12), (0.14, ny + 0.07, nz)]
        b.add("windscreen", _hull(_sym(screen)))
    else:
        hl_c = fork_top + np.array([0.0, -0.1, -0.1])
        b.add("headlight", _cyl(hl_c + (0, 0.05, 0), hl_c - (0, 0.04, 0), _u(rng, 0.07, 0.1), 14))
    if variant in ("cruiser", "dirt"):  # fenders
        top_f = 0.25 if variant == "dirt" else 0.04
        axle_r = np.array([0.0, yr, rr])
        for axle, rad, span in (
            (axle_f, rf + top_f + 0.03, (40, 140)),
            (axle_r, rr + 0.03, (20, 150)),
        ):
            angles = np.radians(np.linspace(span[0], span[1], 5))
            arc = [axle + rad * np.array([0.0, math.cos(a), math.sin(a)]) for a in angles]
            for p, q in zip(arc[:-1], arc[1:], strict=True):
                b.add("body", _beam(p, q, 0.16, 0.01))
    ex_lo = np.array([-0.16, y_eng + 0.1, z_eng + 0.05])
    ex_hi = np.array(
        [-0.19, yr + 0.12, seat_z - 0.25 if variant in ("dirt", "sport") else z_eng + 0.2]
    )
    b.add("exhaust", _cyl(ex_lo, ex_hi, _u(rng, 0.04, 0.055), 12))
    if _chance(rng, 0.6) and variant != "dirt":  # mirrors
        for sx in (-1.0, 1.0):
            m = np.array([sx * (bw - 0.12), bar[1] + 0.02, bar[2] + 0.22])
            b.add("handlebar", _cyl((sx * (bw - 0.16), bar[1], bar[2]), m, 0.006, 6))
            b.add("handlebar", _box(m, (0.1, 0.02, 0.06)))
