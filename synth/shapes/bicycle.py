"""Bicycle (PASCAL3D+ "bicycle"): road, mountain, city or BMX bike with spoked wheels.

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
    _LEATHER,
    _METAL,
    _PLASTIC,
    _RUBBER,
)
from synth.shapes.primitives import _beam, _box, _box_lohi, _cyl, _hull, _torus_x

_BIKE_SPECS = {
    # wheel radius (with tyre), tyre section radius, wheelbase, chainstay, head angle (deg),
    # seat angle, seat-tube length, saddle height, handlebar width, handlebar rise
    "road": dict(r=(0.335, 0.345), tr=(0.011, 0.014), wb=(0.97, 1.02), cs=(0.40, 0.42),
                 ha=(72.0, 74.0), sa=(72.5, 74.0), st=(0.50, 0.58), sh=(0.92, 1.02),
                 bw=(0.40, 0.44), rise=(0.0, 0.04)),
    "mountain": dict(r=(0.33, 0.37), tr=(0.024, 0.030), wb=(1.10, 1.20), cs=(0.42, 0.45),
                     ha=(66.0, 69.0), sa=(73.0, 75.0), st=(0.40, 0.48), sh=(0.88, 0.98),
                     bw=(0.70, 0.78), rise=(0.03, 0.08)),
    "city": dict(r=(0.33, 0.35), tr=(0.016, 0.020), wb=(1.05, 1.15), cs=(0.44, 0.47),
                 ha=(68.0, 71.0), sa=(69.0, 72.0), st=(0.45, 0.55), sh=(0.88, 0.98),
                 bw=(0.55, 0.62), rise=(0.12, 0.2)),
    "bmx": dict(r=(0.25, 0.26), tr=(0.022, 0.027), wb=(0.95, 1.0), cs=(0.34, 0.37),
                ha=(74.0, 75.5), sa=(70.0, 72.0), st=(0.22, 0.26), sh=(0.70, 0.78),
                bw=(0.68, 0.74), rise=(0.15, 0.22)),
}  # fmt: skip


def _spoked_wheel(b: _Builder, y: float, r: float, tr: float, n_spokes: int) -> None:
    """A bicycle wheel in the yz plane at y touching z = 0: tyre torus, rim, hub, spokes."""
    b.add("tyre", _torus_x((0.0, y, r), r - tr, tr, 24, 6))
    b.add("wheel", _torus_x((0.0, y, r), r - 2 * tr - 0.008, 0.009, 24, 4))
    b.add("wheel", _cyl((-0.05, y, r), (0.05, y, r), 0.02, 8))
    for k in range(n_spokes):
        a = 2 * math.pi * k / n_spokes
        tip = (0.0, y + (r - 2 * tr - 0.01) * math.cos(a), r + (r - 2 * tr - 0.01) * math.sin(a))
        side = 0.035 if k % 2 else -0.035
        b.add("wheel", _cyl((side, y, r), tip, 0.0022, 3))


def _bicycle(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Bicycle: length along y (front wheel at -y), 1.4-2.0 m long; the tyres touch the
    lowest plane; the drivetrain is on the rider's right (-x)."""
    s = {k: _u(rng, *v) for k, v in _BIKE_SPECS[variant].items()}
    r, tr, wb = s["r"], s["tr"], s["wb"]
    yf, yr = -wb / 2, wb / 2
    frame = b.part("frame", "paint", _color(rng, _CAR_PAINT))
    b.part("tyre", "rubber", _RUBBER)
    b.part("wheel", "metal", _METAL)
    b.part("handlebar", "metal", _pick(rng, (_METAL, _BLACK)))
    b.part("saddle", "leather", _color(rng, _LEATHER))
    b.part("crank", "metal", _DARK_METAL)
    tube = 0.016 if variant != "mountain" else 0.02
    bb = np.array([0.0, yr - s["cs"], r - _u(rng, 0.05, 0.08)])
    sa, ha = math.radians(s["sa"]), math.radians(s["ha"])
    st_dir = np.array([0.0, math.cos(sa), math.sin(sa)])  # up the seat tube, leaning back (+y)
    st_top = bb + s["st"] * st_dir
    axle_f, axle_r = np.array([0.0, yf, r]), np.array([0.0, yr, r])
    steer = np.array([0.0, math.cos(ha), math.sin(ha)])  # up the steering axis, leaning back
    fork_l = r + _u(rng, 0.05, 0.1)
    ht_bot = axle_f + fork_l * steer + np.array([0.0, 0.04, 0.0])  # fork offset (rake)
    ht_len = _u(rng, 0.1, 0.18)
    ht_top = ht_bot + ht_len * steer
    b.add(frame, _cyl(ht_bot, ht_top, tube * 1.4, 10))
    b.add(frame, _cyl(bb, ht_bot, tube * 1.2, 10))  # down tube
    b.add(frame, _cyl(bb, st_top, tube, 10))
    if variant == "city" and _chance(rng, 0.6):  # step-through: a low curved top tube
        low = bb + 0.45 * (ht_bot - bb) + np.array([0.0, 0.05, 0.12])
        b.add(frame, _cyl(ht_bot, low, tube, 10), _cyl(low, bb + 0.2 * st_dir, tube, 10))
    else:
        b.add(frame, _cyl(ht_top - 0.02 * steer, st_top - 0.03 * st_dir, tube, 10))
    for sx in (-1.0, 1.0):
        off = np.array([sx * 0.06, 0.0, 0.0])
        b.add(frame, _cyl(bb + off / 3, axle_r + off, 0.009, 8))  # chainstays
        b.add(frame, _cyl(st_top - 0.03 * st_dir + off / 3, axle_r + off, 0.008, 8))  # seatstays
        b.add(frame, _cyl(ht_bot + off / 2, axle_f + np.array([sx * 0.05, 0, 0]), 0.011, 8))  # fork
    n_spokes = 12 if variant == "road" else 10
    _spoked_wheel(b, yf, r, tr, n_spokes)
    _spoked_wheel(b, yr, r, tr, n_spokes)
    # Saddle on its post; handlebar on its stem.
    saddle_z = max(s["sh"], st_top[2] + 0.08)
    post_top = bb + (saddle_z - 0.03 - bb[2]) / st_dir[2] * st_dir
    b.add("handlebar", _cyl(st_top, post_top, 0.0135, 8))
    b.add("saddle", _hull([(sx * w, post_top[1] + dy, post_top[2] + dz) for sx in (-1, 1)
                           for w, dy, dz in ((0.02, -0.14, 0.02), (0.08, 0.08, 0.03),
                                             (0.07, 0.12, 0.0), (0.015, -0.15, -0.02),
                                             (0.06, 0.1, -0.03))]))  # fmt: skip
    stem_top = ht_top + _u(rng, 0.04, 0.1) * steer + np.array([0.0, 0.0, s["rise"]])
    bar_c = stem_top + np.array([0.0, -_u(rng, 0.06, 0.11), 0.0])
    b.add("handlebar", _cyl(ht_top, stem_top, 0.014, 8), _cyl(stem_top, bar_c, 0.014, 8))
    bw = s["bw"] / 2
    if variant == "road":  # drop bars: straight top, drops curving down and forward
        b.add("handlebar", _cyl((-bw, bar_c[1], bar_c[2]), (bw, bar_c[1], bar_c[2]), 0.012, 8))
        for sx in (-1.0, 1.0):
            p1 = np.array([sx * bw, bar_c[1] - 0.08, bar_c[2] - 0.03])
            p2 = np.array([sx * bw, bar_c[1] - 0.06, bar_c[2] - 0.13])
            p3 = np.array([sx * bw, bar_c[1] + 0.03, bar_c[2] - 0.14])
            b.add("handlebar", _cyl((sx * bw, bar_c[1], bar_c[2]), p1, 0.012, 8))
            b.add("handlebar", _cyl(p1, p2, 0.012, 8), _cyl(p2, p3, 0.012, 8))
    else:
        b.part("grip", "rubber", _BLACK)
        b.add(
            "handlebar",
            _cyl((-bw + 0.1, bar_c[1], bar_c[2]), (bw - 0.1, bar_c[1], bar_c[2]), 0.012, 8),
        )
        for sx in (-1.0, 1.0):
            b.add(
                "grip",
                _cyl(
                    (sx * (bw - 0.11), bar_c[1], bar_c[2]), (sx * bw, bar_c[1], bar_c[2]), 0.016, 8
                ),
            )
    # Drivetrain on the right (-x): chainring, cranks, pedals, chain run.
    b.add("crank", _cyl((-0.055, bb[1], bb[2]), (-0.06, bb[1], bb[2]), _u(rng, 0.08, 0.105), 16))
    crank = 0.17 if variant != "bmx" else 0.175
    for sx, d in ((-1.0, 1.0), (1.0, -1.0)):  # cranks level, one forward one back
        tip = bb + np.array([sx * 0.08, d * crank, 0.0])
        b.add("crank", _beam(bb + np.array([sx * 0.07, 0.0, 0.0]), tip, 0.012, 0.03))
        b.add("crank", _box(tip + np.array([sx * 0.05, 0.0, 0.0]), (0.09, 0.07, 0.02)))
    b.add("crank", _beam((-0.06, bb[1], bb[2] + 0.09), (-0.06, yr, r + 0.03), 0.006, 0.008))
    b.add("crank", _beam((-0.06, bb[1], bb[2] - 0.09), (-0.06, yr, r - 0.03), 0.006, 0.008))
    if variant == "city":
        b.part("fender", "plastic", _color(rng, _PLASTIC))
        for axle in (axle_f, axle_r):  # fenders: arcs over the top of each wheel
            arc = [axle + (r + 0.02) * np.array([0.0, math.cos(a), math.sin(a)])
                   for a in np.linspace(math.radians(20), math.radians(160), 6)]  # fmt: skip
            for p, q in zip(arc[:-1], arc[1:], strict=True):
                b.add("fender", _beam(p, q, 0.05, 0.006))
        if _chance(rng, 0.6):  # rear rack
            b.part("rack", "metal", _METAL)
            top_z = r + r + 0.05
            b.add("rack", _box_lohi((-0.07, yr - 0.25, top_z), (0.07, yr + 0.12, top_z + 0.012)))
            for sx in (-1.0, 1.0):
                b.add("rack", _cyl((sx * 0.07, yr + 0.1, top_z), (sx * 0.06, yr, r), 0.006, 6))
        if _chance(rng, 0.4):  # front basket
            b.part("basket", "metal", _pick(rng, (_METAL, (0.6, 0.45, 0.25))))
            c0 = bar_c + np.array([0.0, -0.2, -0.22])
            b.add("basket", _box(c0, (0.32, 0.25, 0.22)))
