"""Seeded scene sampling: (config, model pool, template, base seed, scene index, attempt) ->
SceneSpec. bpy-free; every scene can be regenerated alone from its seed.

Layout: the targets stand on the ground (z = 0) side by side across the camera's view (so that
they rarely hide each other unless asked to), each turned to a random yaw; the camera looks at
the group from a random azimuth and an elevation within the config's and the template's range,
at the distance that gives the requested apparent size. Occluders aimed at a target start on
the ray from the camera to it; their final offsets are searched by the renderer
(synth.occluder_placement) to reach the target's occlusion level.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from posecore import se3
from synth.config import SynthConfig
from synth.pool import GENERIC_CATEGORY, ModelPool, PoolEntry
from synth.spec import LightSpec, MaterialSpec, ObjectSpec, SceneSpec
from synth.templates import TemplateInfo


def scene_seed(base_seed: int, scene_id: int, attempt: int = 0) -> int:
    """The seed of one scene attempt, derived from the base seed (independent streams)."""
    return int(np.random.SeedSequence([base_seed, scene_id, attempt]).generate_state(1)[0])


def bundled_hdris() -> list[str]:
    """The CC0 HDRIs shipped inside the bpy wheel (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return []
    root = Path(spec.origin).parent
    return sorted(str(p) for p in root.glob("*/datafiles/studiolights/world/*.exr"))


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


def requested_levels(cfg: SynthConfig, rng: np.random.Generator, n: int) -> list[int | None]:
    """Occlusion level requested for each of n targets."""
    occ = cfg.occlusion
    if occ.level == "none":
        return [None] * n
    if occ.level == "mixed":
        levels = sorted(occ.quotas)
        p = np.array([occ.quotas[k] for k in levels])
        return [int(x) for x in rng.choice(levels, size=n, p=p / p.sum())]
    return [int(occ.level)] * n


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
    levels = requested_levels(cfg, rng, n)
    entries: list[PoolEntry] = []
    for _ in range(n):
        category = cfg.categories[int(rng.integers(len(cfg.categories)))]
        cands = pool.by_category[category]
        entries.append(cands[int(rng.integers(len(cands)))])

    # Camera intrinsics: square pixels, centred principal point.
    fov = math.radians(rng.uniform(*cfg.fov_deg))
    f = (W / 2) / math.tan(fov / 2)
    K = np.array([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])

    # Distance from the apparent size (bounding-sphere diameter over image width) of the
    # targets, then pushed back until the side-by-side group fits the horizontal view.
    radii = np.array([e.radius for e in entries])
    apparent = rng.uniform(*cfg.apparent_size, size=n)
    distance = float(np.mean(2 * radii * f / (apparent * W)))
    gaps = 0.15 * radii.mean()
    group_width = float(2 * radii.sum() + gaps * (n - 1))
    distance = max(distance, 1.05 * (group_width / 2) / math.tan(fov / 2) + radii.max())
    distance = min(distance, template.max_distance)

    lo = max(cfg.elevation_deg[0], template.elevation_deg[0])
    hi = min(cfg.elevation_deg[1], template.elevation_deg[1])
    elevation = math.radians(rng.uniform(lo, max(lo, hi)))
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
            )
        )  # fmt: skip
        x += radii[j] + gaps

    look = np.r_[centre, float(np.mean(heights))]
    look += rng.uniform(-0.1, 0.1, 3) * radii.mean()
    eye = look - distance * math.cos(elevation) * view_h + [0, 0, distance * math.sin(elevation)]
    world_from_cam = se3.look_at(eye, look, up=(0.0, 0.0, 1.0))

    # Occluders: aimed at targets with a level >= 1 (their placement is searched by the
    # renderer), or scattered at random when occlusion is uncontrolled.
    gt_id = n
    for j in range(n):
        lvl = levels[j]
        if lvl == 0:
            continue
        k_lo, k_hi = cfg.occlusion.occluders_per_target
        count = int(rng.integers(k_lo, k_hi + 1))
        if lvl is None:
            count = int(rng.integers(0, k_hi + 1))
        for _ in range(count):
            entry = _pick_occluder(cfg, pool, rng, entries[j].category)
            objects.append(
                ObjectSpec(
                    gt_id=gt_id, obj_id=entry.obj_id, category=entry.category,
                    instance=entry.instance, role="occluder", source=entry.source,
                    world_from_obj=np.eye(4).tolist(),
                    materials=[_random_material(rng) for _ in range(8)],
                    aimed_at=j,
                )
            )  # fmt: skip
            gt_id += 1

    lights = []
    for _ in range(int(rng.integers(cfg.lights[0], cfg.lights[1] + 1))):
        az, el = rng.uniform(0, 2 * math.pi), rng.uniform(0.3, 1.3)
        r = distance * rng.uniform(0.5, 1.5)
        loc = look + r * np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        lights.append(
            LightSpec(
                kind=str(rng.choice(["POINT", "AREA"])), location=tuple(float(v) for v in loc),
                power_w=float(rng.uniform(200, 1500) * (r / 5.0) ** 2),
                color=_hsv_to_rgb(rng.uniform(0.05, 0.15), rng.uniform(0, 0.3), 1.0),
                size=float(rng.uniform(0.2, 2.0)),
            )
        )  # fmt: skip
    if not hdris:
        raise ValueError("bpy's bundled HDRIs were not found: is bpy installed (extra 'synth')?")
    return SceneSpec(
        scene_id=scene_id, seed=seed, attempt=attempt, width=W, height=H, K=K.tolist(),
        world_from_cam=world_from_cam.tolist(), objects=objects, lights=lights,
        hdri=hdris[int(rng.integers(len(hdris)))],
        hdri_strength=float(rng.uniform(*cfg.world_strength)),
        hdri_rotation=float(rng.uniform(0, 2 * math.pi)), template=template.blend_path,
        surfaces={s: _random_material(rng) for s in template.surfaces}, samples=cfg.samples,
        denoise=cfg.denoise, cycles_seed=int(rng.integers(2**31)),
        truncation_margin=cfg.truncation_margin, textures=cfg.textures,
        max_tries=cfg.occlusion.max_tries, bins=dict(cfg.occlusion.bins),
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


__all__ = ["bundled_hdris", "requested_levels", "sample_scene", "scene_seed"]
