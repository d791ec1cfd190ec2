"""Dropped layouts (`layout: drop`, issue #29 item 3).

bpy-free: the config (drop.* overrides, refused values and the ladder combination), the
release poses (seeded, above the ground, no two hulls interpenetrating at release), the speed
bound and the read-back of a single-precision matrix_world, known values.
bpy: Bullet inside bpy 5.0.1 (synth.blender.physics.settle): a box dropped at any turn
rests on a face at z = 0 (lowest vertex within 1 mm, its up axis on a face normal within
1 degree); two boxes dropped above each other make a stable stack; the same release gives
the same poses bit for bit. A tiny dropped render of 2 views: c2f check passes, every object
rests on or above the ground, and a second run of the same seed gives identical
scene_gt.json.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from posecore import se3
from synth.config import ConfigError, load_config
from synth.drop import FPS, DropSearch, release_poses, rigid_pose, speed_bound
from synth.occluder_placement import colliding_pairs

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"
HDRIS = [f"hdri_{i}.exr" for i in range(8)]


def _spec(overrides=None, scene_id=0):
    from synth.pool import build_pool
    from synth.sampler import sample_scene
    from synth.templates import load_template

    cfg = load_config(TINY, {"layout": "drop", **(overrides or {})})
    pool = build_pool(cfg, 0)
    return sample_scene(cfg, pool, load_template(cfg.template), HDRIS, 0, scene_id)


def test_config_drop_section_and_refusals():
    cfg = load_config(TINY, {"layout": "drop", "drop.levels": "measured", "drop.max_drops": 3})
    assert cfg.drop.levels == "measured" and cfg.drop.max_drops == 3
    with pytest.raises(ConfigError, match="ladder"):
        load_config(TINY, {"layout": "drop", "occlusion.level": "ladder"})
    for key, value, name in (
        ("drop.max_drops", 0, "drop.max_drops"),
        ("drop.settle_s", 0.1, "drop.settle_s"),
        ("drop.rest_speed", 0.0, "drop.rest_speed"),
        ("drop.height", [0.5, 0.1], "drop.height"),
        ("drop.tilt_deg", 200.0, "drop.tilt_deg"),
    ):
        with pytest.raises(ConfigError, match=name):
            load_config(TINY, {"layout": "drop", key: value})


def test_measured_levels_request_none_and_search_requests_levels():
    measured = _spec({"drop.levels": "measured", "occlusion.level": "2"})
    assert all(o.level is None for o in measured.targets())
    assert measured.drop is not None and measured.drop.levels == "measured"
    searched = _spec({"occlusion.level": "2"})
    assert all(o.level == 2 for o in searched.targets())
    assert searched.layout == "drop" and searched.drop.levels == "search"


def test_release_poses_are_seeded_above_ground_and_clear():
    from synth.pool import build_mesh

    for scene_id in range(4):
        spec = _spec({"occlusion.level": "2", "distractors": (1, 1)}, scene_id)
        a = release_poses(spec, 0, {}, {})
        b = release_poses(spec, 0, {}, {})
        c = release_poses(spec, 1, {}, {})
        assert set(a) == {o.gt_id for o in spec.objects}
        for gid in a:
            np.testing.assert_array_equal(a[gid].world_from_obj, b[gid].world_from_obj)
        assert any(not np.allclose(a[g].world_from_obj, c[g].world_from_obj) for g in a)
        items = []
        for o in spec.objects:
            built = build_mesh(o.source)
            T, s = a[o.gt_id].world_from_obj, a[o.gt_id].scale
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
            world = se3.transform_points(T, built.vertices * s)
            assert world[:, 2].min() > 0.0  # released above the ground
            hull = trimesh.Trimesh(built.vertices * s, built.faces).convex_hull
            items.append((str(o.gt_id), hull.vertices, hull.faces, T))
        # convex hulls (the simulation's shapes) do not interpenetrate at release
        assert not colliding_pairs(items), scene_id


def test_speed_bound_and_rigid_pose_known_values():
    T0 = np.eye(4)
    T1 = se3.make_transform(np.eye(3), [0.1, 0.0, 0.0])
    assert math.isclose(speed_bound(T0, T1, 2.0), 0.1 * FPS, rel_tol=1e-12)
    T2 = se3.make_transform(se3.rotation_about("z", 0.01), [0.0, 0.0, 0.0])
    assert math.isclose(speed_bound(T0, T2, 2.0), 0.01 * 2.0 * FPS, rel_tol=1e-9)
    # float32 rounding of a resting pose is no motion (acos of the trace would say 0.02 m/s)
    R = se3.rotation_about("x", 0.7) @ se3.rotation_about("z", 2.1)
    M = se3.make_transform(R * 1.7, [1.0, 2.0, 3.0]).astype(np.float32)
    pose, scale = rigid_pose(M)
    assert math.isclose(scale, 1.7, rel_tol=1e-6)
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(pose[:3, :3], R, atol=1e-6)
    jitter = M.copy()
    jitter[:3, :3] = (M[:3, :3].astype(np.float64) * (1 + 1e-7)).astype(np.float32)
    assert speed_bound(pose, rigid_pose(jitter)[0], 2.8) < 1e-4


def test_drop_search_brings_occluders_in_then_grows_them():
    search = DropSearch()
    for _ in range(6):
        search.update(0, 0.0, (0.4, 0.6))  # too little cover, again and again
    assert search.spread[0] < 0.3 and search.size[0] > 1.0
    search.update(1, 0.9, (0.4, 0.6))  # too much: spread out
    assert search.spread[1] > 1.5 and 1 not in search.size


# ------------------------------------------------------------------------------ bpy


def _box_object(name, extents):
    import bpy

    m = trimesh.creation.box(extents=extents)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(m.vertices).tolist(), [], np.asarray(m.faces).tolist())
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj, np.asarray(m.vertices, float)


@pytest.mark.bpy
def test_dropped_box_rests_on_a_face_at_ground_level():
    import bpy

    from synth.blender import physics

    extents = (1.0, 0.6, 0.4)
    for seed in range(5):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        obj, v = _box_object("box", extents)
        R = se3.random_rotation(np.random.default_rng(seed))
        start = se3.make_transform(R, [0.0, 0.0, 1.5])
        radius = float(np.linalg.norm(v, axis=1).max())
        res = physics.settle([obj], [start], [1.0], [radius], 6.0, 0.01)
        assert res.rested and res.speed < 0.01, (seed, res)
        T = res.poses[0]
        world = v @ T[:3, :3].T + T[:3, 3]
        assert abs(world[:, 2].min()) < 1e-3, seed  # lowest vertex within 1 mm of z = 0
        # the world's up axis in the box frame lies on a face normal (an axis) within 1 degree
        up = T[:3, :3].T @ [0.0, 0.0, 1.0]
        assert math.degrees(math.acos(min(1.0, np.abs(up).max()))) < 1.0, seed
        # ... and the height is that face's box side
        side = extents[int(np.abs(up).argmax())]
        assert abs(world[:, 2].max() - side) < 1e-3, seed
        # the object holds the settled pose (what the labels say), no rigid-body world left
        np.testing.assert_allclose(np.array(obj.matrix_world), T, atol=1e-6)
        assert bpy.context.scene.rigidbody_world is None


@pytest.mark.bpy
def test_dropped_stack_is_stable_and_deterministic():
    import bpy

    from synth.blender import physics

    poses = []
    for _ in range(2):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        lower, v_lo = _box_object("lower", (0.8, 0.8, 0.3))
        upper, v_up = _box_object("upper", (0.4, 0.4, 0.3))
        starts = [
            se3.make_transform(np.eye(3), [0.0, 0.0, 0.4]),
            se3.make_transform(se3.rotation_about("z", 0.3), [0.05, -0.03, 1.2]),
        ]
        radii = [float(np.linalg.norm(v, axis=1).max()) for v in (v_lo, v_up)]
        res = physics.settle([lower, upper], starts, [1.0, 1.0], radii, 6.0, 0.01)
        assert res.rested and res.speed < 0.01
        T_lo, T_up = res.poses
        lo = v_lo @ T_lo[:3, :3].T + T_lo[:3, 3]
        up = v_up @ T_up[:3, :3].T + T_up[:3, 3]
        assert abs(lo[:, 2].min()) < 1e-3 and abs(lo[:, 2].max() - 0.3) < 1e-3
        # the upper box sits flat on the lower one's top face, inside its footprint
        assert abs(up[:, 2].min() - 0.3) < 1e-3 and abs(up[:, 2].max() - 0.6) < 1e-3
        assert np.abs(T_up[:2, 3] - T_lo[:2, 3]).max() < 0.2
        poses.append(res.poses)
    for a, b in zip(*poses, strict=True):
        np.testing.assert_array_equal(a, b)  # Bullet in bpy: bit-identical for one release


# ------------------------------------------------------------------------------ rendered


def _render(out: Path) -> None:
    cfg = out.parent / "drop.yaml"
    text = TINY.read_text().replace("layout: stress", "layout: drop")
    text = text.replace("resolution: [160, 120]", "resolution: [96, 72]")
    cfg.write_text(text + "views_per_scene: 2\ndistractors: [1, 1]\n")
    from synth.pipeline import run

    # `c2f synth --occlusion-level 1` in this process: the drops run in its Blender worker, a
    # fresh process each time (and bpy's script folders, which the in-process Bullet tests
    # above put on sys.path, stay out of it: synth.pipeline.drop_blender_script_paths)
    level1 = load_config(cfg, {"occlusion.level": "1"})
    run(level1, out, scenes=1, base_seed=4, workers=1, split="train", progress=False)


@pytest.fixture(scope="module")
def dropped(tmp_path_factory):
    runs = []
    for k in range(2):  # the same seed twice, in separate Blender processes
        out = tmp_path_factory.mktemp(f"drop{k}") / "ds"
        _render(out)
        runs.append(out)
    return runs


@pytest.mark.bpy
@pytest.mark.slow
def test_dropped_render_passes_check_and_repeats(dropped):
    import json

    from datasets.check import run_check
    from posecore import records

    first, second = dropped
    report = run_check(first, show_progress=False)
    assert report.ok, report.format()
    assert report.images == 2  # one scene, two views
    assert len(report.projections) == report.labelled
    assert min(score for _, score in report.projections) >= 0.9
    scenes = records.list_scenes(first, "train")
    assert len(scenes) == 1
    for name in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json"):
        a = (scenes[0] / name).read_bytes()
        assert a == (records.list_scenes(second, "train")[0] / name).read_bytes(), name
    # every object rests on the ground or on another object: none below z = 0, the lowest
    # of them on the ground, and each one's lowest point on the ground or above it
    extras = json.loads((scenes[0] / "scene_gt_c2f.json").read_text())
    frame = records.read_scene_labels(scenes[0])[0]
    lows = []
    for k, o in enumerate(frame.objects):
        m = trimesh.load(records.model_path(first, o.obj_id))
        # BOP units (mm) -> metres, then the instance scale in the model frame (1.0 for a
        # scaled occluder, whose own model is the scaled mesh)
        v = np.asarray(m.vertices) / 1000.0 * extras["0"][k]["scale"]
        world = se3.transform_points(frame.camera.world_from_cam @ o.cam_from_obj, v)
        lows.append(world[:, 2].min())
    assert min(lows) > -2e-3 and abs(min(lows)) < 2e-3, lows
