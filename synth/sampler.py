"""Seeded scene sampling: (config, model pool, template, base seed, scene index, attempt) ->
SceneSpec. bpy-free; every scene can be regenerated alone from its seed.

Random streams: the layout's (targets, camera, lights, world, materials) and one per occluder
set (`_occluders`: per target and requested level), so the levels of one seed differ only in
their occluders; an occlusion ladder (`ladder_levels`) is a scene with one occluder set per
image.

Layout: the targets stand on the ground (z = 0) side by side across the camera's view (so
that they rarely hide each other unless asked to), each turned to a random yaw; the camera looks at
the group from a random azimuth and an elevation within the config's and the template's range,
at the distance that gives the requested apparent size. Built-in shapes are at real-world
scale, so targets of different categories keep their true relative sizes (a bottle beside a
sofa: a tenth of its bounding radius); `target_size_ratio` keeps one scene's targets within a
ratio of radii so that none renders a few pixels tall. Occluders aimed at a target start on
the ray from the camera to it; their final offsets are searched by the renderer
(synth.occluder_placement) to reach the target's occlusion level.

Domain randomisation (docs/config.md: roll_deg, principal_offset, body_*, part_colors_p,
light_kelvin, light_strength, hdris, backdrops) draws from streams of its own, one per aspect
(`aspect_rng`: camera, body per target, light per light, backdrop), never from the layout's
stream: with those options at their defaults a scene is what it was before they existed, and
changing one option changes only its aspect of the scene. The camera (`camera_intrinsics`,
`roll_camera`, `fit_distance`) is the one implementation every split uses.
"""

from __future__ import annotations

import math
import zlib

import numpy as np

from posecore import se3
from synth.assets import BUILTIN_BACKDROPS, backdrop_images, bundled_hdris, user_hdris
from synth.config import SynthConfig
from synth.materials import kelvin_rgb
from synth.occluder_placement import footprint_radius, rest_rotations
from synth.pool import GENERIC_CATEGORY, ModelPool, PoolEntry, build_mesh
from synth.spec import (
    BackdropSpec,
    BodySpec,
    DropSpec,
    LightSpec,
    MaterialSpec,
    ObjectSpec,
    SceneSpec,
)
from synth.templates import TemplateInfo

#: a camera below the horizon (negative elevation) stays this high above the ground (metres)
MIN_CAMERA_HEIGHT = 0.1


def scene_seed(base_seed: int, scene_id: int, attempt: int = 0) -> int:
    """The seed of one scene attempt, derived from the base seed (independent streams)."""
    return int(np.random.SeedSequence([base_seed, scene_id, attempt]).generate_state(1)[0])


def aspect_rng(seed: int, aspect: str, *index: int) -> np.random.Generator:
    """The random stream of one randomised aspect (camera, body, light, backdrop) of a scene
    attempt, independent of the layout's stream and of every other aspect."""
    return np.random.default_rng([int(seed), zlib.crc32(aspect.encode()), *map(int, index)])


def scene_denoised(denoise: bool | float, seed: int) -> bool:
    """Whether the scene of this seed gets OIDN denoising: `denoise` true / false, or a share
    drawn per scene from a stream of its own (so denoising a share changes no other draw)."""
    if isinstance(denoise, bool):
        return denoise
    return bool(aspect_rng(seed, "denoise").random() < float(denoise))


def camera_intrinsics(width: int, height: int, f: float, dx: float = 0.0, dy: float = 0.0):
    """K (3, 3) with square pixels, no skew, the principal point at the image centre
    ((W - 1) / 2, (H - 1) / 2, pixel-centre convention) moved by (dx, dy) pixels."""
    cx, cy = (width - 1) / 2, (height - 1) / 2
    if dx or dy:
        cx, cy = cx + dx, cy + dy
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def roll_camera(world_from_cam: np.ndarray, roll: float) -> np.ndarray:
    """The camera turned by `roll` radians about its optical axis (OpenCV z): the image turns
    by -roll about the principal point; the camera centre and axis stay."""
    if roll == 0.0:
        return world_from_cam
    out = np.array(world_from_cam, float)
    out[:3, :3] = out[:3, :3] @ se3.rotation_about("z", roll)
    return out


def fit_distance(
    half_width: float, f: float, width: int, height: int, roll: float, dx: float, dy: float
) -> float:
    """The distance (before adding the largest radius) at which a horizontal segment of
    half-length `half_width` at the principal point fits inside the image with a 5% margin,
    the camera rolled by `roll` and the principal point moved by (dx, dy) pixels."""
    room = math.inf  # half-length in pixels the segment may take
    c, s = abs(math.cos(roll)), abs(math.sin(roll))
    if c > 1e-12:
        room = min(room, (width / 2 - abs(dx)) / c)
    if s > 1e-12:
        room = min(room, (height / 2 - abs(dy)) / s)
    return 1.05 * half_width * f / room


def _camera_draws(cfg: SynthConfig, seed: int) -> tuple[float, float, float]:
    """(roll radians, dx, dy pixels) of a scene attempt (four draws, always made)."""
    rng = aspect_rng(seed, "camera")
    mag, sign, ux, uy = rng.random(4)
    W, H = cfg.resolution
    p = cfg.principal_offset
    return _roll(cfg, mag, sign), (2 * ux - 1) * p * W, (2 * uy - 1) * p * H


def _roll(cfg: SynthConfig, mag: float, sign: float) -> float:
    """The camera roll (radians) of two uniform draws: magnitude within roll_deg, sign."""
    lo, hi = cfg.roll_deg
    roll = math.radians(lo + (hi - lo) * mag) * (1.0 if sign < 0.5 else -1.0)
    return roll if hi > 0 else 0.0


def elevation_range(cfg: SynthConfig, template: TemplateInfo) -> tuple[float, float]:
    """The camera elevation range (degrees, lo <= hi): the config's within the template's;
    the template's lowest elevation bounds a non-negative minimum only (a negative one, below
    the targets' horizon, is the config's own, limited by the camera height)."""
    lo = cfg.elevation_deg[0]
    if lo >= 0:
        lo = max(lo, template.elevation_deg[0])
    hi = min(cfg.elevation_deg[1], template.elevation_deg[1])
    return lo, max(lo, hi)


def view_cameras(
    cfg: SynthConfig,
    template: TemplateInfo,
    seed: int,
    K: np.ndarray,
    centre: np.ndarray,
    targets: list[ObjectSpec],
    radii: np.ndarray,
) -> list[list[list[float]]]:
    """world_from_cam (4x4, OpenCV axes, metres) of views 1..views_per_scene-1 of a scene:
    the first view's camera rules, each view drawn from a stream of its own ("view", v), so
    the views add no draw to any other stream (view 0, the layout, stays as it was).

    Per view: a random azimuth; an elevation in `elevation_range`; the roll of roll_deg; the
    scene's K (one camera moved around, as in BOP-PBR); the look-at point the targets' centre
    `centre` (3,) jittered by +-0.1 of their mean radius; the distance from fresh apparent
    sizes of the targets (bounding-sphere diameter over image width, `apparent_size`), pushed
    back until every target's bounding sphere (radii, metres) fits the rolled, shifted view
    across the image with a 5% margin, at most the template's max_distance; a camera below
    the horizon kept MIN_CAMERA_HEIGHT above the ground."""
    W, H = cfg.resolution
    f = float(K[0, 0])
    dx, dy = float(K[0, 2] - (W - 1) / 2), float(K[1, 2] - (H - 1) / 2)
    lo, hi = elevation_range(cfg, template)
    positions = np.array([np.asarray(o.world_from_obj)[:3, 3] for o in targets])
    out = []
    for v in range(1, cfg.views_per_scene):
        rng = aspect_rng(seed, "view", v)
        azimuth = rng.uniform(0, 2 * math.pi)
        elevation = math.radians(rng.uniform(lo, hi))
        roll = _roll(cfg, *rng.random(2))
        look = centre + rng.uniform(-0.1, 0.1, 3) * radii.mean()
        apparent = rng.uniform(*cfg.apparent_size, size=len(targets))
        view_h = np.array([math.sin(azimuth), -math.cos(azimuth), 0.0])
        right_h = np.array([-view_h[1], view_h[0], 0.0])
        across = np.abs((positions - look) @ right_h)  # each target's offset from the axis
        nearer = (look - positions) @ view_h  # ... and towards the camera (horizontal)
        distance = float(np.mean(2 * radii * f / (apparent * W)))
        for x, d, r in zip(across, nearer, radii, strict=True):
            distance = max(distance, fit_distance(x + r, f, W, H, roll, dx, dy) + d + r)
        distance = min(distance, template.max_distance)
        if elevation < 0:  # below the horizon: the camera stays above the ground
            floor = (MIN_CAMERA_HEIGHT - look[2]) / distance
            elevation = max(elevation, math.asin(float(np.clip(floor, -1.0, 1.0))))
        eye = look - distance * math.cos(elevation) * view_h
        eye = eye + [0, 0, distance * math.sin(elevation)]
        world_from_cam = roll_camera(se3.look_at(eye, look, up=(0.0, 0.0, 1.0)), roll)
        out.append(world_from_cam.tolist())
    return out


def _body_spec(cfg: SynthConfig, seed: int, j: int) -> BodySpec | None:
    """Body overrides of target j, None when every body option is at its default."""
    if (
        cfg.body_color == "scene"
        and cfg.body_texture_p is None
        and cfg.part_colors_p >= 1.0
        and cfg.body_roughness is None
        and cfg.body_metallic is None
    ):
        return None
    rng = aspect_rng(seed, "body", j)
    u_part, u_tex, h, s, v, u_rough, u_metal = rng.random(7)
    tex_seed = int(rng.integers(2**31))
    rough, metal = cfg.body_roughness, cfg.body_metallic
    return BodySpec(
        color=_hsv_to_rgb(h, s, 0.05 + 0.95 * v) if cfg.body_color == "any" else None,
        palette=cfg.body_color == "palette",
        texture=None if cfg.body_texture_p is None else bool(u_tex < cfg.body_texture_p),
        texture_seed=tex_seed,
        roughness=None if rough is None else float(rough[0] + (rough[1] - rough[0]) * u_rough),
        metallic=None if metal is None else float(metal[0] + (metal[1] - metal[0]) * u_metal),
        part_colors=bool(u_part < cfg.part_colors_p),
    )


def _backdrop_spec(
    cfg: SynthConfig, seed: int, cam_from_world: np.ndarray, objects: list[ObjectSpec], radii
) -> BackdropSpec | None:
    """A backdrop behind every target (bounding spheres), or None."""
    if cfg.backdrops is None:
        return None
    rng = aspect_rng(seed, "backdrop")
    u_use, u_idx, zoom, ox, oy, u_flip, u_strength = rng.random(7)
    images = backdrop_images(cfg.backdrops, cfg.backdrop_subset)
    if u_use >= cfg.backdrop_p or not images:
        return None
    far = max(
        float((cam_from_world @ np.asarray(o.world_from_obj))[2, 3]) + 1.5 * r
        for o, r in zip(objects, radii, strict=True)
    )
    return BackdropSpec(
        image=images[int(u_idx * len(images)) % len(images)],
        distance=far + 0.5,
        zoom=float(0.5 + 0.5 * zoom),
        offset=(float(ox), float(oy)),
        flip=bool(u_flip < 0.5),
        strength=float(0.7 + 0.5 * u_strength),
    )


def _pick_hdri(cfg: SynthConfig, seed: int, bundled: list[str], drawn: int) -> str:
    """The scene's HDRI: bundled[drawn] (the layout stream's draw, as before), or with
    `hdris` one of the bundled and the user's files drawn from the world's own stream."""
    if not cfg.hdris:
        return bundled[drawn]
    every = list(bundled) + list(user_hdris(cfg.hdris))
    return every[int(aspect_rng(seed, "world").integers(len(every)))]


def _random_material(rng: np.random.Generator, allow_texture: bool = True) -> MaterialSpec:
    kind = rng.choice(["color", "texture", "noise"], p=[0.45, 0.35, 0.2] if allow_texture else None)
    hsv_to_rgb = _hsv_to_rgb
    c1 = hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.0, 0.9), rng.uniform(0.1, 0.95))
    c2 = hsv_to_rgb(rng.uniform(0, 1), rng.uniform(0.0, 0.9), rng.uniform(0.05, 0.8))
    return MaterialSpec(
        kind=str(kind),
        color=c1,
        color2=c2,
        texture_seed=int(rng.integers(2**31)),
        roughness=float(rng.uniform(0.2, 0.9)),
        metallic=float(rng.choice([0.0, 0.0, 0.0, rng.uniform(0.3, 1.0)])),
        scale=float(rng.uniform(0.5, 4.0)),
    )


def _hsv_to_rgb(h: float, s: float, v: float) -> tuple[float, float, float]:
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return tuple(float(x) for x in rgb)


def requested_levels(cfg: SynthConfig, seed: int, n: int) -> list[int | None]:
    """Occlusion level requested for each of n targets (None: uncontrolled, or a ladder, whose
    levels are per image: `ladder_levels`, or a dropped layout whose levels are measured).
    Mixed levels come from the scene's "levels" stream, so that they shift no other draw."""
    occ = cfg.occlusion
    if occ.level in ("none", "ladder") or (cfg.layout == "drop" and cfg.drop.levels == "measured"):
        return [None] * n
    if occ.level == "mixed":
        levels = sorted(occ.quotas)
        p = np.array([occ.quotas[k] for k in levels])
        rng = aspect_rng(seed, "levels")
        return [int(x) for x in rng.choice(levels, size=n, p=p / p.sum())]
    return [int(occ.level)] * n


def ladder_levels(cfg: SynthConfig) -> list[int] | None:
    """The level of each image of a ladder scene (image im_id = index), None when the config
    asks for one image per scene."""
    return list(cfg.occlusion.levels) if cfg.occlusion.level == "ladder" else None


def _occluders(
    cfg: SynthConfig,
    pool: ModelPool,
    seed: int,
    target: int,
    category: str,
    level: int | None,
    image: int | None,
    first_gt_id: int,
) -> list[ObjectSpec]:
    """The occluders aimed at target `target` (gt_id) for one image, drawn from their own
    stream (aspect "occluders", per target and requested level): adding, skipping or changing
    them shifts no other draw of the scene, so a level-0 image shows the same lights, world
    and materials as a level-3 one, and a ladder's image of level L is the scene that
    `--occlusion-level L` makes of the same seed. Uncontrolled (level None): 0 to max."""
    if level == 0:
        return []
    # (uncontrolled: index 99; numpy's seed sequences refuse the -1 this used to pass, so
    # that occlusion level none raised before any scene was drawn)
    rng = aspect_rng(seed, "occluders", target, 99 if level is None else level)
    k_lo, k_hi = cfg.occlusion.occluders_per_target
    count = int(rng.integers(k_lo, k_hi + 1))
    if level is None:
        count = int(rng.integers(0, k_hi + 1))
    out = []
    for k in range(count):
        # (the extra draw only when asked for: scenes of before stay as they were)
        same = cfg.occlusion.same_category_share > 0 and (
            rng.uniform() < cfg.occlusion.same_category_share
        )
        if same:
            cands = pool.by_category[category]
            entry = cands[int(rng.integers(len(cands)))]
        else:
            entry = _pick_occluder(cfg, pool, rng, category)
        out.append(
            ObjectSpec(
                gt_id=first_gt_id + k, obj_id=entry.obj_id, category=entry.category,
                instance=entry.instance, role="occluder", source=entry.source,
                world_from_obj=np.eye(4).tolist(),
                materials=[_random_material(rng) for _ in range(8)],
                aimed_at=target, image=image, rigid=bool(same),
            )
        )  # fmt: skip
    return out


def _distractors(
    cfg: SynthConfig,
    pool: ModelPool,
    seed: int,
    eye: np.ndarray,
    look: np.ndarray,
    fov: float,
    targets: list[ObjectSpec],
    radii: np.ndarray,
    first_gt_id: int,
) -> list[ObjectSpec]:
    """Free distractors (their own stream, "distractors"): generic and occluder-category
    shapes (never a target category) behind the targets within the horizontal view, each
    0.5-1.5x the targets' mean radius; standing on the ground in a resting pose (physical)
    or floating at any turn (stress; a dropped layout releases them from the standing pose).
    Footprint circles are kept clear of the targets' and of
    each other (up to 20 draws each; a distractor with no room is left out)."""
    lo, hi = cfg.distractors
    if hi == 0:
        return []
    rng = aspect_rng(seed, "distractors")
    count = int(rng.integers(lo, hi + 1))
    cands = [e for c, es in pool.by_category.items() if c not in cfg.categories for e in es]
    if not cands:
        return []
    view = look - eye
    view[2] = 0.0
    dist = float(np.linalg.norm(view))
    view /= max(dist, 1e-9)
    side = np.array([-view[1], view[0], 0.0])
    placed = [
        (np.asarray(t.world_from_obj)[:2, 3], float(r)) for t, r in zip(targets, radii, strict=True)
    ]
    far = dist + float(radii.max())
    out: list[ObjectSpec] = []
    for _ in range(count):
        entry = cands[int(rng.integers(len(cands)))]
        built = build_mesh(entry.source)
        mats = [_random_material(rng) for _ in range(8)]
        scale = float(rng.uniform(0.5, 1.5) * radii.mean() / entry.radius)
        grounded = cfg.layout in ("physical", "drop")
        if grounded and entry.category == "generic":
            rests = rest_rotations(built.vertices, built.faces, repr(entry.source))
            rest = rests[int(rng.integers(len(rests)))]
        elif grounded:
            rest = np.eye(3)
        else:
            rest = se3.random_rotation(rng)
        R = (se3.rotation_about("z", rng.uniform(-math.pi, math.pi)) if grounded
             else np.eye(3)) @ rest  # fmt: skip
        pts = built.vertices * scale @ R.T
        mid = (pts.min(0) + pts.max(0)) / 2
        r_flat = footprint_radius(pts)
        for _ in range(20):
            depth = far + r_flat + rng.uniform(0.0, 1.0) * dist
            across = rng.uniform(-0.8, 0.8) * depth * math.tan(fov / 2)
            foot = eye[:2] + depth * view[:2] + across * side[:2]
            if all(np.linalg.norm(foot - c) > r + r_flat for c, r in placed):
                break
        else:
            continue
        placed.append((foot, r_flat))
        z = -pts[:, 2].min() if grounded else rng.uniform(0.0, 2.0) * r_flat
        t = np.array([foot[0] - mid[0], foot[1] - mid[1], z])
        out.append(
            ObjectSpec(
                gt_id=first_gt_id + len(out), obj_id=entry.obj_id, category=entry.category,
                instance=entry.instance, role="distractor", source=entry.source,
                world_from_obj=se3.make_transform(R, t).tolist(), scale=scale, materials=mats,
            )
        )  # fmt: skip
    return out


def sample_scene(
    cfg: SynthConfig,
    pool: ModelPool,
    template: TemplateInfo,
    hdris: list[str],
    base_seed: int,
    scene_id: int,
    attempt: int = 0,
) -> SceneSpec:
    """Sample the spec of one scene attempt."""
    seed = scene_seed(base_seed, scene_id, attempt)
    rng = np.random.default_rng(seed)
    W, H = cfg.resolution
    n = int(rng.integers(cfg.targets_per_scene[0], cfg.targets_per_scene[1] + 1))
    levels = requested_levels(cfg, seed, n)
    ladder = ladder_levels(cfg)
    entries: list[PoolEntry] = []
    for _ in range(n):
        categories, cands_of = list(cfg.categories), pool.by_category
        if cfg.target_size_ratio is not None and entries:
            categories, cands_of = _size_compatible(cfg, pool, entries)
        category = categories[int(rng.integers(len(categories)))]
        cands = cands_of[category]
        entries.append(cands[int(rng.integers(len(cands)))])

    # Camera intrinsics: square pixels, the principal point centred or moved (principal_offset),
    # and the roll about the optical axis (roll_deg), drawn from the camera's own stream.
    fov = math.radians(rng.uniform(*cfg.fov_deg))
    f = (W / 2) / math.tan(fov / 2)
    roll, dx, dy = _camera_draws(cfg, seed)
    K = camera_intrinsics(W, H, f, dx, dy)

    # Distance from the apparent size (bounding-sphere diameter over image width) of the
    # targets, then pushed back until the side-by-side group fits the horizontal view.
    radii = np.array([e.radius for e in entries])
    apparent = rng.uniform(*cfg.apparent_size, size=n)
    distance = float(np.mean(2 * radii * f / (apparent * W)))
    gaps = 0.15 * radii.mean()
    group_width = float(2 * radii.sum() + gaps * (n - 1))
    if roll == 0.0 and dx == 0.0 and dy == 0.0:
        fit = 1.05 * (group_width / 2) / math.tan(fov / 2)
    else:  # the rolled or shifted view must hold the group too
        fit = fit_distance(group_width / 2, f, W, H, roll, dx, dy)
    distance = max(distance, fit + radii.max())
    distance = min(distance, template.max_distance)

    # The template's lowest elevation bounds a non-negative minimum; a negative one (below
    # the targets' horizon) is the config's own, limited by the camera height further down.
    lo, hi = elevation_range(cfg, template)
    elevation = math.radians(rng.uniform(lo, hi))
    azimuth = rng.uniform(0, 2 * math.pi)
    centre = np.array(template.placement_center) + rng.uniform(-1, 1, 2) * np.array(
        template.placement_half_extent
    )
    view_h = np.array([math.sin(azimuth), -math.cos(azimuth), 0.0])  # camera -> group, flat
    right_h = np.array([-view_h[1], view_h[0], 0.0])  # image right, horizontal

    objects: list[ObjectSpec] = []
    x = -group_width / 2
    heights = []
    for j, entry in enumerate(entries):
        x += radii[j]
        half_h = entry.extents[2] / 2
        heights.append(half_h)
        depth_jitter = rng.uniform(-0.3, 0.3) * radii[j]
        pos = np.r_[centre, 0.0] + x * right_h + depth_jitter * view_h + [0, 0, half_h]
        yaw = rng.uniform(0, 2 * math.pi)
        world_from_obj = se3.make_transform(se3.rotation_about("z", yaw), pos)
        objects.append(
            ObjectSpec(
                gt_id=j, obj_id=entry.obj_id, category=entry.category, instance=entry.instance,
                role="target", source=entry.source, world_from_obj=world_from_obj.tolist(),
                materials=[_random_material(rng) for _ in range(8)], level=levels[j],
                body=_body_spec(cfg, seed, j),
            )
        )  # fmt: skip
        x += radii[j] + gaps

    group_centre = np.r_[centre, float(np.mean(heights))]
    look = group_centre + rng.uniform(-0.1, 0.1, 3) * radii.mean()
    if elevation < 0:  # below the horizon: the camera stays above the ground
        floor = (MIN_CAMERA_HEIGHT - look[2]) / distance
        elevation = max(elevation, math.asin(float(np.clip(floor, -1.0, 1.0))))
    eye = look - distance * math.cos(elevation) * view_h + [0, 0, distance * math.sin(elevation)]
    world_from_cam = roll_camera(se3.look_at(eye, look, up=(0.0, 0.0, 1.0)), roll)

    # Occluders: aimed at targets with a level >= 1 (their placement is searched by the
    # renderer), or scattered at random when occlusion is uncontrolled; in a ladder, a set per
    # image (its level for every target). Each set is drawn from a stream of its own.
    gt_id = n
    images: list[tuple[int | None, int | None]] = (
        [(None, None)] if ladder is None else list(enumerate(ladder))
    )
    for image, image_level in images:
        for j in range(n):
            lvl = levels[j] if ladder is None else image_level
            occs = _occluders(cfg, pool, seed, j, entries[j].category, lvl, image, gt_id)
            objects.extend(occs)
            gt_id += len(occs)

    objects.extend(_distractors(cfg, pool, seed, eye, look, fov, objects[:n], radii, gt_id))

    lights = []
    for i in range(int(rng.integers(cfg.lights[0], cfg.lights[1] + 1))):
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 1.3)
        r = distance * rng.uniform(0.5, 1.5)
        loc = look + r * np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        light = LightSpec(
            kind=str(rng.choice(["POINT", "AREA"])), location=tuple(float(v) for v in loc),
            power_w=float(rng.uniform(200, 1500) * (r / 5.0) ** 2),
            color=_hsv_to_rgb(rng.uniform(0.05, 0.15), rng.uniform(0, 0.3), 1.0),
            size=float(rng.uniform(0.2, 2.0)),
        )  # fmt: skip
        u_kelvin, u_strength = aspect_rng(seed, "light", i).random(2)
        if cfg.light_kelvin is not None:
            k_lo, k_hi = cfg.light_kelvin
            light.color = kelvin_rgb(k_lo + (k_hi - k_lo) * u_kelvin)
        s_lo, s_hi = cfg.light_strength
        if (s_lo, s_hi) != (1.0, 1.0):
            light.power_w = float(light.power_w * (s_lo + (s_hi - s_lo) * u_strength))
        lights.append(light)
    if not hdris:
        raise ValueError("bpy's bundled HDRIs were not found: is bpy installed (extra 'synth')?")
    backdrop = _backdrop_spec(cfg, seed, se3.invert(world_from_cam), objects[:n], radii)
    return SceneSpec(
        scene_id=scene_id, seed=seed, attempt=attempt, width=W, height=H, K=K.tolist(),
        world_from_cam=world_from_cam.tolist(), objects=objects, lights=lights,
        hdri=_pick_hdri(cfg, seed, hdris, int(rng.integers(len(hdris)))),
        hdri_strength=float(rng.uniform(*cfg.world_strength)),
        hdri_rotation=float(rng.uniform(0, 2 * math.pi)), template=template.blend_path,
        surfaces={s: _random_material(rng) for s in template.surfaces}, samples=cfg.samples,
        denoise=scene_denoised(cfg.denoise, seed), cycles_seed=int(rng.integers(2**31)),
        truncation_margin=cfg.truncation_margin, textures=cfg.textures,
        max_tries=cfg.occlusion.max_tries, bins=dict(cfg.occlusion.bins), backdrop=backdrop,
        ladder=ladder, layout=cfg.layout, drop=_drop_spec(cfg),
        views=view_cameras(cfg, template, seed, K, group_centre, objects[:n], radii),
        same_category_min_visible=cfg.occlusion.same_category_min_visible,
    )  # fmt: skip


def _size_compatible(
    cfg: SynthConfig, pool: ModelPool, chosen: list[PoolEntry]
) -> tuple[list[str], dict[str, list[PoolEntry]]]:
    """The target categories (in `cfg.categories` order) and, per category, the instances
    that keep the bounding radii of `chosen` (the scene's targets so far, non-empty) plus the
    next one within `cfg.target_size_ratio` (largest radius / smallest). The first target's
    own instance always qualifies, so neither is ever empty."""
    ratio = float(cfg.target_size_ratio or math.inf)
    lo = min(e.radius for e in chosen)
    hi = max(e.radius for e in chosen)
    cands = {
        c: [e for e in pool.by_category[c] if max(hi, e.radius) <= ratio * min(lo, e.radius)]
        for c in dict.fromkeys(cfg.categories)
    }
    cands = {c: es for c, es in cands.items() if es}
    return [c for c in cfg.categories if c in cands], cands


def _drop_spec(cfg: SynthConfig) -> DropSpec | None:
    """The config's `drop` section as the spec carries it (layout drop only)."""
    if cfg.layout != "drop":
        return None
    d = cfg.drop
    return DropSpec(
        levels=d.levels, max_drops=int(d.max_drops), settle_s=float(d.settle_s),
        rest_speed=float(d.rest_speed), height=(float(d.height[0]), float(d.height[1])),
        tilt_deg=float(d.tilt_deg),
    )  # fmt: skip


def _pick_occluder(cfg: SynthConfig, pool: ModelPool, rng, target_category: str) -> PoolEntry:
    """A generic shape, or a procedural shape of another (or the same) category."""
    use_category = rng.uniform() < cfg.occlusion.category_occluder_share
    cats = [c for c in pool.categories() if c != GENERIC_CATEGORY]  # targets' and occluders
    if use_category and cats:
        others = [c for c in cats if c != target_category] or cats
        cands = pool.by_category[others[int(rng.integers(len(others)))]]
    else:
        cands = pool.by_category[GENERIC_CATEGORY]
    return cands[int(rng.integers(len(cands)))]


# BUILTIN_BACKDROPS, backdrop_images, bundled_hdris and user_hdris: synth.assets', re-exported.
__all__ = [
    "BUILTIN_BACKDROPS",
    "aspect_rng",
    "backdrop_images",
    "bundled_hdris",
    "camera_intrinsics",
    "elevation_range",
    "fit_distance",
    "ladder_levels",
    "requested_levels",
    "roll_camera",
    "sample_scene",
    "scene_seed",
    "user_hdris",
    "view_cameras",
]
