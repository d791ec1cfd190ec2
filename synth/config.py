"""Typed configuration of `c2f synth`: dataclasses with documented fields, YAML presets in
configs/synth/, command-line overrides, validation before any rendering.

Presets load into `SynthConfig` (unknown keys are errors); the resolved config is saved as plain
data in dataset.json beside the output.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from posecore.levels import DEFAULT_LEVEL_BINS
from posecore.pascal3d import PASCAL3D_CATEGORIES

# The 12 categories the built-in shape generators provide: posecore.pascal3d.PASCAL3D_CATEGORIES.


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field, expected and actual."""


@dataclass
class OcclusionConfig:
    """Occlusion control of target objects."""

    #: requested level: "0", "1", "2", "3", "mixed" (quotas below) or "none" (uncontrolled:
    #: occluders are placed at random and occlusion is only measured).
    level: str = "mixed"
    #: level -> [lo, hi) occlusion-ratio bin.
    bins: dict[int, tuple[float, float]] = field(default_factory=lambda: dict(DEFAULT_LEVEL_BINS))
    #: level -> share of targets, for level "mixed".
    quotas: dict[int, float] = field(default_factory=lambda: {0: 0.25, 1: 0.25, 2: 0.25, 3: 0.25})
    #: exact label passes allowed per scene before it is dropped (and counted).
    max_tries: int = 8
    #: occluding objects added per occluded target: [min, max].
    occluders_per_target: tuple[int, int] = (1, 2)
    #: share of occluders that are procedural category shapes (the rest generic textured shapes).
    category_occluder_share: float = 0.5


@dataclass
class SynthConfig:
    """Everything that determines a synthetic dataset (with the seed and the scene index)."""

    #: dataset name written to dataset.json.
    name: str = "c2f-synth"
    #: image width and height in pixels.
    resolution: tuple[int, int] = (640, 480)
    #: Cycles samples per pixel of the RGB pass.
    samples: int = 16
    #: OIDN denoising of the RGB pass (about +2.3 s at 16 spp, 640 x 480).
    denoise: bool = False
    #: categories of target objects.
    categories: list[str] = field(default_factory=lambda: ["car"])
    #: folder of user meshes (<root>/<category>/*.obj|ply|glb|off); None = built-in shapes.
    meshes: str | None = None
    #: per-category axes and scale of user meshes: {category: {up_axis: "+y", front_axis:
    #: "+z", scale: 1.0, target_size: 4.5}} (synth.objects.MeshSettings fields).
    mesh_settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: instances per category in the dataset's model pool (built-in shapes only).
    instances_per_category: int = 8
    #: built-in categories used only as occluders (2 instances each in the pool).
    occluder_categories: list[str] = field(
        default_factory=lambda: ["bicycle", "bottle", "chair", "sofa", "tvmonitor"]
    )
    #: target objects per scene: [min, max].
    targets_per_scene: tuple[int, int] = (1, 3)
    #: horizontal field of view range in degrees (focal follows: fx = W / 2 / tan(fov / 2)).
    fov_deg: tuple[float, float] = (40.0, 60.0)
    #: camera elevation above the ground plane, degrees.
    elevation_deg: tuple[float, float] = (5.0, 45.0)
    #: apparent size of each target: its bounding-sphere diameter over the image width.
    apparent_size: tuple[float, float] = (0.25, 0.5)
    #: scene template: "studio", "room" or a path to a .blend following blender_scenes/README.md.
    template: str = "studio"
    #: texture folder (DTD layout images/<class>/*.jpg, or any folder); None = built-in set.
    textures: str | None = None
    #: random point/area lights added to the world light: [min, max].
    lights: tuple[int, int] = (1, 3)
    #: world (HDRI) strength range.
    world_strength: tuple[float, float] = (0.4, 1.5)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    #: scenes rendered by one worker process before it is replaced (flat memory).
    restart_every: int = 20
    #: margin of the expanded canvas used to measure truncation, as a share of each side.
    truncation_margin: float = 0.5
    #: image format of the RGB files: "png" or "jpg".
    image_format: str = "png"


_TUPLE_FIELDS_INT = {"resolution", "targets_per_scene", "lights"}


def _coerce(cls, data: dict[str, Any], where: str):
    """Build dataclass `cls` from a plain dict, checking keys and coercing tuples."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {unknown}; known: {sorted(names)}")
    kwargs = {}
    for key, value in data.items():
        if key == "occlusion":
            value = _coerce(OcclusionConfig, value, f"{where}.occlusion")
        elif key == "mesh_settings":
            if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
                raise ConfigError(f"{where}.mesh_settings: expected {{category: {{field: value}}}}")
        elif key in ("bins", "quotas"):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}.{key}: expected a mapping level -> value")
            value = {int(k): (tuple(float(x) for x in v) if key == "bins" else float(v))
                     for k, v in value.items()}  # fmt: skip
        elif isinstance(value, list) and key not in ("categories", "occluder_categories"):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> SynthConfig:
    """Load a YAML preset (or the defaults when path is None), apply overrides, validate."""
    data: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"--config: file not found: {path}")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key.startswith("occlusion."):
            data.setdefault("occlusion", {})[key.split(".", 1)[1]] = value
        else:
            data[key] = value
    cfg = _coerce(SynthConfig, data, str(path) if path else "config")
    validate(cfg)
    return cfg


def validate(cfg: SynthConfig) -> None:
    """Raise ConfigError naming the first impossible setting (before any rendering)."""

    def pair(name, value, lo=None, integer=False):
        if len(value) != 2 or value[0] > value[1]:
            raise ConfigError(f"{name}: expected [min, max] with min <= max, got {list(value)}")
        for v in value:
            if integer and int(v) != v:
                raise ConfigError(f"{name}: expected integers, got {list(value)}")
            if lo is not None and v < lo:
                raise ConfigError(f"{name}: expected values >= {lo}, got {list(value)}")

    W, H = cfg.resolution
    if int(W) != W or int(H) != H or W < 8 or H < 8:
        raise ConfigError(f"resolution: expected integers >= 8, got {list(cfg.resolution)}")
    if int(cfg.samples) != cfg.samples or cfg.samples < 1:
        raise ConfigError(f"samples: expected an integer >= 1, got {cfg.samples!r}")
    if not cfg.categories:
        raise ConfigError("categories: expected at least one category, got none")
    if cfg.meshes is None:
        unknown = [c for c in cfg.categories if c not in PASCAL3D_CATEGORIES]
        if unknown:
            raise ConfigError(
                f"categories: unknown {unknown} (built-in shapes: {list(PASCAL3D_CATEGORIES)}; "
                "pass meshes: DIR for others)"
            )
    elif not Path(cfg.meshes).is_dir():
        raise ConfigError(f"meshes: folder not found: {cfg.meshes}")
    unknown = [c for c in cfg.occluder_categories if c not in PASCAL3D_CATEGORIES]
    if unknown:
        raise ConfigError(f"occluder_categories: unknown {unknown}")
    if cfg.textures is not None and not Path(cfg.textures).is_dir():
        raise ConfigError(f"textures: folder not found: {cfg.textures}")
    if cfg.instances_per_category < 1:
        raise ConfigError(
            f"instances_per_category: expected >= 1, got {cfg.instances_per_category}"
        )
    pair("targets_per_scene", cfg.targets_per_scene, lo=1, integer=True)
    pair("fov_deg", cfg.fov_deg, lo=1.0)
    if cfg.fov_deg[1] >= 170:
        raise ConfigError(f"fov_deg: expected values < 170, got {list(cfg.fov_deg)}")
    pair("elevation_deg", cfg.elevation_deg, lo=-89.0)
    if cfg.elevation_deg[1] > 89:
        raise ConfigError(f"elevation_deg: expected values <= 89, got {list(cfg.elevation_deg)}")
    pair("apparent_size", cfg.apparent_size, lo=0.01)
    pair("lights", cfg.lights, lo=0, integer=True)
    pair("world_strength", cfg.world_strength, lo=0.0)
    if cfg.restart_every < 1:
        raise ConfigError(f"restart_every: expected >= 1, got {cfg.restart_every}")
    if cfg.image_format not in ("png", "jpg"):
        raise ConfigError(f"image_format: expected 'png' or 'jpg', got {cfg.image_format!r}")
    if not 0 <= cfg.truncation_margin <= 2:
        raise ConfigError(f"truncation_margin: expected [0, 2], got {cfg.truncation_margin}")
    occ = cfg.occlusion
    if occ.level not in ("0", "1", "2", "3", "mixed", "none"):
        raise ConfigError(f"occlusion.level: expected 0, 1, 2, 3, mixed or none, got {occ.level!r}")
    for lvl, b in occ.bins.items():
        if lvl not in (0, 1, 2, 3) or len(b) != 2 or not (0.0 <= b[0] < b[1] <= 1.0):
            raise ConfigError(
                f"occlusion.bins[{lvl}]: expected a level 0-3 with 0 <= lo < hi <= 1, got {b}"
            )
    if occ.level not in ("mixed", "none") and int(occ.level) not in occ.bins:
        raise ConfigError(f"occlusion.level: {occ.level} has no bin in occlusion.bins")
    if occ.level == "mixed":
        if any(k not in occ.bins for k in occ.quotas) or not math.isclose(
            sum(occ.quotas.values()), 1.0, abs_tol=1e-6
        ):
            raise ConfigError(
                f"occlusion.quotas: expected levels with bins and shares summing to 1, "
                f"got {occ.quotas}"
            )
        if any(v < 0 for v in occ.quotas.values()):
            raise ConfigError(f"occlusion.quotas: expected shares >= 0, got {occ.quotas}")
    if occ.max_tries < 1:
        raise ConfigError(f"occlusion.max_tries: expected >= 1, got {occ.max_tries}")
    pair("occlusion.occluders_per_target", occ.occluders_per_target, lo=1, integer=True)
    if not 0.0 <= occ.category_occluder_share <= 1.0:
        raise ConfigError("occlusion.category_occluder_share: expected a share in [0, 1]")


def to_plain(cfg: SynthConfig) -> dict[str, Any]:
    """The config as plain JSON/YAML data (tuples -> lists, int keys -> str)."""

    def conv(v):
        if isinstance(v, dict):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        return v

    return conv(dataclasses.asdict(cfg))
