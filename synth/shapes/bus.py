"""Bus (PASCAL3D+ "bus"): city bus, coach, double-decker or minibus, 5.9-13.5 m long.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The length runs along y (front at -y); the tyres touch the lowest plane.
"""

from __future__ import annotations

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _u
from synth.shapes.palette import _BLACK, _BUS_PAINT, _GLASS, _HEADLIGHT, _METAL, _RUBBER, _TAILLIGHT
from synth.shapes.parts import _wheel_pair
from synth.shapes.primitives import _arched_body, _beam, _box, _box_lohi, _panel, _prism_x

_BUS_SPECS = {
    "city": dict(L=(10.5, 12.5), W=(2.45, 2.55), H=(2.9, 3.2), r=(0.48, 0.52), c=(0.26, 0.32),
                 of=(2.3, 2.7), orr=(3.0, 3.6)),
    "coach": dict(L=(11.0, 13.5), W=(2.45, 2.55), H=(3.3, 3.7), r=(0.48, 0.52), c=(0.30, 0.36),
                  of=(2.4, 2.8), orr=(2.9, 3.4)),
    "double": dict(L=(9.5, 11.5), W=(2.45, 2.55), H=(4.1, 4.4), r=(0.48, 0.52), c=(0.26, 0.32),
                   of=(2.2, 2.5), orr=(2.6, 3.2)),
    "minibus": dict(L=(5.9, 7.4), W=(1.99, 2.1), H=(2.5, 2.85), r=(0.36, 0.40), c=(0.18, 0.22),
                    of=(0.85, 1.0), orr=(1.2, 1.8)),
}  # fmt: skip


def _bus(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Bus: length along y (front at -y), 5.9-13.5 m; doors on the right-hand side (-x) for
    right-hand traffic (80%) or on the left (+x)."""
    s = {k: _u(rng, *v) for k, v in _BUS_SPECS[variant].items()}
    L, W, H, r, c = s["L"], s["W"], s["H"], s["r"], s["c"]
    y0, y1 = -L / 2, L / 2
    yf, yr = y0 + s["of"], y1 - s["orr"]
    axles = [yf, yr]
    if variant == "coach" and _chance(rng, 0.4):  # a tag axle behind the drive axle
        axles.append(yr + 1.35)
    tw = _u(rng, 0.26, 0.3) if variant == "minibus" else _u(rng, 0.28, 0.32)
    b.part("body", "paint", _color(rng, _BUS_PAINT))
    b.part("window", "glass", _GLASS)
    b.part("door", "glass", (0.10, 0.12, 0.14))
    b.part("tyre", "rubber", _RUBBER)
    b.part("hub", "metal", _METAL)
    b.part("headlight", "light", _HEADLIGHT)
    b.part("taillight", "light", _TAILLIGHT)
    b.part("bumper", "plastic", _BLACK)
    arch_a, arch_top = r + 0.08, 2 * r + 0.06
    arches = [(y, arch_a) for y in axles]
    core_w = W / 2 - 0.02 - tw - 0.03
    xw = W / 2 + 0.008  # outer face of windows and doors
    if variant == "minibus":
        hood_z, hood_l, ws_l = _u(rng, 1.0, 1.15), _u(rng, 0.55, 0.75), _u(rng, 0.6, 0.8)
        lower = [(y0, c + 0.12), (y0 + 0.1, c), (y1 - 0.1, c), (y1, c + 0.12), (y1, hood_z),
                 (y0 + hood_l, hood_z), (y0, hood_z - 0.12)]  # fmt: skip
        b.add("body", _arched_body(lower, W / 2, arches, arch_top, core_w))
        ya = y0 + hood_l - 0.05
        upper = [(ya, hood_z - 0.02), (y1, hood_z - 0.02), (y1, H - 0.1), (y1 - 0.1, H),
                 (ya + ws_l, H)]  # fmt: skip
        b.add("body", _prism_x(upper, W / 2 - 0.02))
        # The windscreen lies on the sloped front of the upper body.
        d = np.array([0.0, ws_l, H - hood_z + 0.02])
        n = np.array([0.0, -d[2], d[1]]) / np.linalg.norm(d)
        p = [np.array([0.0, ya, hood_z - 0.02]) + t * d for t in (0.1, 0.9)]
        corners = [q + (sx * (W / 2 - 0.12), 0.0, 0.0) for q in p for sx in (-1, 1)]
        b.add("window", _panel(np.array(corners) + 0.002 * n, n, 0.012))
        z_lo, z_hi = hood_z + 0.05, H - 0.2
        win_y = (ya + ws_l + 0.1, y1 - 0.3)
        doors = [(ya + ws_l + 0.15, _u(rng, 0.95, 1.25))]
        z_door = (c + 0.15, H - 0.25)
        z_hl, z_tl = hood_z - 0.2, (0.8, 1.3)
    else:
        top_set, top_drop = (
            (_u(rng, 0.35, 0.6), _u(rng, 0.45, 0.7))
            if variant == "coach"
            else (_u(rng, 0.12, 0.25), _u(rng, 0.15, 0.3))
        )
        profile = [(y0, c + 0.15), (y0 + 0.1, c), (y1 - 0.1, c), (y1, c + 0.15), (y1, H - 0.2),
                   (y1 - 0.2, H), (y0 + top_set, H), (y0, H - top_drop)]  # fmt: skip
        b.add("body", _arched_body(profile, W / 2, arches, arch_top, core_w))
        front_top = H - top_drop
        if variant == "double":
            bands = [(_u(rng, 1.1, 1.25), 1.95), (2.45, H - _u(rng, 0.28, 0.36))]
            screens = [(_u(rng, 0.8, 0.95), 1.95), (2.45, front_top - 0.05)]
            sign = (2.02, 2.36)
            win_y = (y0 + 0.6, y1 - 0.5)
        else:
            coach = variant == "coach"
            bands = [
                (_u(rng, 1.55, 1.75) if coach else _u(rng, 1.15, 1.35), H - _u(rng, 0.28, 0.42))
            ]
            ws_hi = front_top - 0.25
            screens = [(_u(rng, 1.05, 1.3) if coach else _u(rng, 0.75, 0.95), ws_hi)]
            sign = (ws_hi + 0.03, front_top - 0.03)
            win_y = (y0 + (1.0 if coach else 0.5), y1 - _u(rng, 0.5, 1.2))
        z_lo, z_hi = bands[0]
        for zl, zh in bands[1:]:
            for sx in (-1.0, 1.0):
                b.add(
                    "window",
                    _box_lohi((sx * (W / 2 - 0.003), win_y[0], zl), (sx * xw, win_y[1], zh)),
                )
        for zl, zh in screens:
            b.add(
                "window",
                _box_lohi((-(W / 2 - 0.07), y0 - 0.008, zl), (W / 2 - 0.07, y0 + 0.003, zh)),
            )
        b.part("sign", "light", (0.95, 0.62, 0.12))
        b.add(
            "sign",
            _box_lohi((-(W / 2 - 0.25), y0 - 0.008, sign[0]), (W / 2 - 0.25, y0 + 0.003, sign[1])),
        )
        if variant != "coach" and _chance(rng, 0.6):  # rear window
            b.add(
                "window",
                _box_lohi((-(W / 2 - 0.2), y1 - 0.003, 1.4), (W / 2 - 0.2, y1 + 0.008, H - 0.45)),
            )
        dw = _u(rng, 1.0, 1.25)
        doors = [(y0 + 0.25, dw)]
        if variant == "city" or _chance(rng, 0.5):  # a middle door
            doors.append(((yf + yr) / 2 - dw / 2, dw))
        if variant == "city" and _chance(rng, 0.5):  # a rear door behind the rear axle
            doors.append((yr + arch_a + 0.2, dw))
        z_door = (c + 0.08, bands[0][1])
        z_hl, z_tl = c + 0.35, (0.8, 1.45)
        if _chance(rng, 0.8):  # mirrors on arms ahead of the front
            b.part("mirror", "plastic", _BLACK)
            for sx in (-1.0, 1.0):
                top = (sx * (W / 2 + 0.12), y0 - 0.25, 0.62 * H)
                b.add("mirror", _box(top, (0.06, 0.12, 0.3)))
                b.add("mirror", _beam((sx * (W / 2 - 0.05), y0 + 0.05, 0.72 * H), top, 0.03, 0.03))
        if variant in ("city", "coach") and _chance(rng, 0.5):  # roof air conditioning
            ya = _u(rng, y0 + 1.0, y1 - 4.0)
            b.add(
                "body",
                _box_lohi((-0.35 * W, ya, H - 0.02), (0.35 * W, ya + _u(rng, 2.0, 3.0), H + 0.22)),
            )
    for sx in (-1.0, 1.0):
        b.add(
            "window", _box_lohi((sx * (W / 2 - 0.003), win_y[0], z_lo), (sx * xw, win_y[1], z_hi))
        )
    door_side = -1.0 if _chance(rng, 0.8) else 1.0
    for yd, dw in doors:
        b.add("door", _box_lohi((door_side * (W / 2 - 0.002), yd, z_door[0]),
                                (door_side * (W / 2 + 0.012), yd + dw, z_door[1])))  # fmt: skip
    for y in axles:
        _wheel_pair(b, y, r, tw, W / 2 - 0.02)
    for sx in (-1.0, 1.0):
        b.add("headlight", _box((sx * (W / 2 - 0.3), y0 - 0.005, z_hl), (0.3, 0.04, 0.15)))
        b.add("taillight", _box_lohi((sx * (W / 2 - 0.04), y1 - 0.01, z_tl[0]),
                                     (sx * (W / 2 - 0.2), y1 + 0.015, z_tl[1])))  # fmt: skip
    for ya, yb in ((y0 - 0.06, y0 + 0.1), (y1 - 0.1, y1 + 0.06)):
        b.add("bumper", _box_lohi((-(W / 2 - 0.02), ya, c), (W / 2 - 0.02, yb, c + 0.28)))
