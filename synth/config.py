"""Typed configuration of `c2f synth`: dataclasses with documented fields, YAML presets in
configs/synth/, command-line overrides, validation before any rendering.

Presets load into `SynthConfig` through the strict loader of posecore.config (unknown keys and
wrong types are errors naming the key); the resolved config is saved as plain data in
dataset.json beside the output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from posecore.camera import MAX_IMAGE_SIDE
from posecore.config import ConfigError, from_plain, option, read_yaml
from posecore.config import to_plain as _to_plain
from posecore.levels import DEFAULT_LEVEL_BINS
from posecore.pascal3d import PASCAL3D_CATEGORIES, default_symmetry
from synth.assets import backdrop_images, user_hdris

#: the most camera views of one scene (views_per_scene): each view adds a silhouette pass per
#: object and a label pass to the scene's worker
MAX_VIEWS_PER_SCENE = 100

# The 12 categories the built-in shape generators provide: posecore.pascal3d.PASCAL3D_CATEGORIES.


@dataclass
class OcclusionConfig:
    """Occlusion control of target objects."""

    level: Literal["0", "1", "2", "3", "mixed", "none", "ladder"] = option(
        "mixed",
        "requested level: 0-3, mixed (the quotas below), none (uncontrolled: occluders at "
        "random, occlusion only measured) or ladder (one image per level of `levels`, all "
        "else fixed)",
    )
    levels: list[int] = option(
        [0, 1, 2, 3],
        "for level ladder: the level of each image of a scene (image im_id = index); the "
        "targets, camera, lights, world and Cycles seed are the same in all",
    )
    bins: dict[int, tuple[float, float]] = option(
        dict(DEFAULT_LEVEL_BINS), "level -> [lo, hi) occlusion-ratio bin (posecore.levels)"
    )
    quotas: dict[int, float] = option(
        {0: 0.25, 1: 0.25, 2: 0.25, 3: 0.25}, "level -> share of targets, for level mixed"
    )
    max_tries: int = option(8, "exact label passes allowed per scene before it is dropped")
    occluders_per_target: tuple[int, int] = option(
        (1, 2), "occluding objects added per occluded target: [min, max]"
    )
    category_occluder_share: float = option(
        0.5, "share of occluders that are procedural category shapes (rest: generic shapes)"
    )
    same_category_share: float = option(
        0.0,
        "share of occluders that are instances of the target's own category (a car hiding a "
        "car: the multi-object case), kept at scale 1 and labelled as targets (role target, "
        "no requested level) when at least `same_category_min_visible` of them is visible",
    )
    same_category_min_visible: float = option(
        0.3, "visible share of a same-category occluder's silhouette that makes it a target"
    )


@dataclass
class DropConfig:
    """Dropped layouts (layout: drop): Blender's rigid-body simulation (synth/drop.py,
    synth/blender/physics.py)."""

    levels: Literal["search", "measured"] = option(
        "search",
        "search: the occluders are dropped again (a new seeded drop, their spread about the "
        "camera-target rays and their sizes adapted) until every target measures its "
        "requested level, at most max_drops drops per layout; measured: one settled drop, "
        "every target's level only measured (occluders per target as with occlusion.level "
        "none, whatever occlusion.level says)",
    )
    max_drops: int = option(
        12, "drops tried per layout (new seeds) before the layout is given up (and retried)"
    )
    settle_s: float = option(
        6.0,
        "simulated seconds a drop may take to come to rest; a drop still moving then is "
        "retried with a new drop",
    )
    rest_speed: float = option(
        0.01,
        "at rest: every object's fastest point (its origin's speed plus its turn rate times "
        "its bounding radius) below this many m/s over the last 6 frames (0.25 s)",
    )
    height: tuple[float, float] = option(
        (0.1, 0.6),
        "drop height range: the gap each object falls before it meets the ground or the "
        "objects released below it, in units of its bounding radius",
    )
    tilt_deg: float = option(
        20.0,
        "largest tilt at release of upright shapes (targets, distractors, category "
        "occluders) about a random horizontal axis, degrees; generic occluders are released "
        "at any turn",
    )


@dataclass
class SynthConfig:
    """Everything that determines a synthetic dataset (with the seed and the scene index)."""

    name: str = option("c2f-synth", "dataset name written to dataset.json")
    resolution: tuple[int, int] = option((640, 480), "image width and height in pixels")
    samples: int = option(16, "Cycles samples per pixel of the RGB pass")
    denoise: bool | float = option(
        False,
        "OIDN denoising of the RGB pass (about +2.3 s at 16 spp, VGA): true, false, or the "
        "share of scenes denoised (each scene drawn from a stream of its own, so the other "
        "draws and the labels stay those of the same seed; the levels of a ladder share one)",
    )
    categories: list[str] = option(["car"], "categories of target objects")
    layout: Literal["physical", "stress", "drop"] = option(
        "physical",
        "physical: every object stands on the ground in a resting pose (category shapes "
        "upright, generic ones on a stable face), occluders on the ground between camera and "
        "target, no two meshes interpenetrating; stress: occluders float on the camera ray at "
        "any turn (easier to reach high levels); drop: targets, distractors and occluders "
        "are dropped onto the ground and left to settle by Blender's rigid-body simulation "
        "(convex-hull shapes; objects may lean and stack; the settled poses are the labels; "
        "see `drop`); not with occlusion.level ladder",
    )
    meshes: str | None = option(
        None,
        "folder of user meshes (<root>/<category>/*.obj|ply|glb|off); a category without a "
        "folder there gets its built-in shapes (one notice line); null: built-in shapes",
    )
    mesh_settings: dict[str, dict[str, Any]] = option(
        {},
        "per-category axes and scale of user meshes: {category: {up_axis: +y, front_axis: +z, "
        "scale: 1.0, target_size: 4.5}} (synth.objects.MeshSettings fields)",
    )
    symmetry: dict[str, Literal["none", "z2", "zinf"]] = option(
        {},
        "per-category symmetry about the object's up axis, written to dataset.json and so "
        "scored modulo by c2f eval: {bottle: none} (none, z2: the same turned by pi, zinf: by "
        "any angle); a category not named gets posecore.pascal3d.CATEGORY_SYMMETRY's "
        "(bottle zinf, the others none)",
    )
    instances_per_category: int = option(
        8,
        "instances per category in the dataset's model pool (built-in shapes, also of a "
        "category without a folder under `meshes`)",
    )
    occluder_categories: list[str] = option(
        ["bicycle", "bottle", "chair", "sofa", "tvmonitor"],
        "built-in categories used only as occluders (2 instances each in the pool)",
    )
    targets_per_scene: tuple[int, int] = option((1, 3), "target objects per scene: [min, max]")
    target_size_ratio: float | None = option(
        None,
        "largest ratio of bounding radii among the targets of one scene (built-in shapes are "
        "at real-world scale and one scene's targets share one camera distance): the first "
        "target is drawn as before, each next one's category among those with an instance "
        "keeping the scene's ratio within this, then such an instance; null: any sizes (as "
        "before)",
    )
    distractors: tuple[int, int] = option(
        (0, 0),
        "free distractor objects per scene, [min, max]: generic and occluder-category shapes "
        "standing (physical) or floating (stress) behind the targets, labelled role distractor",
    )
    fov_deg: tuple[float, float] = option(
        (40.0, 60.0),
        "horizontal field of view range, degrees (fx = W / 2 / tan(fov / 2)); a wide range such "
        "as [25, 75] varies the focal length (values in [1, 170))",
    )
    elevation_deg: tuple[float, float] = option(
        (5.0, 45.0),
        "camera elevation above the targets' horizon, degrees; the template's lower bound "
        "applies to a non-negative minimum, a negative one goes below the horizon (a camera "
        "looking up at the targets, kept at least 0.1 m above the ground: far cameras cannot "
        "go far below)",
    )
    roll_deg: tuple[float, float] = option(
        (0.0, 0.0),
        "in-plane camera roll about the optical axis, degrees: [min, max] of its magnitude, "
        "the sign drawn at random ([0, 0]: upright cameras); labels and theta stay exact",
    )
    principal_offset: float = option(
        0.0,
        "principal point offset: cx and cy drawn within +- this share of the image width and "
        "height from the centre (0: centred; K keeps square pixels and no skew)",
    )
    apparent_size: tuple[float, float] = option(
        (0.25, 0.5), "apparent size of each target: bounding-sphere diameter / image width"
    )
    template: str = option(
        "studio", "scene template: studio, room or a .blend following blender_scenes/README.md"
    )
    textures: str | None = option(
        None, "texture folder (DTD layout images/<class>/*.jpg, or any folder); null: built-in"
    )
    body_color: Literal["scene", "palette", "any"] = option(
        "scene",
        "colour of a target's body (its paint parts, or its first part; occluders keep the slot "
        "materials): scene (the scene's random slot material, as before: a plain colour, image "
        "texture or noise of any hue), palette (the family's paint colours, "
        "synth/shapes/palette.py), any (uniform hue, saturation in [0, 1], value in [0.05, 1])",
    )
    body_texture_p: float | None = option(
        None,
        "probability that a target body is an image texture from `textures` (DTD folder or "
        "built-in) instead of a plain colour; null: the slot material's own mix (as before)",
    )
    part_colors_p: float = option(
        1.0,
        "probability that a target's glass, tyres, lamps and trim keep their own materials; "
        "otherwise every part takes the body material (1: always, as before)",
    )
    body_roughness: tuple[float, float] | None = option(
        None, "target body roughness range [min, max]; null: the slot's, capped at 0.5 (as before)"
    )
    body_metallic: tuple[float, float] | None = option(
        None, "target body metalness range [min, max]; null: the slot's (as before)"
    )
    car_variants: list[str] = option(
        ["sedan", "hatchback", "coupe", "suv", "pickup"],
        "sub-types of the built-in cars, one drawn uniformly per pool instance: sedan, "
        "hatchback, coupe, suv, pickup, van, sports (the default five, in any order, keep the "
        "shapes' own draw: pools as before)",
    )
    lights: tuple[int, int] = option((1, 3), "random point/area lights added: [min, max]")
    light_kelvin: tuple[float, float] | None = option(
        None,
        "colour temperature range of the lights, kelvin (blackbody colour); null: warm whites "
        "as before",
    )
    light_strength: tuple[float, float] = option(
        (1.0, 1.0), "factor range on each light's power ([1, 1]: as before)"
    )
    world_strength: tuple[float, float] = option((0.4, 1.5), "world (HDRI) strength range")
    hdris: str | None = option(
        None, "folder of .exr/.hdr HDRIs drawn from besides bpy's 8 bundled ones; null: those 8"
    )
    backdrops: str | None = option(
        None,
        "photos behind the scene (a camera-facing plane behind the objects, seen by camera rays "
        "only; background in the labels): builtin (scikit-image's photos) or a folder of "
        ".jpg/.png; null: none",
    )
    backdrop_subset: Literal["all", "train", "test"] = option(
        "all",
        "which backdrops: all, or one of two disjoint halves (built-in: fixed lists in "
        "synth.assets.BUILTIN_BACKDROPS; a folder: by a hash of each file name)",
    )
    backdrop_p: float = option(1.0, "probability that a scene shows a backdrop (with backdrops)")
    occlusion: OcclusionConfig = option(OcclusionConfig(), "occlusion control of targets")
    drop: DropConfig = option(DropConfig(), "dropped layouts (layout: drop)")
    views_per_scene: int = option(
        1,
        "camera views of each arranged scene (BOP-PBR style): images im_id 0..N-1 of one "
        "scene folder, same objects, world poses, lights and materials, each camera drawn by "
        "the camera rules (distance, elevation, roll, looking at the targets); requested "
        "occlusion levels hold in view 0, the others' are measured (docs/design.md); not with "
        "occlusion.level ladder",
    )
    restart_every: int = option(
        20, "scenes rendered by one worker process before it is replaced (flat memory)"
    )
    truncation_margin: float = option(
        0.5, "margin of the expanded canvas that measures truncation, as a share of each side"
    )
    image_format: Literal["png", "jpg"] = option("png", "image format of the RGB files")
    label_maps: list[Literal["nocs", "normal"]] = option(
        [],
        "extra per-pixel label maps written beside depth as float32 EXRs, from one more "
        "exact label pass per image: nocs (targets' points in their category cuboid's "
        "normalised frame, nocs/<im_id>.exr) and normal (camera-frame unit surface normals, "
        "normal/<im_id>.exr); [] (the default): none, no extra cost",
    )


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> SynthConfig:
    """Load a YAML preset (or the defaults when path is None), apply overrides, validate."""
    data: dict[str, Any] = {} if path is None else read_yaml(path)
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key.startswith(("occlusion.", "drop.")):
            section, sub = key.split(".", 1)
            data.setdefault(section, {})[sub] = value
        else:
            data[key] = value
    occlusion = data.get("occlusion")
    if isinstance(occlusion, dict) and isinstance(occlusion.get("level"), int):
        occlusion["level"] = str(occlusion["level"])  # `level: 0` in YAML means "0"
    cfg = from_plain(SynthConfig, data, str(path) if path else "config")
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
    if int(W) != W or int(H) != H or not (8 <= W <= MAX_IMAGE_SIDE and 8 <= H <= MAX_IMAGE_SIDE):
        got = list(cfg.resolution)
        raise ConfigError(f"resolution: expected integers >= 8 and <= {MAX_IMAGE_SIDE}, got {got}")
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
    # An override for a category the dataset does not hold is a typo, not a no-op.
    stray = sorted(set(cfg.symmetry) - set(cfg.categories) - set(cfg.occluder_categories))
    if stray:
        raise ConfigError(
            f"symmetry: expected categories of this dataset (categories or "
            f"occluder_categories: {sorted(set(cfg.categories) | set(cfg.occluder_categories))}), "
            f"got {stray}"
        )
    if cfg.textures is not None and not Path(cfg.textures).is_dir():
        raise ConfigError(f"textures: folder not found: {cfg.textures}")
    if cfg.instances_per_category < 1:
        raise ConfigError(
            f"instances_per_category: expected >= 1, got {cfg.instances_per_category}"
        )
    pair("targets_per_scene", cfg.targets_per_scene, lo=1, integer=True)
    ratio = cfg.target_size_ratio
    if ratio is not None and (isinstance(ratio, bool) or not 1.0 <= ratio < math.inf):
        raise ConfigError(f"target_size_ratio: expected null or a finite ratio >= 1, got {ratio!r}")
    pair("fov_deg", cfg.fov_deg, lo=1.0)
    if cfg.fov_deg[1] >= 170:
        raise ConfigError(f"fov_deg: expected values < 170, got {list(cfg.fov_deg)}")
    pair("elevation_deg", cfg.elevation_deg, lo=-89.0)
    if cfg.elevation_deg[1] > 89:
        raise ConfigError(f"elevation_deg: expected values <= 89, got {list(cfg.elevation_deg)}")
    pair("apparent_size", cfg.apparent_size, lo=0.01)
    pair("roll_deg", cfg.roll_deg, lo=0.0)
    if cfg.roll_deg[1] > 180:
        raise ConfigError(f"roll_deg: expected magnitudes <= 180, got {list(cfg.roll_deg)}")
    if not 0.0 <= cfg.principal_offset <= 0.25:
        raise ConfigError(
            f"principal_offset: expected a share in [0, 0.25], got {cfg.principal_offset}"
        )
    if not isinstance(cfg.denoise, bool) and not 0.0 <= cfg.denoise <= 1.0:
        raise ConfigError(f"denoise: expected true, false or a share in [0, 1], got {cfg.denoise}")
    for name in ("body_texture_p", "part_colors_p", "backdrop_p"):
        value = getattr(cfg, name)
        if value is not None and not 0.0 <= value <= 1.0:
            raise ConfigError(f"{name}: expected a probability in [0, 1], got {value}")
    for name in ("body_roughness", "body_metallic"):
        value = getattr(cfg, name)
        if value is not None:
            pair(name, value, lo=0.0)
            if value[1] > 1:
                raise ConfigError(f"{name}: expected values in [0, 1], got {list(value)}")
    from synth.shapes.car import CAR_VARIANTS

    unknown = [v for v in cfg.car_variants if v not in CAR_VARIANTS]
    if unknown or not cfg.car_variants:
        raise ConfigError(
            f"car_variants: expected one or more of {list(CAR_VARIANTS)}, "
            f"got {list(cfg.car_variants)}"
        )
    pair("lights", cfg.lights, lo=0, integer=True)
    if cfg.light_kelvin is not None:
        pair("light_kelvin", cfg.light_kelvin, lo=1000.0)
        if cfg.light_kelvin[1] > 40000:
            raise ConfigError(
                f"light_kelvin: expected values in [1000, 40000], got {list(cfg.light_kelvin)}"
            )
    pair("light_strength", cfg.light_strength, lo=0.0)
    pair("world_strength", cfg.world_strength, lo=0.0)
    if cfg.hdris is not None:
        if not Path(cfg.hdris).is_dir():
            raise ConfigError(f"hdris: folder not found: {cfg.hdris}")
        if not user_hdris(cfg.hdris):
            raise ConfigError(f"hdris: no .exr or .hdr file in {cfg.hdris}")
    if cfg.backdrops is not None and cfg.backdrops != "builtin":
        if not Path(cfg.backdrops).is_dir():
            raise ConfigError(
                f"backdrops: expected builtin or a folder, not found: {cfg.backdrops}"
            )
        if not backdrop_images(cfg.backdrops, cfg.backdrop_subset):
            raise ConfigError(
                f"backdrops: no .jpg, .jpeg or .png image in {cfg.backdrops} "
                f"(backdrop_subset {cfg.backdrop_subset})"
            )
    if len(set(cfg.label_maps)) != len(cfg.label_maps):
        raise ConfigError(f"label_maps: expected distinct names, got {list(cfg.label_maps)}")
    views = cfg.views_per_scene
    if isinstance(views, bool) or int(views) != views or not 1 <= views <= MAX_VIEWS_PER_SCENE:
        raise ConfigError(
            f"views_per_scene: expected an integer in [1, {MAX_VIEWS_PER_SCENE}], got {views!r}"
        )
    if views > 1 and cfg.occlusion.level == "ladder":
        raise ConfigError(
            f"views_per_scene: {views} with occlusion.level ladder is not supported (a ladder's "
            "images share one camera); use views_per_scene 1 or another occlusion.level"
        )
    _validate_drop(cfg)
    if cfg.restart_every < 1:
        raise ConfigError(f"restart_every: expected >= 1, got {cfg.restart_every}")
    if not 0 <= cfg.truncation_margin <= 2:
        raise ConfigError(f"truncation_margin: expected [0, 2], got {cfg.truncation_margin}")
    occ = cfg.occlusion
    for lvl, b in occ.bins.items():
        if lvl not in (0, 1, 2, 3) or len(b) != 2 or not (0.0 <= b[0] < b[1] <= 1.0):
            raise ConfigError(
                f"occlusion.bins[{lvl}]: expected a level 0-3 with 0 <= lo < hi <= 1, got {b}"
            )
    if occ.level == "ladder" and (
        not occ.levels
        or any(lvl not in occ.bins for lvl in occ.levels)
        or len(set(occ.levels)) != len(occ.levels)
    ):
        raise ConfigError(
            f"occlusion.levels: expected distinct levels with bins in occlusion.bins, "
            f"got {occ.levels}"
        )
    if occ.level not in ("mixed", "none", "ladder") and int(occ.level) not in occ.bins:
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
    pair("distractors", cfg.distractors, lo=0, integer=True)
    for key in ("same_category_share", "same_category_min_visible"):
        if not 0.0 <= getattr(occ, key) <= 1.0:
            raise ConfigError(
                f"occlusion.{key}: expected a share in [0, 1], got {getattr(occ, key)}"
            )
    if not 0.0 <= occ.category_occluder_share <= 1.0:
        raise ConfigError("occlusion.category_occluder_share: expected a share in [0, 1]")


def _validate_drop(cfg: SynthConfig) -> None:
    """ConfigError for an impossible `drop` setting or one refused with layout drop."""
    d = cfg.drop
    if isinstance(d.max_drops, bool) or int(d.max_drops) != d.max_drops or d.max_drops < 1:
        raise ConfigError(f"drop.max_drops: expected an integer >= 1, got {d.max_drops!r}")
    if not 0.5 <= d.settle_s <= 60.0:
        raise ConfigError(f"drop.settle_s: expected seconds in [0.5, 60], got {d.settle_s}")
    if not 0.0 < d.rest_speed <= 1.0:
        raise ConfigError(f"drop.rest_speed: expected m/s in (0, 1], got {d.rest_speed}")
    lo, hi = d.height
    if len(d.height) != 2 or lo > hi or lo < 0.0 or hi > 10.0:
        raise ConfigError(
            f"drop.height: expected [min, max] with 0 <= min <= max <= 10, got {list(d.height)}"
        )
    if not 0.0 <= d.tilt_deg <= 180.0:
        raise ConfigError(f"drop.tilt_deg: expected degrees in [0, 180], got {d.tilt_deg}")
    if cfg.layout == "drop" and cfg.occlusion.level == "ladder":
        raise ConfigError(
            "layout: drop with occlusion.level ladder is not supported (a ladder's images "
            "differ only in their occluders, and dropped occluders move the targets); use "
            "another occlusion.level or layout"
        )


def category_symmetry(cfg: SynthConfig, category: str) -> str:
    """The symmetry dataset.json gets for `category`: the config's `symmetry` entry, else
    posecore.pascal3d.default_symmetry (bottle zinf, the others none)."""
    return cfg.symmetry.get(category, default_symmetry(category))


def to_plain(cfg: SynthConfig) -> dict[str, Any]:
    """The config as plain JSON/YAML data (tuples -> lists, int keys -> str)."""
    return _to_plain(cfg)


def recorded_config(plain: dict[str, Any]) -> dict[str, Any] | None:
    """A config recorded in a dataset.json, as `to_plain` would write it today: keys added
    since (e.g. the domain randomisation) take their defaults, which give the scenes of
    before. None when it no longer loads (a key since removed, a value now refused)."""
    try:
        return to_plain(from_plain(SynthConfig, plain, "dataset.json generator.config"))
    except ConfigError:
        return None
