"""Physical layouts (`layout: physical`): every object stands on the ground in a resting pose
and no two meshes interpenetrate.

bpy-free: known values of the ground pose (lowest point at z = 0, footprint clear of the
target's), the resting rotations (a box rests on each of its 6 faces), the collision test.
bpy: every object of rendered physical scenes (single level and ladders) touches the ground
and no two of them interpenetrate, checked from the dataset files alone (models, poses,
scale) with trimesh's collision manager.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from posecore import records, se3
from synth.occluder_placement import (
    Placement,
    colliding_pairs,
    ground_pose,
    rest_rotations,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"


def _box(extents=(1.0, 0.6, 0.4)):
    m = trimesh.creation.box(extents=extents)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def test_box_rests_on_each_face():
    v, f = _box()
    rots = rest_rotations(v, f, "box-test")
    assert len(rots) == 6
    heights = set()
    for R in rots:
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1)
        z = (v @ R.T)[:, 2]
        heights.add(round(float(z.max() - z.min()), 6))
        # a face down: four corners share the lowest height
        assert np.sum(np.isclose(z, z.min(), atol=1e-9)) == 4
    assert heights == {1.0, 0.6, 0.4}


@pytest.mark.parametrize("lam,offset,yaw", [(0.8, 0.0, 0.0), (0.9, 0.7, 1.1), (0.5, 1.5, -2.0)])
def test_ground_pose_stands_on_the_ground_clear_of_the_target(lam, offset, yaw):
    v, _ = _box()
    cam = se3.look_at(np.array([-10.0, 0.0, 3.0]), np.array([0.0, 0.0, 0.7]), up=(0, 0, 1))
    target_centre, target_radius, footprint = np.array([0.0, 0.0, 0.7]), 2.3, 2.2
    mesh_radius = float(np.linalg.norm(v, axis=1).max())
    p = Placement(lam, 0.3, offset, 1.0, (0.0, 0.0, 0.0), rest=0.0, yaw=yaw)
    T, scale = ground_pose(
        p, cam, target_centre, target_radius, v, mesh_radius, np.eye(3), footprint
    )
    world = se3.transform_points(T, v * scale)
    assert math.isclose(world[:, 2].min(), 0.0, abs_tol=1e-9)
    centre = (world.min(0) + world.max(0)) / 2
    flat = np.linalg.norm(world[:, :2] - centre[:2], axis=1).max()
    assert np.linalg.norm(centre[:2] - target_centre[:2]) >= footprint + flat - 1e-9
    assert centre[0] < 0  # between camera (x = -10) and target (x = 0)
    assert np.allclose(T[:3, :3], se3.rotation_about("z", yaw))


def test_colliding_pairs_known_values():
    v, f = _box((1.0, 1.0, 1.0))
    at = lambda x: se3.make_transform(np.eye(3), [x, 0.0, 0.5])  # noqa: E731
    hits = colliding_pairs([("a", v, f, at(0.0)), ("b", v, f, at(0.8)), ("c", v, f, at(3.0))])
    assert hits == {("a", "b")} or hits == {("b", "a")}
    assert not colliding_pairs([("a", v, f, at(0.0)), ("c", v, f, at(1.2))])


# ------------------------------------------------------------------------------ rendered


@pytest.fixture(scope="module")
def physical(tmp_path_factory):
    from synth.config import load_config
    from synth.pipeline import run

    out = tmp_path_factory.mktemp("physical") / "ds"
    # the tiny preset pins the stress layout; this test is about the physical one
    # ... with distractors and cars hiding cars, which must obey the same rules
    cfg = out.parent / "tiny_physical.yaml"
    text = TINY.read_text().replace("layout: stress", "layout: physical")
    text = text.replace("occlusion:\n", "occlusion:\n  same_category_share: 0.5\n")
    cfg.write_text(text + "distractors: [1, 2]\n")
    # One ladder (4 images), not three: a physical ladder tries up to 8 layouts (41 s of one
    # worker per kept ladder at seed 11, 2026-12-22). Rendered in this process (its workers
    # are processes of their own) by one worker each: the parent's and a second worker's
    # starts cost more CPU than they save here (the files do not depend on the workers).
    for level, split, scenes in (("2", "l2", 3), ("ladder", "ladder", 1)):
        split_cfg = load_config(cfg, {"occlusion.level": level})
        run(split_cfg, out, scenes=scenes, base_seed=11, workers=1, split=split, progress=False)
    return out


@pytest.mark.bpy
def test_physical_objects_touch_the_ground_and_never_interpenetrate(physical):
    info = records.read_dataset_info(physical)
    assert info.generator["config"]["layout"] == "physical"
    meshes = {}
    checked = 0
    roles = set()
    for split in ("l2", "ladder"):
        if not (physical / split).is_dir():  # no ladder of this seed was kept
            continue
        for scene in sorted(p for p in (physical / split).iterdir() if p.name.isdigit()):
            extras = json.loads((scene / "scene_gt_c2f.json").read_text())
            for frame in records.read_scene_labels(scene):
                world_from_cam = frame.camera.world_from_cam
                items = []
                for k, o in enumerate(frame.objects):
                    if o.obj_id not in meshes:
                        meshes[o.obj_id] = trimesh.load(records.model_path(physical, o.obj_id))
                    m = meshes[o.obj_id]
                    scale = extras[str(frame.im_id)][k]["scale"]
                    aimed = "aimed_at" in extras[str(frame.im_id)][k]  # placed as an occluder
                    roles.add((o.c2f.role, o.c2f.category, aimed))
                    # BOP units (mm) -> metres, then the instance scale in the model frame
                    v = np.asarray(m.vertices) / 1000.0 * scale
                    world_from_obj = world_from_cam @ o.cam_from_obj
                    world = se3.transform_points(world_from_obj, v)
                    assert abs(world[:, 2].min()) < 1e-4, (scene.name, frame.im_id, k)
                    items.append((str(k), v, np.asarray(m.faces), world_from_obj))
                assert not colliding_pairs(items), (scene.name, frame.im_id)
                checked += 1
    assert checked >= 3
    assert any(role == "distractor" for role, _, _ in roles)
    # cars placed as occluders of cars, labelled occluder or (visible enough) target
    assert any(cat == "car" and aimed for _, cat, aimed in roles)


def test_distractors_have_their_own_stream_and_stand_clear():
    from synth.config import load_config
    from synth.pool import build_mesh, build_pool
    from synth.sampler import sample_scene
    from synth.templates import load_template

    hdris = [f"hdri_{i}.exr" for i in range(8)]
    base = {"layout": "physical", "occlusion.level": "2"}
    specs = {}
    for d in ((0, 0), (2, 3)):
        cfg = load_config(TINY, {**base, "distractors": d})
        pool = build_pool(cfg, 4)
        specs[d] = [sample_scene(cfg, pool, load_template(cfg.template), hdris, 4, s)
                    for s in range(4)]  # fmt: skip
    for plain, busy in zip(specs[(0, 0)], specs[(2, 3)], strict=True):
        others = [o for o in busy.objects if o.role != "distractor"]
        assert others == plain.objects and busy.lights == plain.lights
        assert busy.hdri == plain.hdri and busy.cycles_seed == plain.cycles_seed
        distractors = busy.distractors()
        assert 1 <= len(distractors) <= 3
        gt_ids = [o.gt_id for o in busy.objects]
        assert gt_ids == list(range(len(gt_ids)))
        items = []
        for o in busy.targets() + distractors:
            assert o.role == "target" or o.category != "car"
            built = build_mesh(o.source)
            world = se3.transform_points(np.asarray(o.world_from_obj), built.vertices * o.scale)
            assert math.isclose(world[:, 2].min(), 0.0, abs_tol=1e-6)
            items.append((str(o.gt_id), built.vertices * o.scale, built.faces, o.world_from_obj))
        assert not colliding_pairs(items)
