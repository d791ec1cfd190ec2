"""Bottle (PASCAL3D+ "bottle"): wine, beer, water or spirits bottle, 0.2-0.35 m tall.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The bottle stands upright along z; a square bottle's label faces -y.
"""

from __future__ import annotations

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _u
from synth.shapes.primitives import _X, _Y, _box, _cyl, _hull, _revolve_z, _ring

_BOTTLE_GLASS = ((0.12, 0.32, 0.14), (0.32, 0.16, 0.05), (0.82, 0.88, 0.86), (0.10, 0.20, 0.50))


def _bottle(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Bottle: upright along z, 0.2-0.35 m tall, the cap at the top; rotationally symmetric
    except the square spirits bottle, whose label faces -y."""
    if variant == "water":
        pet = ((0.8, 0.88, 0.92), (0.55, 0.7, 0.85), (0.85, 0.9, 0.85))
        body_material, body_color = "plastic", _color(rng, pet, 0.03)
    else:
        body_material, body_color = "glass", _color(rng, _BOTTLE_GLASS, 0.03)
    b.part("body", body_material, body_color)
    caps = ((0.75, 0.1, 0.1), (0.8, 0.7, 0.3), (0.1, 0.1, 0.1), (0.9, 0.9, 0.9), (0.1, 0.3, 0.7))
    b.part("cap", "metal" if variant in ("wine", "beer") else "plastic", _color(rng, caps))
    b.part(
        "label",
        "paper",
        _color(rng, ((0.93, 0.9, 0.82), (0.9, 0.9, 0.9), (0.2, 0.2, 0.25), (0.7, 0.1, 0.1))),
    )
    if variant == "spirits":  # square body, sloped shoulder, short neck
        H, w = _u(rng, 0.24, 0.3), _u(rng, 0.075, 0.1)
        d = w * _u(rng, 0.6, 1.0)
        zb, rn = 0.62 * H, _u(rng, 0.012, 0.015)
        b.add("body", _box((0, 0, zb / 2), (w, d, zb)))
        ring = _ring((0, 0, 0.8 * H), _X, _Y, rn, rn, 16)
        b.add(
            "body",
            _hull(
                np.concatenate(
                    [[(sx * w / 2, sy * d / 2, zb) for sx in (-1, 1) for sy in (-1, 1)], ring]
                )
            ),
        )
        b.add("body", _cyl((0, 0, 0.79 * H), (0, 0, 0.96 * H), rn, 16))
        b.add("cap", _cyl((0, 0, 0.93 * H), (0, 0, H), rn + 0.004, 16))
        lw, lh = 0.8 * w, _u(rng, 0.35, 0.5) * zb
        b.add("label", _box((0, -d / 2 - 0.0005, 0.45 * zb), (lw, 0.002, lh)))
        return
    if variant == "wine":
        H, R = _u(rng, 0.29, 0.32), _u(rng, 0.036, 0.039)
        rn = _u(rng, 0.0145, 0.0155)
        if _chance(rng, 0.5):  # bordeaux: high rounded shoulder
            z_s, z_n = 0.62 * H, 0.72 * H
            prof = [
                (0, 0),
                (R, 0),
                (R, z_s),
                (0.85 * R, z_s + 0.35 * (z_n - z_s)),
                (0.55 * R, z_n - 0.01),
                (rn, z_n),
            ]
        else:  # burgundy: long sloping shoulder
            z_s, z_n = 0.45 * H, 0.72 * H
            prof = [
                (0, 0),
                (R, 0),
                (R, z_s),
                (0.8 * R, z_s + 0.4 * (z_n - z_s)),
                (0.45 * R, z_s + 0.8 * (z_n - z_s)),
                (rn, z_n),
            ]
        prof += [(rn, H - 0.008), (rn + 0.002, H - 0.006), (rn + 0.002, H), (0, H)]
        cap = (H - 0.05, H + 0.001, rn + 0.0015)  # the foil capsule
        label = (0.12 * H, 0.5 * H, R)
    elif variant == "beer":
        H, R = _u(rng, 0.22, 0.26), _u(rng, 0.029, 0.032)
        rn = _u(rng, 0.0115, 0.0125)
        z_s, z_n = 0.5 * H, 0.78 * H
        prof = [
            (0, 0),
            (R, 0),
            (R, z_s),
            (0.75 * R, z_s + 0.45 * (z_n - z_s)),
            (rn + 0.002, z_n),
            (rn, H - 0.01),
            (rn + 0.002, H - 0.006),
            (0, H - 0.006),
        ]
        cap = (H - 0.012, H, rn + 0.0025)  # the crown cap
        label = (0.15 * H, 0.42 * H, R)
    else:  # water (PET): ribbed body, short neck, screw cap
        H = _u(rng, 0.2, 0.33)
        R = _u(rng, 0.032, 0.045) * (1.0 + 0.15 * (H - 0.2) / 0.13)
        rn = _u(rng, 0.012, 0.014)
        z_s, z_n = 0.68 * H, 0.88 * H
        prof = [
            (0, 0),
            (0.92 * R, 0),
            (R, 0.02),
            (R, z_s),
            (0.7 * R, z_s + 0.5 * (z_n - z_s)),
            (rn + 0.001, z_n),
            (rn, H - 0.018),
            (0, H - 0.018),
        ]
        cap = (H - 0.02, H, rn + 0.002)
        label = (0.35 * H, 0.6 * H, R)
        b.part("rib", "plastic", body_color)
        for zr in np.linspace(0.1 * H, 0.3 * H, int(rng.integers(2, 5))):
            b.add("rib", _cyl((0, 0, zr - 0.002), (0, 0, zr + 0.002), R + 0.0015, 24))
    b.add("body", _revolve_z(prof, 24))
    b.add("cap", _cyl((0, 0, cap[0]), (0, 0, cap[1]), cap[2], 20))
    if _chance(rng, 0.8):
        lo, hi, rl = label
        b.add("label", _cyl((0, 0, lo), (0, 0, hi), rl + 0.0008, 24))
