"""Pieces that several families share, built from the primitives: a road vehicle's wheel
pair (car, bus), a row of side window panes (railway train, boat), and furniture
cushions, legs and tilted boards (chair, sofa, dining table).

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y,
x = y cross z; the builder centres each instance on its bounding box.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from synth.shapes.assembly import _Builder
from synth.shapes.primitives import _beam, _box_lohi, _cyl, _frustum, _hull


def _wheel_pair(b: _Builder, y: float, r: float, tyre_w: float, x_out: float, hub_r=0.62):
    """Two tyres (cylinders along x) touching z = 0 at y, outer faces at x = +-x_out, with
    hub discs standing slightly proud of the tyre."""
    for s in (-1.0, 1.0):
        b.add("tyre", _cyl((s * (x_out - tyre_w), y, r), (s * x_out, y, r), r, 20))
        b.add("hub", _cyl((s * (x_out - 0.012), y, r), (s * (x_out + 0.006), y, r), hub_r * r, 12))


def _side_panes(b: _Builder, part: str, y_from: float, y_to: float, z_lo: float, z_hi: float,
                x_face: float, pane: float, gap: float) -> None:  # fmt: skip
    """A row of window panes on both sides (x = +-x_face) between y_from and y_to."""
    n = max(1, int((y_to - y_from + gap) // (pane + gap)))
    start = y_from + (y_to - y_from - (n * pane + (n - 1) * gap)) / 2
    for k in range(n):
        ya = start + k * (pane + gap)
        for sx in (-1.0, 1.0):
            b.add(
                part,
                _box_lohi(
                    (sx * (x_face - 0.003), ya, z_lo), (sx * (x_face + 0.008), ya + pane, z_hi)
                ),
            )


def _cushion(lo, hi, r: float) -> trimesh.Trimesh:
    """A box between corners lo and hi, its vertical edges chamfered by r and its top face inset
    by r (a soft, upholstered look)."""
    lo, hi = np.minimum(lo, hi).astype(float), np.maximum(lo, hi).astype(float)
    r = max(1e-4, min(r, *((hi - lo) / 3.0)))
    (x0, y0, z0), (x1, y1, z1) = lo, hi

    def octagon(z):
        return [(x0 + r, y0, z), (x1 - r, y0, z), (x1, y0 + r, z), (x1, y1 - r, z),
                (x1 - r, y1, z), (x0 + r, y1, z), (x0, y1 - r, z), (x0, y0 + r, z)]  # fmt: skip

    top = [(x, y, z1) for x in (x0 + r, x1 - r) for y in (y0 + r, y1 - r)]
    return _hull(octagon(z0) + octagon(z1 - r) + top)


def _leg(foot, top, width: float, style: str) -> trimesh.Trimesh:
    """A furniture leg from `foot` up to `top`: "square", "round" or "tapered" (thin foot)."""
    if style == "square":
        return _beam(foot, top, width, width)
    if style == "round":
        return _cyl(foot, top, width / 2, 10)
    return _frustum(foot, 0.3 * width, top, 0.55 * width, 10)


def _tilted_panel(x_half: float, y_base: float, z_lo: float, z_hi: float, t: float, tilt: float):
    """A backrest board: bottom edge at (y_base, z_lo), leaning back (+y) by `tilt` radians,
    thickness t toward +y, width 2 * x_half."""
    lean = math.tan(tilt)
    pts = []
    for z in (z_lo, z_hi):
        y = y_base + lean * (z - z_lo)
        pts += [(sx * x_half, y + dy, z) for sx in (-1, 1) for dy in (0.0, t)]
    return _hull(pts)
