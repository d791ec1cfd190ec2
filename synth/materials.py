"""Per-part materials: the scene's random material for a slot, adjusted to the part's hint
(synth.objects.MATERIAL_KINDS) so that tyres stay rubbery and windows glassy while paint,
plastic, fabric and generic parts vary freely (domain randomisation); a target's body
overrides (synth.spec.BodySpec: colour, texture, roughness, metalness, part colours); the
colour of a blackbody light. bpy-free."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from synth.spec import BackdropSpec, BodySpec, MaterialSpec

#: kind -> (roughness, metallic, keep the hint colour)
_FIXED = {
    "rubber": (0.9, 0.0, True),
    "glass": (0.05, 0.0, True),
    "metal": (0.3, 1.0, True),
    "light": (0.2, 0.0, True),
    "screen": (0.1, 0.0, True),
}


def part_material(random_spec: MaterialSpec, kind: str, hint_color) -> MaterialSpec:
    """The material of one part: fixed-look kinds use their hint colour and a plain shader;
    paint and generic parts keep the random material; other kinds (wood, fabric, leather,
    plastic, paper) keep its pattern but are tinted toward the hint colour."""
    hint = tuple(float(x) for x in np.clip(np.asarray(hint_color, float), 0.0, 1.0))
    if kind in _FIXED:
        rough, metal, _ = _FIXED[kind]
        return MaterialSpec(kind="color", color=hint, roughness=rough, metallic=metal)
    if kind in ("paint", "generic"):
        return (
            replace(random_spec, roughness=min(random_spec.roughness, 0.5))
            if kind == "paint"
            else random_spec
        )
    mixed = tuple(0.6 * h + 0.4 * c for h, c in zip(hint, random_spec.color, strict=True))
    return replace(random_spec, color=mixed, metallic=0.0)


def object_materials(
    materials: list[MaterialSpec], body: BodySpec | None, part_kinds, part_colors
) -> list[MaterialSpec]:
    """The material of every part of an object: `part_material` of its random slot material
    (slot p % len(materials)) per part, then, when `body` is set, the body overrides
    (synth.spec.BodySpec) on the body parts (kind "paint", or the first part) and, without
    part colours, the body material on every part."""
    n = max(1, len(part_kinds))
    out = [
        part_material(materials[p % len(materials)], part_kinds[p], part_colors[p])
        for p in range(n)
    ]
    if body is None:
        return out
    paint = [p for p in range(n) if part_kinds[p] == "paint"] or [0]
    for p in paint:
        out[p] = _with_body(out[p], body, part_colors[p])
    if not body.part_colors:
        out = [out[paint[0]]] * n
    return out


def _with_body(m: MaterialSpec, body: BodySpec, hint) -> MaterialSpec:
    changes: dict = {}
    if body.palette:
        changes["color"] = tuple(float(x) for x in np.clip(np.asarray(hint, float), 0.0, 1.0))
    elif body.color is not None:
        changes["color"] = tuple(float(x) for x in body.color)
    if body.texture is True:
        changes.update(kind="texture", texture_seed=int(body.texture_seed))
    elif body.texture is False:
        changes["kind"] = "color"
    if body.roughness is not None:
        changes["roughness"] = float(body.roughness)
    if body.metallic is not None:
        changes["metallic"] = float(body.metallic)
    return replace(m, **changes)


# CIE 1931 colour matching functions, the multi-lobe Gaussian fit of Wyman, Sloan and Shirley
# (JCGT 2013): (weight, mean nm, sigma below, sigma above) per lobe.
_CMF = {
    "x": ((1.056, 599.8, 37.9, 31.0), (0.362, 442.0, 16.0, 26.7), (-0.065, 501.1, 20.4, 26.2)),
    "y": ((0.821, 568.8, 46.9, 40.5), (0.286, 530.9, 16.3, 31.1)),
    "z": ((1.217, 437.0, 11.8, 36.0), (0.681, 459.0, 26.0, 13.8)),
}
_XYZ_TO_LINEAR_SRGB = np.array(
    [[3.2404542, -1.5371385, -0.4985314], [-0.9692660, 1.8760108, 0.0415560],
     [0.0556434, -0.2040259, 1.0572252]]
)  # fmt: skip


def kelvin_rgb(kelvin: float) -> tuple[float, float, float]:
    """Linear-sRGB colour of a blackbody at `kelvin` (Planck's law integrated against the CIE
    1931 observer over 380-780 nm), scaled so that its largest channel is 1: about
    (1, 0.27, 0.01) at 2000 K, (1, 0.66, 0.38) at 4000 K, white near 6500 K and (0.53, 0.64, 1) at
    12000 K."""
    lam = np.arange(380.0, 781.0, 1.0)
    with np.errstate(over="ignore"):
        planck = lam**-5.0 / np.expm1(1.4388e7 / (lam * float(kelvin)))
    xyz = []
    for lobes in _CMF.values():
        cmf = np.zeros_like(lam)
        for w, mu, s_lo, s_hi in lobes:
            s = np.where(lam < mu, s_lo, s_hi)
            cmf += w * np.exp(-0.5 * ((lam - mu) / s) ** 2)
        xyz.append(float(np.sum(planck * cmf)))
    rgb = np.clip(_XYZ_TO_LINEAR_SRGB @ np.array(xyz), 0.0, None)
    rgb = rgb / rgb.max()
    return tuple(float(x) for x in rgb)


def backdrop_uv(image_size: tuple[int, int], aspect: float, spec: BackdropSpec):
    """(u0, v0, u1, v1): the crop of a (width, height) photo with the plane's aspect ratio
    (width / height) that `spec` selects, in Blender UV (v up; the crop's offset y counts from
    the photo's top)."""
    w, h = image_size
    cw = min(1.0, aspect * h / w)  # the largest crop of that aspect, as shares of the photo
    ch = cw * w / (aspect * h)
    cw, ch = cw * spec.zoom, ch * spec.zoom
    u0 = (1.0 - cw) * spec.offset[0]
    top = (1.0 - ch) * spec.offset[1]
    return u0, 1.0 - top - ch, u0 + cw, 1.0 - top
