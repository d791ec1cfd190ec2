"""Car (PASCAL3D+ "car"): sedan, hatchback, coupe, SUV or pickup, 3.8-5.35 m long, drawn by
`make_instance("car", seed)`; two more sub-types with other proportions, van (tall, boxy, a
short nose, 1.9-2.15 m high) and sports (low and wide, a long hood and a fastback, 1.1-1.25 m
high), are made only on request (`make_car(seed, variant)`, the config's `car_variants`), so
the five drawn by default and every seed's instance stay as they were.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The length runs along y (nose at -y); the tyres touch the lowest plane.
"""

from __future__ import annotations

import numpy as np

from synth.objects import Instance
from synth.shapes.assembly import VARIANTS, _assemble, _Builder, _check_seed
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import (
    _BLACK,
    _CAR_PAINT,
    _DARK_METAL,
    _GLASS,
    _HEADLIGHT,
    _METAL,
    _RUBBER,
    _TAILLIGHT,
)
from synth.shapes.parts import _wheel_pair
from synth.shapes.primitives import _arched_body, _box, _box_lohi, _cyl, _hull

_CAR_SPECS = {
    # length, width, height, wheel radius, ground clearance, cabin height, hood share of length,
    # windscreen rake, rear-window rake, trunk length, front / rear overhang, tyre width
    "sedan": dict(
        L=(4.4, 5.0), W=(1.75, 1.9), H=(1.40, 1.50), r=(0.31, 0.34), c=(0.13, 0.16),
        cab=(0.45, 0.52), hood=(0.28, 0.32), rf=(0.55, 0.75), rr=(0.5, 0.7), trunk=(0.8, 1.0),
        of=(0.85, 1.0), orr=(0.95, 1.15), tw=(0.2, 0.24),
    ),
    "hatchback": dict(
        L=(3.8, 4.3), W=(1.65, 1.8), H=(1.42, 1.55), r=(0.29, 0.32), c=(0.13, 0.16),
        cab=(0.48, 0.55), hood=(0.23, 0.27), rf=(0.6, 0.75), rr=(0.3, 0.45), trunk=(0.12, 0.2),
        of=(0.75, 0.9), orr=(0.6, 0.8), tw=(0.19, 0.22),
    ),
    "coupe": dict(
        L=(4.2, 4.7), W=(1.78, 1.95), H=(1.28, 1.38), r=(0.32, 0.35), c=(0.11, 0.13),
        cab=(0.40, 0.45), hood=(0.32, 0.36), rf=(0.75, 0.9), rr=(0.85, 1.05), trunk=(0.45, 0.65),
        of=(0.85, 1.0), orr=(0.8, 1.0), tw=(0.23, 0.27),
    ),
    "suv": dict(
        L=(4.4, 4.95), W=(1.8, 2.0), H=(1.65, 1.85), r=(0.35, 0.40), c=(0.19, 0.23),
        cab=(0.55, 0.65), hood=(0.25, 0.28), rf=(0.6, 0.75), rr=(0.1, 0.2), trunk=(0.12, 0.2),
        of=(0.85, 1.0), orr=(0.9, 1.1), tw=(0.23, 0.28),
    ),
    "pickup": dict(
        L=(4.9, 5.35), W=(1.8, 1.95), H=(1.75, 1.9), r=(0.36, 0.40), c=(0.21, 0.25),
        cab=(0.60, 0.70), hood=(0.28, 0.31), rf=(0.55, 0.7), rr=(0.03, 0.08), trunk=(1.5, 1.8),
        of=(0.9, 1.0), orr=(1.1, 1.3), tw=(0.24, 0.28),
    ),
    # Requested only (CAR_VARIANTS beyond VARIANTS["car"]): a tall one-box van and a low sports
    # car; their lengths keep a roof (the shrink below is rarely needed).
    "van": dict(
        L=(4.6, 5.3), W=(1.9, 2.05), H=(1.9, 2.15), r=(0.32, 0.36), c=(0.16, 0.2),
        cab=(0.8, 0.95), hood=(0.12, 0.17), rf=(0.45, 0.65), rr=(0.03, 0.08), trunk=(0.05, 0.1),
        of=(0.8, 0.95), orr=(0.8, 1.0), tw=(0.21, 0.25),
    ),
    "sports": dict(
        L=(4.2, 4.65), W=(1.85, 2.0), H=(1.1, 1.25), r=(0.32, 0.35), c=(0.09, 0.11),
        cab=(0.34, 0.4), hood=(0.34, 0.4), rf=(0.75, 0.95), rr=(0.9, 1.15), trunk=(0.25, 0.4),
        of=(0.85, 1.0), orr=(0.75, 0.95), tw=(0.25, 0.3),
    ),
}  # fmt: skip

#: every car sub-type: the five `make_instance` draws, then the requested-only ones
CAR_VARIANTS: tuple[str, ...] = tuple(VARIANTS["car"]) + ("van", "sports")


def make_car(seed: int, variant: str) -> Instance:
    """A car instance of any of CAR_VARIANTS, deterministic for (seed, variant): for the five
    of VARIANTS["car"] exactly `make_instance("car", seed, variant)` (the same `_assemble`: the
    drawn variant is consumed and replaced by the requested one)."""
    if variant not in CAR_VARIANTS:
        raise ValueError(f"variant: expected one of {CAR_VARIANTS}, got {variant!r}")
    _check_seed(seed)
    return _assemble("car", seed, variant, _car)


def _car(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Car: length along y (nose at -y), 3.8-5.35 m long; wheels touch the lowest plane."""
    s = {k: _u(rng, *v) for k, v in _CAR_SPECS[variant].items()}
    L, W, H, r, c = s["L"], s["W"], s["H"], s["r"], s["c"]
    y0, y1 = -L / 2, L / 2
    belt = H - s["cab"]
    z_nose = belt - _u(rng, 0.06, 0.16)
    lengths = np.array([s["hood"] * L, s["rf"], s["rr"], s["trunk"]])
    roof_min = {"pickup": 0.9, "van": 2.0}.get(variant, 0.6)
    if L - lengths.sum() < roof_min:  # keep a roof: shrink the other lengths together
        lengths *= (L - roof_min) / lengths.sum()
    hood, rake_f, rake_r, trunk = lengths
    y_ws = y0 + hood
    y_rf = y_ws + rake_f
    y_rw = y1 - trunk
    y_rr = y_rw - rake_r
    yf, yr = y0 + s["of"], y1 - s["orr"]
    tw = s["tw"]
    paint = _color(rng, _CAR_PAINT)
    b.part("body", "paint", paint)
    b.part("window", "glass", _GLASS)
    b.part("tyre", "rubber", _RUBBER)
    b.part("hub", "metal", _pick(rng, (_METAL, _DARK_METAL)))
    b.part("headlight", "light", _HEADLIGHT)
    b.part("taillight", "light", _TAILLIGHT)
    b.part("grille", "plastic", _BLACK)
    b.part("bumper", "plastic", _pick(rng, (_BLACK, (0.2, 0.2, 0.21), paint)))

    tail_drop = _u(rng, 0.03, 0.1)
    profile = [
        (y0, c + 0.12), (y0 + 0.15, c), (y1 - 0.2, c), (y1, c + 0.18),
        (y1, belt - tail_drop), (y1 - 0.1, belt), (y_ws, belt), (y0 + 0.1, z_nose),
        (y0, z_nose - 0.06),
    ]  # fmt: skip
    arch_a = r + 0.05
    arch_top = min(2 * r + 0.04, belt - 0.1)
    cap = None
    if variant == "pickup":
        z_floor = belt - min(_u(rng, 0.4, 0.5), belt - arch_top - 0.04)
        cap = (y_rw + 0.02, z_floor)

    def hw(z):  # the sides lean in a little toward the belt line
        return W / 2 - 0.04 * (z - c) / (belt - c)

    core_w = W / 2 - 0.01 - tw - 0.02
    b.add("body", _arched_body(profile, hw, [(yf, arch_a), (yr, arch_a)], arch_top, core_w, cap))
    if cap is not None:  # the bed's walls and tailgate
        yb, zf = cap
        for sx in (-1.0, 1.0):
            b.add("body", _box_lohi((sx * (W / 2 - 0.05), yb, zf), (sx * (W / 2 - 0.01), y1, belt)))
        b.add("body", _box_lohi((-(W / 2 - 0.05), y1 - 0.05, zf), (W / 2 - 0.05, y1, belt)))
        b.add("body", _box_lohi((-(W / 2 - 0.05), yb, zf), (W / 2 - 0.05, yb + 0.05, belt)))

    # The greenhouse: glass all round, a painted roof slab on top.
    roof_t = 0.04
    tumble = _u(rng, 0.10, 0.15) if variant in ("suv", "pickup", "van") else _u(rng, 0.16, 0.24)
    w_lo, w_hi = W / 2 - 0.07, W / 2 - tumble
    glass = [(y_ws, belt - 0.01, w_lo), (y_rw, belt - 0.01, w_lo)]
    glass += [(y_rf, H - roof_t, w_hi), (y_rr, H - roof_t, w_hi)]
    b.add("window", _hull([(sx * w, y, z) for y, z, w in glass for sx in (-1, 1)]))
    roof = [
        (y_rf - 0.02, H - roof_t - 0.01, w_hi + 0.01),
        (y_rr + 0.02, H - roof_t - 0.01, w_hi + 0.01),
    ]
    roof += [(y_rf + 0.05, H, w_hi - 0.03), (y_rr - 0.05, H, w_hi - 0.03)]
    b.add("body", _hull([(sx * w, y, z) for y, z, w in roof for sx in (-1, 1)]))

    _wheel_pair(b, yf, r, tw, W / 2 - 0.01)
    _wheel_pair(b, yr, r, tw, W / 2 - 0.01)

    # Front: headlights, grille, bumper; rear: taillights, bumper.
    hl_w, hl_h = _u(rng, 0.22, 0.34), _u(rng, 0.07, 0.12)
    z_hl = z_nose - 0.08 - hl_h / 2
    x_hl = W / 2 - 0.1 - hl_w / 2
    for sx in (-1.0, 1.0):
        b.add("headlight", _box((sx * x_hl, y0 + 0.015, z_hl), (hl_w, 0.07, hl_h)))
    grille_w = W / 2 - 0.1 - hl_w - 0.04
    z_g_hi = z_nose - 0.07
    z_g_lo = max(c + 0.2, z_g_hi - _u(rng, 0.12, 0.3))
    b.add("grille", _box_lohi((-grille_w, y0 - 0.01, z_g_lo), (grille_w, y0 + 0.04, z_g_hi)))
    bump_h = _u(rng, 0.14, 0.2)
    for ya, yb in ((y0 - 0.05, y0 + 0.2), (y1 - 0.2, y1 + 0.05)):
        b.add(
            "bumper",
            _box_lohi((-(W / 2 - 0.03), ya, c + 0.03), (W / 2 - 0.03, yb, c + 0.03 + bump_h)),
        )
    tl_w = _u(rng, 0.15, 0.35)
    tl_h = _u(rng, 0.2, 0.35) if variant in ("suv", "van") else _u(rng, 0.08, 0.2)
    z_tl = belt - tail_drop - 0.04 - tl_h / 2
    for sx in (-1.0, 1.0):
        b.add(
            "taillight",
            _box((sx * (W / 2 - 0.08 - tl_w / 2), y1 - 0.015, z_tl), (tl_w, 0.07, tl_h)),
        )
    if _chance(rng, 0.85):  # door mirrors
        for sx in (-1.0, 1.0):
            b.add("body", _box((sx * (w_lo + 0.05), y_ws + 0.2, belt + 0.08), (0.12, 0.08, 0.1)))
    if variant == "suv" and _chance(rng, 0.5):  # roof rails
        b.part("rail", "metal", _METAL)
        for sx in (-1.0, 1.0):
            x = sx * (w_hi - 0.06)
            b.add("rail", _cyl((x, y_rf + 0.1, H + 0.04), (x, y_rr - 0.05, H + 0.04), 0.018, 8))
            for yy in (y_rf + 0.12, y_rr - 0.07):
                b.add("rail", _box((x, yy, H + 0.02), (0.03, 0.05, 0.05)))
    if variant == "suv" and _chance(rng, 0.3):  # spare wheel on the tailgate
        zc = c + 0.25 + r
        b.add("tyre", _cyl((0.0, y1 + 0.02, zc), (0.0, y1 + 0.02 + tw, zc), r, 20))
    if variant in ("sedan", "coupe", "sports") and _chance(rng, 0.2):  # rear spoiler
        b.add(
            "body",
            _box_lohi(
                (-(W / 2 - 0.15), y1 - 0.25, belt + 0.05), (W / 2 - 0.15, y1 - 0.08, belt + 0.08)
            ),
        )
        for sx in (-1.0, 1.0):
            b.add("body", _box((sx * W * 0.3, y1 - 0.16, belt + 0.03), (0.04, 0.06, 0.05)))
