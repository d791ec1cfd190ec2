"""Scene templates: a .blend environment plus a JSON sidecar read without bpy.

blender_scenes/<name>.blend holds the environment (ground, backdrop or walls, no camera, no
objects); blender_scenes/<name>.json declares where targets may stand and the camera ranges:

    {"placement": {"center": [x, y], "half_extent": [hx, hy]},   # metres, on the ground z = 0
     "camera": {"elevation_deg": [lo, hi], "max_distance": m},
     "surfaces": ["ground", ...]}                                 # objects given random materials

The camera's elevation range is the config's intersected with the template's, except that a
negative config minimum (below the targets' horizon) replaces the template's lower bound; the
sampler then keeps the camera above the ground (synth.sampler.MIN_CAMERA_HEIGHT).

The .blend carries the same values as custom properties (written by build_templates.py) so a
user editing it in Blender sees them. A user template is a path to a .blend with its sidecar.

The sidecar names no file: its values are numbers and Blender object names, and nothing in it
is opened as a path (only the .blend given and the sidecar beside it are read). A key that
names a file must be opened through `datasets.importers.common.inside(blend.parent, value)`,
so that it stays inside the template's folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

TEMPLATE_DIR = Path(__file__).resolve().parents[1] / "blender_scenes"
BUILTIN_TEMPLATES = ("studio", "room")


@dataclass(frozen=True)
class TemplateInfo:
    name: str
    blend_path: str
    placement_center: tuple[float, float]
    placement_half_extent: tuple[float, float]
    elevation_deg: tuple[float, float]
    max_distance: float
    surfaces: tuple[str, ...]


def load_template(name_or_path: str) -> TemplateInfo:
    """Resolve a built-in template name or a user .blend path and read its sidecar JSON."""
    if name_or_path in BUILTIN_TEMPLATES:
        blend = TEMPLATE_DIR / f"{name_or_path}.blend"
    else:
        blend = Path(name_or_path)
        if blend.suffix != ".blend":
            raise ValueError(
                f"template: expected one of {BUILTIN_TEMPLATES} or a .blend path, "
                f"got {name_or_path!r}"
            )
    sidecar = blend.with_suffix(".json")
    if not blend.is_file():
        raise ValueError(f"template: file not found: {blend}")
    if not sidecar.is_file():
        raise ValueError(f"template: sidecar not found: {sidecar} (see blender_scenes/README.md)")
    try:
        data = json.loads(sidecar.read_text())
        placement, camera = data["placement"], data["camera"]
        return TemplateInfo(
            name=blend.stem,
            blend_path=str(blend),
            placement_center=tuple(float(x) for x in placement["center"]),
            placement_half_extent=tuple(float(x) for x in placement["half_extent"]),
            elevation_deg=tuple(float(x) for x in camera["elevation_deg"]),
            max_distance=float(camera["max_distance"]),
            surfaces=tuple(data.get("surfaces", [])),
        )
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"{sidecar}: malformed template sidecar ({exc!r})") from None
