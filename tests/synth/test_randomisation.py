"""Domain randomisation of `c2f synth` (roll, principal point, elevation, body appearance,
lights, HDRIs, backdrops, car variants): seeded and deterministic, each option changing only
its aspect of a scene spec (plain data, compared without bpy), the defaults reproducing the
scenes of before bit for bit, validation naming the key; and one small bpy render of
diverse.yaml with roll and off-centre principal points that passes `c2f check` (labels project
onto the masks)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from posecore import pascal3d, se3
from synth.config import (
    ConfigError,
    SynthConfig,
    from_plain,
    load_config,
    recorded_config,
    to_plain,
)
from synth.materials import backdrop_uv, kelvin_rgb, object_materials, part_material
from synth.pool import build_mesh, build_pool
from synth.sampler import (
    BUILTIN_BACKDROPS,
    MIN_CAMERA_HEIGHT,
    backdrop_images,
    roll_camera,
    sample_scene,
)
from synth.shapes import VARIANTS
from synth.shapes.car import CAR_VARIANTS, make_car
from synth.spec import BackdropSpec, BodySpec, MaterialSpec
from synth.templates import load_template

ROOT = Path(__file__).resolve().parents[2]
PRESETS = ROOT / "configs" / "synth"
#: stand-ins for bpy's 8 bundled HDRIs (a spec only needs their number and names)
HDRIS = [f"hdri_{i}.exr" for i in range(8)]


def _specs(cfg: SynthConfig, scenes=range(6), base_seed: int = 3, hdris=HDRIS):
    pool = build_pool(cfg, base_seed)
    template = load_template(cfg.template)
    return [sample_scene(cfg, pool, template, hdris, base_seed, s) for s in scenes]


def _cfg(preset: str = "demo_test", **overrides) -> SynthConfig:
    return load_config(PRESETS / f"{preset}.yaml", overrides)


def _plain(spec) -> dict:
    d = dataclasses.asdict(spec)
    d["template"] = Path(d["template"]).name
    return d


def _norm(v):
    """Floats rounded to 9 significant digits (libm may differ in the last bits between
    machines), dict keys as strings."""
    if isinstance(v, float):
        return float(f"{v:.9g}")
    if isinstance(v, dict):
        return {str(k): _norm(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_norm(x) for x in v]
    return v


def _digest_without_new_fields(specs) -> str:
    """A digest of specs without the fields added with the options (which must hold their
    "off" value None)."""
    plain = []
    for s in specs:
        d = _plain(s)
        assert d.pop("backdrop") is None
        assert d.pop("ladder") is None
        assert d.pop("layout") == "stress"
        assert d.pop("same_category_min_visible") == 0.3
        assert d.pop("views") == []  # views_per_scene 1: view 0 only
        assert d.pop("drop") is None  # layout drop off
        for o in d["objects"]:
            assert o.pop("body") is None
            assert o.pop("image") is None
            assert o.pop("rigid") is False
        plain.append(d)
    return hashlib.sha256(json.dumps(_norm(plain), sort_keys=True).encode()).hexdigest()[:16]


def _diff(a, b, path="") -> set[str]:
    """Dotted paths (list indices as *) where two plain values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: set[str] = set()
        for k in set(a) | set(b):
            out |= _diff(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        out = set()
        for x, y in zip(a, b, strict=True):
            out |= _diff(x, y, f"{path}.*")
        return out
    return set() if a == b else {path}


# ------------------------------------------------------------------ defaults = before


# Digests of the specs of scenes 0-5 (base seed 3) of layout version 2 (synth.pipeline.
# LAYOUT_VERSION: every occluder set drawn from a stream of its own), made before the
# randomisation options were reworked onto it: with the options at their defaults every preset
# samples the same scenes. A change of these digests is a change of the datasets a config and
# seed make: it must bump LAYOUT_VERSION (which refuses to resume older datasets).
BEFORE = {
    "tiny": "b8940d8bd9cfbcfe",
    "demo_train": "86181250f6541ab1",
    "demo_test": "57b880a65bd9c8e7",
}


@pytest.mark.parametrize("preset", sorted(BEFORE))
def test_defaults_sample_the_scenes_of_before(preset):
    specs = _specs(_cfg(preset))
    for s in specs:
        assert s.K[0][2] == (s.width - 1) / 2 and s.K[1][2] == (s.height - 1) / 2
    assert _digest_without_new_fields(specs) == BEFORE[preset]


def test_default_pool_is_unchanged_and_old_records_still_compare_equal():
    cfg = _cfg("demo_train")
    pool = build_pool(cfg, 3)
    assert all(e.source.shape == "" for e in pool.entries.values() if e.source.kind == "builtin")
    plain = to_plain(cfg)
    assert from_plain(SynthConfig, plain) == cfg
    # A dataset.json written before the randomisation keys existed: they take their defaults,
    # so it records the same config as today's preset (resume, new splits).
    old = {k: v for k, v in plain.items() if k not in ("roll_deg", "backdrops", "body_color")}
    assert recorded_config(old) == plain
    assert recorded_config({"no_such_key": 1}) is None
    diverse = load_config(PRESETS / "diverse.yaml")
    assert from_plain(SynthConfig, to_plain(diverse)) == diverse
    assert to_plain(diverse)["roll_deg"] != plain["roll_deg"]


# ------------------------------------------------------------------ seeded, one aspect each


def test_same_seed_same_spec_and_scenes_differ():
    cfg = load_config(PRESETS / "diverse.yaml", {"instances_per_category": 8})
    a, b = _specs(cfg, range(4)), _specs(cfg, range(4))
    assert [_plain(s) for s in a] == [_plain(s) for s in b]
    assert len({json.dumps(_plain(s)["world_from_cam"]) for s in a}) == 4
    assert any(s.backdrop is not None for s in a)
    assert all(o.body is not None for s in a for o in s.targets())


BASE = {"targets_per_scene": [1, 1]}
# option -> (value, the spec paths it may change)
ASPECTS = {
    "roll_deg": ([15.0, 30.0], {"world_from_cam"}),
    "principal_offset": (0.1, {"K"}),
    "body_color": ("any", {"objects.*.body"}),
    "body_texture_p": (0.5, {"objects.*.body"}),
    "part_colors_p": (0.5, {"objects.*.body"}),
    "body_roughness": ([0.1, 0.2], {"objects.*.body"}),
    "body_metallic": ([0.5, 1.0], {"objects.*.body"}),
    "light_kelvin": ([2000.0, 3000.0], {"lights.*.color"}),
    "light_strength": ([2.0, 3.0], {"lights.*.power_w"}),
    "backdrops": ("builtin", {"backdrop"}),
    "denoise": (0.5, {"denoise"}),
}


@pytest.mark.parametrize("option", sorted(ASPECTS))
def test_each_option_changes_only_its_aspect(option):
    value, allowed = ASPECTS[option]
    base = _specs(_cfg(**BASE))
    changed = _specs(_cfg(**BASE, **{option: value}))
    seen: set[str] = set()
    for a, b in zip(base, changed, strict=True):
        seen |= _diff(_plain(a), _plain(b))
    assert seen, f"{option} changed nothing"
    outside = {p for p in seen if not any(p == a or p.startswith(a + ".") for a in allowed)}
    assert not outside, (option, outside)


def test_hdris_folder_changes_only_the_world(tmp_path):
    for i in range(30):
        (tmp_path / f"sky_{i:02d}.hdr").write_bytes(b"#?RADIANCE\n")
    base = _specs(_cfg(), range(12))
    changed = _specs(_cfg(hdris=str(tmp_path)), range(12))
    seen = set().union(*(_diff(_plain(a), _plain(b)) for a, b in zip(base, changed, strict=True)))
    assert seen == {"hdri"}
    assert any(Path(s.hdri).parent == tmp_path for s in changed)


def test_options_compose_and_each_keeps_its_own_draws():
    """Turning on a second option leaves the first one's values as they were."""
    roll = _specs(_cfg(**BASE, roll_deg=[5.0, 10.0]))
    both = _specs(_cfg(**BASE, roll_deg=[5.0, 10.0], body_color="any", light_kelvin=[3e3, 4e3]))
    for a, b in zip(roll, both, strict=True):
        assert a.world_from_cam == b.world_from_cam and a.K == b.K


def test_denoise_share_draws_each_scene_once_and_true_false_mean_every_scene():
    """`denoise: 0.5` denoises about half the scenes, the same ones on every run; the share
    grows monotonically (a scene denoised at 0.3 is denoised at 0.7: one uniform draw per
    scene); true / false denoise all / none, as 1.0 / 0.0 do."""
    scenes = range(40)
    flags = {d: [s.denoise for s in _specs(_cfg(**BASE, denoise=d), scenes)]
             for d in (False, 0.0, 0.3, 0.5, 0.7, 1.0, True)}  # fmt: skip
    assert flags[False] == flags[0.0] == [False] * 40
    assert flags[True] == flags[1.0] == [True] * 40
    assert 12 <= sum(flags[0.5]) <= 28
    assert flags[0.5] == [s.denoise for s in _specs(_cfg(**BASE, denoise=0.5), scenes)]
    assert all(a <= b for a, b in zip(flags[0.3], flags[0.7], strict=True))
    assert sum(flags[0.3]) < sum(flags[0.7])


# ------------------------------------------------------------------ camera


def _viewpoints(spec):
    K = np.asarray(spec.K)
    cam_from_world = se3.invert(np.asarray(spec.world_from_cam))
    return [
        pascal3d.from_cam_from_obj(cam_from_world @ np.asarray(o.world_from_obj), K)
        for o in spec.targets()
    ]


def test_roll_turns_theta_by_the_roll_and_nothing_else():
    base = _specs(_cfg(**BASE), range(8))
    rolled = _specs(_cfg(**BASE, roll_deg=[15.0, 30.0]), range(8))
    signs = set()
    for a, b in zip(base, rolled, strict=True):
        Ra, Rb = np.asarray(a.world_from_cam)[:3, :3], np.asarray(b.world_from_cam)[:3, :3]
        roll = math.atan2((Ra.T @ Rb)[1, 0], (Ra.T @ Rb)[0, 0])  # about the optical axis
        assert np.allclose(Ra.T @ Rb, se3.rotation_about("z", roll), atol=1e-12)
        assert 15.0 - 1e-9 <= abs(math.degrees(roll)) <= 30.0 + 1e-9
        signs.add(roll > 0)
        for va, vb in zip(_viewpoints(a), _viewpoints(b), strict=True):
            d_theta = (vb.theta - va.theta + math.pi) % (2 * math.pi) - math.pi
            assert d_theta == pytest.approx(roll, abs=1e-9)
            assert (vb.azimuth, vb.elevation, vb.distance) == pytest.approx(
                (va.azimuth, va.elevation, va.distance), abs=1e-9
            )
    assert signs == {True, False}  # both ways


def test_roll_camera_keeps_centre_and_axis():
    M = se3.look_at(np.array([3.0, -4.0, 2.0]), np.zeros(3), up=(0.0, 0.0, 1.0))
    R = roll_camera(M, 0.4)
    assert np.array_equal(R[:3, 3], M[:3, 3]) and np.allclose(R[:3, 2], M[:3, 2])
    assert roll_camera(M, 0.0) is M


def test_principal_offset_moves_the_principal_point_only():
    specs = _specs(_cfg(principal_offset=0.2), range(12))
    offs = []
    for s in specs:
        K = np.asarray(s.K)
        assert K[0, 1] == K[1, 0] == K[2, 0] == K[2, 1] == 0 and K[2, 2] == 1  # no skew
        assert K[0, 0] == K[1, 1]
        dx, dy = K[0, 2] - (s.width - 1) / 2, K[1, 2] - (s.height - 1) / 2
        assert abs(dx) <= 0.2 * s.width and abs(dy) <= 0.2 * s.height
        offs.append((dx, dy))
    assert np.abs(offs).max(axis=0).min() > 0.05 * 240


def test_negative_elevation_looks_up_from_above_the_ground():
    specs = _specs(_cfg(elevation_deg=[-10.0, -2.0], apparent_size=[0.7, 0.9]), range(12))
    elevations = []
    for s in specs:
        eye = np.asarray(s.world_from_cam)[:3, 3]
        assert eye[2] >= MIN_CAMERA_HEIGHT - 1e-9
        elevations += [vp.elevation for vp in _viewpoints(s)]
    assert min(elevations) < math.radians(-2) and max(elevations) < 0.05


def test_wide_focal_range_is_allowed():
    specs = _specs(_cfg(fov_deg=[15.0, 100.0]), range(12))
    fovs = [math.degrees(2 * math.atan(s.width / 2 / s.K[0][0])) for s in specs]
    assert 15 <= min(fovs) and max(fovs) <= 100 and max(fovs) - min(fovs) > 30


# ------------------------------------------------------------------ appearance


def _car_parts():
    inst = build_mesh(build_pool(_cfg(), 3).by_category["car"][0].source).instance
    return inst.part_materials, inst.part_colors


def _slots(n=8):
    rng = np.random.default_rng(0)
    kinds = ["color", "texture", "noise"]
    return [
        MaterialSpec(kinds[i % 3], tuple(rng.random(3)), texture_seed=i, roughness=0.8)
        for i in range(n)
    ]


def test_object_materials_without_body_are_the_slot_materials():
    kinds, colors = _car_parts()
    slots = _slots()
    got = object_materials(slots, None, kinds, colors)
    assert got == [part_material(slots[p % 8], kinds[p], colors[p]) for p in range(len(kinds))]


def test_body_overrides():
    kinds, colors = _car_parts()
    body = kinds.index("paint")
    slots = _slots()
    plain = object_materials(slots, BodySpec(color=(0.1, 0.2, 0.3), texture=False), kinds, colors)
    assert plain[body].kind == "color" and plain[body].color == (0.1, 0.2, 0.3)
    assert plain[kinds.index("glass")] == object_materials(slots, None, kinds, colors)[1]
    tex = object_materials(slots, BodySpec(texture=True, texture_seed=9), kinds, colors)[body]
    assert tex.kind == "texture" and tex.texture_seed == 9
    pal = object_materials(slots, BodySpec(palette=True, roughness=0.1, metallic=0.7), kinds,
                           colors)[body]  # fmt: skip
    assert pal.color == tuple(colors[body]) and (pal.roughness, pal.metallic) == (0.1, 0.7)
    one = object_materials(slots, BodySpec(part_colors=False), kinds, colors)
    assert all(m == one[body] for m in one)


def test_body_options_in_specs():
    def bodies(**kw):
        return [o.body for s in _specs(_cfg(**kw), range(10)) for o in s.targets()]

    assert {b.texture for b in bodies(body_texture_p=1.0)} == {True}
    assert {b.texture for b in bodies(body_texture_p=0.0)} == {False}
    assert {b.part_colors for b in bodies(part_colors_p=0.0)} == {False}
    assert {b.part_colors for b in bodies(part_colors_p=0.5)} == {True, False}
    anys = bodies(body_color="any")
    assert all(b.color is not None and not b.palette for b in anys)
    hues = [np.ptp(b.color) for b in anys]
    assert max(hues) > 0.5  # saturated colours occur
    assert all(b.palette and b.color is None for b in bodies(body_color="palette"))
    rough = [b.roughness for b in bodies(body_roughness=[0.1, 0.2])]
    assert all(0.1 <= r <= 0.2 for r in rough)


# ------------------------------------------------------------------ light


def test_kelvin_colours():
    warm, white, cold = kelvin_rgb(2000), kelvin_rgb(6500), kelvin_rgb(12000)
    assert warm[0] == 1 and warm[2] < 0.05 and cold[2] == 1 and cold[0] < 0.6
    assert min(white) > 0.9
    ratios = [kelvin_rgb(k)[2] / kelvin_rgb(k)[0] for k in range(1500, 20001, 500)]
    assert ratios == sorted(ratios)  # bluer as it gets hotter


def test_light_options():
    base = _specs(_cfg(), range(6))
    lit = _specs(_cfg(light_kelvin=[2000.0, 2500.0], light_strength=[3.0, 6.0]), range(6))
    for a, b in zip(base, lit, strict=True):
        for la, lb in zip(a.lights, b.lights, strict=True):
            assert 3.0 - 1e-9 <= lb.power_w / la.power_w <= 6.0 + 1e-9
            assert lb.color[0] == 1.0 and lb.color[2] < 0.1


# ------------------------------------------------------------------ backdrops, variants


def test_builtin_backdrop_halves_are_disjoint():
    train, test = backdrop_images("builtin", "train"), backdrop_images("builtin", "test")
    assert train and test and not set(train) & set(test)
    assert set(backdrop_images("builtin")) == set(train) | set(test)
    assert len(set(BUILTIN_BACKDROPS["train"]) | set(BUILTIN_BACKDROPS["test"])) == 10


def test_folder_backdrop_halves_are_disjoint(tmp_path):
    for i in range(20):
        (tmp_path / ("sub" if i % 3 else "") / f"p{i}.jpg").parent.mkdir(exist_ok=True)
        (tmp_path / ("sub" if i % 3 else "") / f"p{i}.jpg").write_bytes(b"x")
    (tmp_path / "notes.txt").write_text("x")
    every = backdrop_images(str(tmp_path))
    train, test = backdrop_images(str(tmp_path), "train"), backdrop_images(str(tmp_path), "test")
    assert len(every) == 20 and train and test
    assert sorted(train + test) == sorted(every) and not set(train) & set(test)


def test_backdrop_spec_sits_behind_the_targets_and_draws_the_train_half():
    cfg = _cfg(backdrops="builtin", backdrop_subset="train", backdrop_p=0.5)
    specs = _specs(cfg, range(16))
    used = [s for s in specs if s.backdrop is not None]
    assert 2 <= len(used) <= 14
    for s in used:
        assert s.backdrop.image in backdrop_images("builtin", "train")
        cam_from_world = se3.invert(np.asarray(s.world_from_cam))
        for o in s.targets():
            z = (cam_from_world @ np.asarray(o.world_from_obj))[2, 3]
            radius = np.linalg.norm(build_mesh(o.source).vertices, axis=1).max()
            assert s.backdrop.distance > z + radius  # behind the bounding sphere


def test_backdrop_crop_keeps_the_frame_aspect():
    for size in ((640, 427), (300, 512), (512, 512)):
        for zoom, off in ((1.0, (0.5, 0.5)), (0.5, (0.0, 1.0)), (0.7, (1.0, 0.0))):
            u0, v0, u1, v1 = backdrop_uv(size, 4 / 3, BackdropSpec("x", 1.0, zoom, off))
            assert 0 <= u0 < u1 <= 1 + 1e-12 and 0 <= v0 < v1 <= 1 + 1e-12
            assert (u1 - u0) * size[0] / ((v1 - v0) * size[1]) == pytest.approx(4 / 3)
            assert max(u1 - u0, v1 - v0) == pytest.approx(zoom)


def test_car_variants_restrict_the_pool():
    cfg = _cfg(car_variants=["van", "sports"], instances_per_category=12)
    pool = build_pool(cfg, 3)
    cars = pool.by_category["car"]
    got = [build_mesh(e.source).instance.variant for e in cars]
    assert set(got) == {"van", "sports"} and len(cars) == 12
    same = build_pool(cfg, 3).by_category["car"]
    assert [e.source for e in same] == [e.source for e in cars]
    # today's five, in any order, leave the variant to the shape's own draw (pools unchanged)
    shuffled = _cfg(car_variants=list(reversed(VARIANTS["car"])))
    assert all(e.source.shape == "" for e in build_pool(shuffled, 3).by_category["car"])


def test_make_car_matches_make_instance_for_todays_variants():
    from synth.shapes import make_instance

    for v in VARIANTS["car"]:
        a, b = make_car(11, v), make_instance("car", 11, v)
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.name == b.name
    assert set(CAR_VARIANTS) == set(VARIANTS["car"]) | {"van", "sports"}
    with pytest.raises(ValueError, match="variant"):
        make_car(0, "tank")


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    "overrides, key",
    [
        ({"roll_deg": [10.0, 5.0]}, "roll_deg"),
        ({"roll_deg": [-5.0, 5.0]}, "roll_deg"),
        ({"roll_deg": [0.0, 200.0]}, "roll_deg"),
        ({"principal_offset": 0.4}, "principal_offset"),
        ({"principal_offset": -0.1}, "principal_offset"),
        ({"body_color": "rainbow"}, "body_color"),
        ({"body_texture_p": 1.5}, "body_texture_p"),
        ({"part_colors_p": -0.1}, "part_colors_p"),
        ({"body_roughness": [0.5, 0.1]}, "body_roughness"),
        ({"body_metallic": [0.0, 2.0]}, "body_metallic"),
        ({"car_variants": ["tank"]}, "car_variants"),
        ({"car_variants": []}, "car_variants"),
        ({"light_kelvin": [500.0, 3000.0]}, "light_kelvin"),
        ({"light_kelvin": [3000.0, 90000.0]}, "light_kelvin"),
        ({"light_strength": [2.0, 1.0]}, "light_strength"),
        ({"hdris": "/nonexistent/hdris"}, "hdris"),
        ({"backdrops": "/nonexistent/photos"}, "backdrops"),
        ({"backdrop_subset": "val"}, "backdrop_subset"),
        ({"backdrop_p": 2.0}, "backdrop_p"),
        ({"denoise": 1.5}, "denoise"),
        ({"denoise": -0.5}, "denoise"),
    ],
)
def test_bad_values_name_the_key(overrides, key):
    with pytest.raises(ConfigError, match=key):
        load_config(None, overrides)


def test_empty_folders_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="hdris: no .exr"):
        load_config(None, {"hdris": str(tmp_path)})
    with pytest.raises(ConfigError, match="backdrops: no .jpg"):
        load_config(None, {"backdrops": str(tmp_path)})


def test_transfer_presets_change_one_factor_of_demo_test():
    test = to_plain(_cfg())
    factors = {
        "transfer_shapes": {"car_variants"},
        "transfer_plain": {"body_texture_p", "part_colors_p"},
        "transfer_texture": {"body_texture_p"},
        "transfer_backdrop": {"backdrops", "backdrop_subset", "backdrop_p"},
        "transfer_light": {"light_kelvin", "light_strength", "world_strength"},
        "transfer_roll": {"roll_deg"},
    }
    train = [to_plain(_cfg("demo_train")), to_plain(load_config(PRESETS / "diverse.yaml"))]
    for name, keys in factors.items():
        plain = to_plain(_cfg(name))
        plain.pop("name")
        differ = {k for k in set(plain) | set(test) if plain.get(k) != test.get(k)} - {"name"}
        assert differ <= keys, (name, differ)
        for t in train:  # training never uses the transfer set's values
            assert any(plain.get(k) != t.get(k) for k in keys), (name, t["name"])
    diverse = load_config(PRESETS / "diverse.yaml")
    assert not {"van", "sports"} & set(diverse.car_variants)
    assert diverse.roll_deg[1] < load_config(PRESETS / "transfer_roll.yaml").roll_deg[0]
    light = load_config(PRESETS / "transfer_light.yaml")
    assert light.light_kelvin[1] < diverse.light_kelvin[0]
    assert light.light_strength[0] > diverse.light_strength[1]
    assert light.world_strength[1] < diverse.world_strength[0]
    # textured bodies are in training (as in demo_train.yaml): transfer_texture is not unseen
    assert diverse.body_texture_p == 0.3 and diverse.part_colors_p == 1
    assert diverse.backdrop_subset == "train"


# ------------------------------------------------------------------ exact labels (bpy)


@pytest.mark.bpy
@pytest.mark.slow
def test_diverse_render_with_roll_and_principal_offset_passes_check(tmp_path):
    from datasets.check import check_dataset
    from posecore import records
    from synth.pipeline import run

    cfg = load_config(
        PRESETS / "diverse.yaml",
        {"resolution": [96, 72], "samples": 2, "instances_per_category": 8,
         "roll_deg": [8.0, 10.0], "principal_offset": 0.1, "backdrop_p": 1.0},
    )  # fmt: skip
    out = tmp_path / "ds"
    summary = run(cfg, out, scenes=1, base_seed=1, workers=1, split="train", progress=False)
    assert "bpy" not in sys.modules
    assert summary.rendered == 1
    (frame,) = records.read_scene_labels(records.list_scenes(out, "train")[0])
    K = frame.camera.K
    assert abs(K[0, 2] - 47.5) > 0.5 or abs(K[1, 2] - 35.5) > 0.5  # off-centre
    assert any(o.c2f.viewpoint is not None and abs(o.c2f.viewpoint.theta) > 0.05
               for o in frame.objects)  # fmt: skip
    defects = check_dataset(out)
    assert defects == [], defects[:5]
    # stricter than check's IoU >= 0.9: an independent z-buffer of each model under the
    # recorded pose and K matches its full mask as in tests/synth/test_synth_render.py
    import torch
    import trimesh

    from posecore.diff import rasterize

    scene = records.list_scenes(out, "train")[0]
    for gt_id, obj in enumerate(frame.objects):
        full = records.read_mask(records.mask_path(scene, 0, gt_id), (72, 96))
        mesh = trimesh.load(records.model_path(out, obj.obj_id), process=False)
        v = np.asarray(mesh.vertices) / 1000.0 * obj.c2f.extra.get("scale", 1.0)
        T = obj.cam_from_obj
        vc = torch.tensor(v @ T[:3, :3].T + T[:3, 3])[None]
        proj = rasterize(vc, torch.tensor(np.asarray(mesh.faces)), torch.tensor(K), (72, 96))
        proj = proj.mask[0].numpy()
        iou = (proj & full).sum() / max(1, (proj | full).sum())
        assert iou >= 0.99 or full.sum() < 20, (gt_id, iou)
