"""Chair and sofa (PASCAL3D+ "chair", "sofa"): dining, office and cantilever chairs, and
the upholstered body that armchairs and sofas share.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
The seat's front edge faces -y, the backrest is at +y.
"""

from __future__ import annotations

import math

import numpy as np

from synth.shapes.assembly import _Builder
from synth.shapes.draws import _chance, _color, _pick, _u
from synth.shapes.palette import _BLACK, _FABRIC, _LEATHER, _METAL, _PLASTIC, _WOOD
from synth.shapes.parts import _cushion, _leg, _tilted_panel
from synth.shapes.primitives import _beam, _box_lohi, _cyl


def _chair(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Chair: seat front edge toward -y, backrest at +y, standing on z = its lowest plane; seat
    height 0.4-0.52 m."""
    if variant == "armchair":
        _upholstered(rng, b, "armchair")
        return
    wood = _color(rng, _WOOD)
    if variant == "dining":
        sw, sd, sh = _u(rng, 0.4, 0.5), _u(rng, 0.42, 0.5), _u(rng, 0.43, 0.48)
        st, bh = _u(rng, 0.03, 0.05), _u(rng, 0.35, 0.52)
        upholstered = _chance(rng, 0.4)
        b.part(
            "seat",
            "fabric" if upholstered else "wood",
            _color(rng, _FABRIC) if upholstered else wood,
        )
        b.part("backrest", "wood", wood)
        b.part("leg", "wood", wood)
        lt = _u(rng, 0.028, 0.045)
        style = _pick(rng, ("round", "square", "tapered"))
        inset = _u(rng, 0.0, 0.02) + lt / 2
        xl, yl = sw / 2 - inset, sd / 2 - inset
        tilt = math.radians(_u(rng, 4.0, 12.0))
        b.add(
            "seat",
            _cushion(
                (-sw / 2, -sd / 2, sh - st), (sw / 2, sd / 2, sh), 0.01 if upholstered else 0.004
            ),
        )
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                b.add("leg", _leg((sx * xl, sy * yl, 0.0), (sx * xl, sy * yl, sh - st), lt, style))
        top = sh + bh
        post_top = yl + math.tan(tilt) * bh
        for sx in (-1.0, 1.0):  # back posts continue the rear legs, leaning back
            b.add("backrest", _beam((sx * xl, yl, sh - st), (sx * xl, post_top, top), lt, lt))
        back = _pick(rng, ("slats", "rails", "panel"))
        inner = xl - lt / 2
        lean = math.tan(tilt)
        if back == "panel":
            b.add(
                "backrest",
                _tilted_panel(
                    inner, yl - 0.01, sh + _u(rng, 0.12, 0.25) * bh, top - 0.02, 0.02, tilt
                ),
            )
        else:
            rail_h = _u(rng, 0.05, 0.09)
            b.add(
                "backrest",
                _tilted_panel(
                    inner, yl - 0.01 + lean * (bh - rail_h), top - rail_h, top, 0.022, tilt
                ),
            )
            if back == "slats":
                n = int(rng.integers(3, 6))
                for x in np.linspace(-inner * 0.8, inner * 0.8, n):
                    p0 = (x, yl + lean * 0.02, sh + 0.02)
                    p1 = (x, yl + lean * (bh - rail_h), top - rail_h)
                    b.add(
                        "backrest", _beam(p0, p1, _u(rng, 0.015, 0.04) if n < 5 else 0.018, 0.016)
                    )
            else:
                for f in np.linspace(0.3, 0.65, int(rng.integers(1, 3))):
                    z = sh + f * bh
                    b.add(
                        "backrest",
                        _tilted_panel(
                            inner, yl - 0.01 + lean * (z - sh), z, z + rail_h * 0.8, 0.02, tilt
                        ),
                    )
        if _chance(rng, 0.5):  # stretchers between the legs
            zs = _u(rng, 0.12, 0.22)
            for sx in (-1.0, 1.0):
                b.add("leg", _beam((sx * xl, -yl, zs), (sx * xl, yl, zs), 0.6 * lt, 0.6 * lt))
            b.add("leg", _beam((-xl, -yl, zs + 0.04), (xl, -yl, zs + 0.04), 0.6 * lt, 0.6 * lt))
        arms = _chance(rng, 0.2)
        arm_mat = ("arm", "wood", wood)
        y_arm = (-sd / 2 + 0.06, yl + lean * 0.22)
    elif variant == "office":
        sw, sd, sh = _u(rng, 0.45, 0.52), _u(rng, 0.44, 0.5), _u(rng, 0.44, 0.52)
        st, bh = _u(rng, 0.06, 0.1), _u(rng, 0.45, 0.65)
        fabric = _color(rng, _FABRIC)
        b.part("seat", "fabric", fabric)
        b.part("backrest", "fabric", fabric)
        plastic = _color(rng, ((0.05, 0.05, 0.05), (0.25, 0.25, 0.27), _METAL))
        b.part("leg", "plastic", plastic)
        b.part("caster", "plastic", _BLACK)
        b.add("seat", _cushion((-sw / 2, -sd / 2, sh - st), (sw / 2, sd / 2, sh), 0.025))
        tilt = math.radians(_u(rng, 5.0, 15.0))
        bw = _u(rng, 0.4, 0.48) / 2
        y_back = sd / 2 - 0.02
        b.add(
            "backrest",
            _tilted_panel(bw, y_back, sh + _u(rng, 0.06, 0.12), sh + bh, _u(rng, 0.05, 0.08), tilt),
        )
        b.add(
            "leg", _beam((0, 0.0, sh - st - 0.02), (0, y_back + 0.03, sh - st - 0.02), 0.06, 0.03)
        )
        b.add(
            "leg",
            _beam(
                (0, y_back + 0.03, sh - st - 0.04),
                (0, y_back + 0.06 + math.tan(tilt) * 0.15, sh + 0.18),
                0.06,
                0.025,
            ),
        )
        rb, cz = _u(rng, 0.28, 0.34), 0.025
        hub_z = 2 * cz + 0.04
        b.add("leg", _cyl((0, 0, hub_z - 0.02), (0, 0, sh - st), _u(rng, 0.022, 0.03), 12))
        b.add("leg", _cyl((0, 0, hub_z - 0.03), (0, 0, hub_z + 0.05), 0.045, 12))
        phase = _u(rng, 0.0, 2 * math.pi / 5)
        for k in range(5):
            a = phase + 2 * math.pi * k / 5
            tip = (rb * math.cos(a), rb * math.sin(a), hub_z - 0.015)
            b.add("leg", _beam((0, 0, hub_z), tip, 0.045, 0.03, (-math.sin(a), math.cos(a), 0.0)))
            c0 = (tip[0], tip[1], cz)
            b.add("caster", _cyl((c0[0] - 0.02 * math.sin(a) - 0.012 * math.cos(a), c0[1], cz),
                                 (c0[0] + 0.012 * math.cos(a), c0[1], cz), cz, 10))  # fmt: skip
            b.add("caster", _cyl((tip[0], tip[1], cz), tip, 0.008, 6))
        arms = _chance(rng, 0.7)
        arm_mat = ("arm", "plastic", plastic)
        xl, yl, lean = sw / 2, y_back, math.tan(tilt)
        y_arm = (-sd / 2 + 0.08, y_back - 0.05)
    else:  # cantilever: one bent metal tube per side: floor runner, upright, seat rail
        sw, sd, sh = _u(rng, 0.42, 0.5), _u(rng, 0.42, 0.5), _u(rng, 0.44, 0.48)
        st, bh = _u(rng, 0.02, 0.06), _u(rng, 0.35, 0.48)
        shell = _color(rng, _PLASTIC + _FABRIC[:3])
        b.part("seat", "plastic", shell)
        b.part("backrest", "plastic", shell)
        b.part("leg", "metal", _METAL)
        rt = _u(rng, 0.01, 0.013)
        xl = sw / 2 - 0.02
        tilt = math.radians(_u(rng, 6.0, 14.0))
        lean = math.tan(tilt)
        yl = sd / 2 - 0.02
        b.add("seat", _cushion((-sw / 2, -sd / 2, sh - st), (sw / 2, sd / 2, sh), 0.01))
        b.add("backrest", _tilted_panel(sw / 2 - 0.01, yl - 0.01, sh + 0.1, sh + bh, 0.025, tilt))
        for sx in (-1.0, 1.0):
            x = sx * xl
            pts = [(x, -sd / 2 + 0.02, rt), (x, yl + 0.05, rt), (x, -sd / 2 + 0.04, sh - st - rt)]
            if _chance(rng, 0.5):  # a sled: the runner returns up at the back too
                b.add("leg", _cyl((x, yl + 0.05, rt), (x, yl, sh - st - rt), rt, 8))
            b.add("leg", _cyl(pts[0], pts[1], rt, 8), _cyl(pts[0], pts[2], rt, 8))
            b.add("leg", _cyl(pts[2], (x, yl, sh - st - rt), rt, 8))
            b.add(
                "leg",
                _cyl((x, yl, sh - st - rt), (x, yl + lean * (bh + st), sh + bh - 0.02), rt, 8),
            )
        arms = _chance(rng, 0.15)
        arm_mat = ("arm", "metal", _METAL)
        y_arm = (-sd / 2 + 0.06, yl)
    if arms:
        b.part(*arm_mat)
        arm_h = _u(rng, 0.18, 0.25)
        for sx in (-1.0, 1.0):
            x = sx * (xl + 0.02)
            b.add(
                "arm",
                _box_lohi(
                    (x - 0.025, y_arm[0], sh + arm_h - 0.03), (x + 0.025, y_arm[1], sh + arm_h)
                ),
            )
            b.add(
                "arm",
                _beam(
                    (x, y_arm[0] + 0.05, sh - 0.02),
                    (x, y_arm[0] + 0.05, sh + arm_h - 0.03),
                    0.025,
                    0.025,
                ),
            )


def _upholstered(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Sofa or armchair: seat cushions toward -y, back at +y, arms at +-x, short legs or a
    plinth; seat height 0.38-0.48 m."""
    n_seats = {
        "armchair": 1,
        "loveseat": 2,
        "three_seater": 3,
        "chaise": 3,
        "modern": int(rng.integers(2, 4)),
    }[variant]
    modern = variant == "modern"
    seat_w = _u(rng, 0.55, 0.68) if variant != "armchair" else _u(rng, 0.5, 0.6)
    arm_w = (
        0.0
        if modern and _chance(rng, 0.3)
        else _u(rng, 0.08, 0.14)
        if modern
        else _u(rng, 0.12, 0.24)
    )
    W = n_seats * seat_w + 2 * arm_w
    D = _u(rng, 0.8, 0.98) if variant != "armchair" else _u(rng, 0.75, 0.88)
    sh = _u(rng, 0.38, 0.46)
    leg_h = _u(rng, 0.12, 0.2) if modern else (0.0 if _chance(rng, 0.25) else _u(rng, 0.05, 0.13))
    cush_t = _u(rng, 0.06, 0.09) if modern else _u(rng, 0.1, 0.16)
    back_t = _u(rng, 0.12, 0.2)
    back_h = _u(rng, 0.68, 0.78) if modern else _u(rng, 0.78, 0.95)
    arm_h = min(back_h - 0.08, sh + _u(rng, 0.15, 0.25))
    leather = variant != "modern" and _chance(rng, 0.2)
    mat = "leather" if leather else "fabric"
    fabric = _color(rng, _LEATHER if leather else _FABRIC)
    b.part("frame", mat, fabric)
    b.part("seat", mat, np.clip(np.array(fabric) * _u(rng, 0.9, 1.1), 0, 1))
    b.part("backrest", mat, fabric)
    y_front, y_back = -D / 2, D / 2
    base_top = sh - cush_t
    b.add(
        "frame", _cushion((-W / 2 + arm_w, y_front, leg_h), (W / 2 - arm_w, y_back, base_top), 0.02)
    )
    b.add(
        "backrest",
        _cushion(
            (-W / 2 + arm_w, y_back - back_t, base_top - 0.02),
            (W / 2 - arm_w, y_back, back_h),
            0.04,
        ),
    )
    if arm_w > 0:
        b.part("arm", mat, fabric)
        for sx in (-1.0, 1.0):
            b.add(
                "arm",
                _cushion((sx * W / 2, y_front, leg_h), (sx * (W / 2 - arm_w), y_back, arm_h), 0.03),
            )
    inner = W - 2 * arm_w
    cw = inner / n_seats
    seat_y1 = y_back - back_t
    for k in range(n_seats):
        xa = -W / 2 + arm_w + k * cw
        b.add(
            "seat",
            _cushion((xa + 0.005, y_front + 0.02, base_top), (xa + cw - 0.005, seat_y1, sh), 0.03),
        )
        if not modern:  # back cushions leaning on the back frame
            tilt = math.radians(_u(rng, 8.0, 16.0))
            ct = _u(rng, 0.12, 0.2)
            b.add(
                "backrest",
                _tilted_panel(
                    cw / 2 - 0.01, seat_y1 - ct - 0.04, sh, back_h - 0.04, ct, tilt
                ).apply_translation((xa + cw / 2, 0, 0)),
            )
    footprints = [(-W / 2, W / 2, y_front, y_back)]  # rectangles resting on legs
    if variant == "chaise":  # a long seat reaching forward on one side
        ext = _u(rng, 0.55, 0.8)
        side = 1.0 if _chance(rng, 0.5) else -1.0
        xa, xb = side * (W / 2 - arm_w), side * (W / 2 - arm_w - cw)
        b.add("frame", _cushion((xa, y_front - ext, leg_h), (xb, y_front + 0.05, base_top), 0.02))
        b.add(
            "seat", _cushion((xa, y_front - ext + 0.02, base_top), (xb, y_front + 0.03, sh), 0.03)
        )
        if arm_w > 0:
            b.add(
                "arm",
                _cushion(
                    (side * W / 2, y_front - ext, leg_h),
                    (side * (W / 2 - arm_w), y_front + 0.05, arm_h),
                    0.03,
                ),
            )
        x_lo, x_hi = sorted((side * W / 2 if arm_w > 0 else xa, xb))
        footprints.append((x_lo, x_hi, y_front - ext, y_front))
    if leg_h > 0:
        b.part(
            "leg", "wood" if not modern else "metal", _color(rng, _WOOD) if not modern else _METAL
        )
        style = _pick(rng, ("square", "round", "tapered"))
        lw = _u(rng, 0.03, 0.06)
        for xa, xb, ya, yb in footprints:
            xs = [xa + 0.06, xb - 0.06] + ([(xa + xb) / 2] if xb - xa > 1.9 else [])
            for x in xs:
                for y in (ya + 0.06, yb - 0.06):
                    b.add("leg", _leg((x, y, 0.0), (x, y, leg_h + 0.01), lw, style))


def _sofa(rng: np.random.Generator, b: _Builder, variant: str) -> None:
    """Sofa: width along x (1.3-2.6 m), seats toward -y, back at +y."""
    _upholstered(rng, b, variant)
