"""Display (PASCAL3D+ "tvmonitor"): a TV on a stand or feet, wall-hung, a monitor or a CRT.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The screen faces -y; the width runs along x.
"""

from __future__ import annotations

import math

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import _DARK_METAL, _METAL, _SCREEN
from synth.shapes.primitives import _beam, _box, _box_lohi, _ellipsoid, _hull


def _tvmonitor(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Display: the screen faces -y (its front plane is the front of the display head), width
    along x; on a stand, on feet, wall-hung (no stand) or a CRT on a swivel foot."""
    plastic = _color(
        rng, ((0.04, 0.04, 0.045), (0.15, 0.15, 0.16), (0.85, 0.85, 0.85), (0.5, 0.5, 0.52)), 0.02
    )
    b.part("screen", "screen", _SCREEN)
    b.part("bezel", "plastic", plastic)
    b.part("back", "plastic", plastic)
    b.part("stand", _pick(rng, ("plastic", "metal")), _pick(rng, (plastic, _METAL, _DARK_METAL)))
    if variant == "crt":
        w = _u(rng, 0.28, 0.4)
        h = 0.75 * w
        bez = _u(rng, 0.025, 0.045)
        Wp, Hp = w + 2 * bez, h + 2 * bez + _u(rng, 0.0, 0.04)
        depth = _u(rng, 0.85, 1.15) * Wp
        foot_h = _u(rng, 0.02, 0.05)
        z0 = foot_h
        b.add("bezel", _box_lohi((-Wp / 2, 0.0, z0), (Wp / 2, 0.06, z0 + Hp)))
        back = [(sx * 0.47 * Wp, 0.06, z) for sx in (-1, 1) for z in (z0 + 0.03, z0 + Hp - 0.03)]
        back += [(sx * 0.25 * Wp, depth, z) for sx in (-1, 1) for z in (z0 + 0.05, z0 + 0.55 * Hp)]
        b.add("back", _hull(back))
        b.add("stand", _box_lohi((-0.3 * Wp, 0.05, 0.0), (0.3 * Wp, 0.55 * depth, foot_h)))
        zc = z0 + bez + h / 2 + (Hp - h - 2 * bez)
        b.add("screen", _box_lohi((-w / 2, -0.006, zc - h / 2), (w / 2, 0.01, zc + h / 2)))
        if _chance(rng, 0.6):
            b.part("led", "light", (0.1, 0.9, 0.2))
            b.add("led", _box((0.4 * Wp, -0.002, z0 + 0.5 * bez), (0.008, 0.006, 0.008)))
        return
    if variant == "monitor":
        w = _u(rng, 0.47, 0.72)
    else:
        w = _u(rng, 32.0, 75.0) * 0.0254 * 16 / math.hypot(16, 9)  # 16:9 diagonal in inches
    h = w * (_pick(rng, (9 / 16, 10 / 16)) if variant == "monitor" else 9 / 16)
    bez = _u(rng, 0.005, 0.02)
    chin = _u(rng, 0.0, 0.03)
    Wp, Hp = w + 2 * bez, h + 2 * bez + chin
    t = (
        _u(rng, 0.02, 0.045)
        if variant == "wall"
        else _u(rng, 0.015, 0.06)
        if variant == "monitor"
        else _u(rng, 0.03, 0.08)
    )
    if variant == "wall":
        z0 = 0.0
    elif variant == "monitor":
        z0 = _u(rng, 0.08, 0.15)
    else:
        z0 = _u(rng, 0.04, 0.12)
    b.add("bezel", _box_lohi((-Wp / 2, -t / 2, z0), (Wp / 2, t / 2, z0 + Hp)))
    b.add(
        "screen",
        _box_lohi(
            (-w / 2, -t / 2 - 0.002, z0 + chin + bez), (w / 2, -t / 2 + 0.002, z0 + chin + bez + h)
        ),
    )
    if variant == "wall" or _chance(rng, 0.7):  # a bulge on the back (electronics)
        bd = _u(rng, 0.02, 0.06)
        b.add(
            "back",
            _box_lohi(
                (-0.35 * Wp, t / 2 - 0.005, z0 + 0.2 * Hp), (0.35 * Wp, t / 2 + bd, z0 + 0.8 * Hp)
            ),
        )
    if variant == "wall":  # the wall bracket behind
        yb = float(b.bounds()[1][1])
        b.add(
            "stand",
            _box_lohi(
                (-0.2 * Wp, yb - 0.002, z0 + 0.35 * Hp), (0.2 * Wp, yb + 0.02, z0 + 0.65 * Hp)
            ),
        )
    elif variant == "tv_stand":
        bw, bd = _u(rng, 0.25, 0.45) * (1 + 0.5 * (w > 1.2)), _u(rng, 0.18, 0.28)
        b.add("stand", _box_lohi((-bw / 2, -bd / 2 + 0.03, 0.0), (bw / 2, bd / 2 + 0.03, 0.02)))
        b.add("stand", _box_lohi((-0.04, t / 2 - 0.01, 0.02), (0.04, t / 2 + 0.03, z0 + 0.2 * Hp)))
    elif variant == "tv_feet":
        fx = _u(rng, 0.3, 0.45) * Wp
        fd = _u(rng, 0.18, 0.3)
        for sx in (-1.0, 1.0):
            top = (sx * fx, 0.0, z0 + 0.02)
            for sy in (-1.0, 1.0):
                b.add("stand", _beam(top, (sx * fx, sy * fd / 2, 0.008), 0.025, 0.016))
            b.add("stand", _box((sx * fx, 0.0, z0 + 0.015), (0.03, t, 0.03)))
    else:  # monitor: a base plate and a neck rising behind the panel
        bw, bd = _u(rng, 0.2, 0.28), _u(rng, 0.16, 0.22)
        yb = t / 2 + _u(rng, 0.02, 0.05)
        if _chance(rng, 0.5):
            b.add("stand", _box_lohi((-bw / 2, yb - bd / 2, 0.0), (bw / 2, yb + bd / 2, 0.015)))
        else:
            b.add("stand", _ellipsoid((0.0, yb, 0.008), (bw / 2, bd / 2, 0.008), 2))
        b.add("stand", _beam((0, yb, 0.01), (0, yb - 0.01, z0 + 0.5 * Hp), 0.05, 0.025))
        b.add("stand", _box((0, t / 2 + 0.005, z0 + 0.5 * Hp), (0.1, 0.02, 0.1)))
    if _chance(rng, 0.5):  # a power light, recessed behind the screen's front plane
        b.part("led", "light", (0.9, 0.9, 1.0))
        b.add(
            "led", _box((0.4 * Wp, -t / 2 - 0.0005, z0 + 0.5 * chin + 0.003), (0.006, 0.002, 0.004))
        )
