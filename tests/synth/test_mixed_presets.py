"""Scenes of several categories: configs/synth/outdoor.yaml and indoor.yaml (issue #28 item 2)
and the sampler's `target_size_ratio`, which keeps one scene's targets of real-world-scale
built-in shapes within a ratio of bounding radii.

bpy-free: the ratio holds in every sampled scene and keeps a bottle away from a bus; a ratio
no pool reaches samples exactly the scenes of no ratio (draws unchanged); bad ratios are
refused. bpy: each preset rendered tiny (64x48, 1 spp, 2 scenes, 1 worker) and checked from
its dataset files alone: several categories among the targets, all from the preset's list,
a target hidden by an object of another category (the writer's per-object occluders), every
object standing on the ground without interpenetration, and `c2f check` passing.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from posecore import records, se3
from posecore.config import ConfigError
from synth.occluder_placement import colliding_pairs

ROOT = Path(__file__).resolve().parents[2]
PRESETS = ROOT / "configs" / "synth"
#: the category lists of issue #28 item 2
LISTS = {
    "outdoor": ["car", "bus", "motorbike", "bicycle", "train", "boat", "aeroplane"],
    "indoor": ["chair", "sofa", "diningtable", "tvmonitor", "bottle"],
}
HDRIS = [f"hdri_{i}.exr" for i in range(8)]  # names only: the sampler just picks one


def _scenes(cfg, seed: int, count: int):
    from synth.pool import build_pool
    from synth.sampler import sample_scene
    from synth.templates import load_template

    pool = build_pool(cfg, seed)
    template = load_template(cfg.template)
    return pool, [sample_scene(cfg, pool, template, HDRIS, seed, s) for s in range(count)]


@pytest.mark.parametrize("preset", sorted(LISTS))
def test_presets_declare_the_issue_lists_physical_and_cross_category_occluders(preset):
    from synth.config import load_config

    cfg = load_config(PRESETS / f"{preset}.yaml")
    assert cfg.categories == LISTS[preset]
    assert cfg.occluder_categories == LISTS[preset]  # no chair occluders outdoors
    assert cfg.layout == "physical" and cfg.targets_per_scene[0] >= 2
    assert cfg.target_size_ratio is not None
    assert cfg.occlusion.category_occluder_share > 0 and cfg.occlusion.same_category_share > 0


def test_target_size_ratio_holds_and_keeps_a_bottle_from_a_bus():
    from synth.config import load_config

    # bottles 0.11-0.16 m in bounding radius, cars 2.2-2.9 m, buses 3.4-6.5 m: with ratio 4
    # a bottle shares no scene with either, a car and a bus (below 4x) may
    cfg = load_config(
        None,
        {"categories": ["bottle", "car", "bus"], "targets_per_scene": [3, 3],
         "target_size_ratio": 4.0, "instances_per_category": 4, "occluder_categories": []},
    )  # fmt: skip
    pool, specs = _scenes(cfg, 3, 40)
    mixed = 0
    for spec in specs:
        targets = spec.targets()
        radii = [pool[o.obj_id].radius for o in targets]
        assert len(targets) == 3 and max(radii) <= 4.0 * min(radii), radii
        cats = {o.category for o in targets}
        assert "bottle" not in cats or cats == {"bottle"}
        mixed += cats == {"car", "bus"}
    assert mixed > 0  # the ratio restricts the mix, it does not forbid one


def test_a_ratio_no_pool_reaches_samples_the_scenes_of_no_ratio():
    from synth.config import load_config

    base = {"categories": ["car", "bus", "bottle"], "targets_per_scene": [2, 3],
            "instances_per_category": 3, "occluder_categories": ["chair"]}  # fmt: skip
    _, free = _scenes(load_config(None, base), 5, 8)
    _, wide = _scenes(load_config(None, {**base, "target_size_ratio": 1e6}), 5, 8)
    assert wide == free
    # ... and a single-category preset's scenes are unchanged by a ratio its cars all meet
    cars = {**base, "categories": ["car"]}
    _, free = _scenes(load_config(None, cars), 5, 8)
    _, capped = _scenes(load_config(None, {**cars, "target_size_ratio": 2.0}), 5, 8)
    assert capped == free


@pytest.mark.parametrize("bad", [0.5, float("inf"), True])
def test_target_size_ratio_refuses_what_is_no_ratio(bad):
    from synth.config import load_config

    with pytest.raises(ConfigError, match="target_size_ratio"):
        load_config(None, {"target_size_ratio": bad})


# ------------------------------------------------------------------------------ rendered

#: base seeds whose 2 tiny scenes the checks below were measured on (2026-12-24): outdoor
#: seed 2 renders both (a motorbike behind a boat, a car behind a bus, a bus behind a bus
#: labelled target), indoor seed 0 both (a bottle behind a sofa, a monitor behind a chair)
SEEDS = {"outdoor": 2, "indoor": 0}


@pytest.fixture(scope="module", params=sorted(LISTS))
def rendered(request, tmp_path_factory):
    from synth.config import load_config
    from synth.pipeline import run

    preset = request.param
    out = tmp_path_factory.mktemp(preset) / "ds"
    cfg = load_config(PRESETS / f"{preset}.yaml", {"resolution": [64, 48], "samples": 1})
    run(cfg, out, scenes=2, base_seed=SEEDS[preset], workers=1, progress=False)
    return preset, out


@pytest.mark.bpy
@pytest.mark.slow
def test_mixed_preset_renders_several_categories_hiding_each_other_on_the_ground(rendered):
    from datasets.check import check_dataset

    preset, root = rendered
    allowed = set(LISTS[preset])
    info = records.read_dataset_info(root)
    assert info.generator["config"]["layout"] == "physical"
    target_cats: set[str] = set()
    cross = []  # (target category, occluder category, pixels) of other-category cover
    meshes: dict[int, trimesh.Trimesh] = {}
    frames = 0
    for scene in sorted(p for p in (root / "train").iterdir() if p.name.isdigit()):
        extras = json.loads((scene / "scene_gt_c2f.json").read_text())
        for frame in records.read_scene_labels(scene):
            frames += 1
            objs = frame.objects
            items = []
            for k, o in enumerate(objs):
                c = o.c2f
                assert c is not None
                assert c.category in allowed or (c.role == "occluder" and c.category == "generic")
                if c.role == "target":
                    target_cats.add(c.category)
                    for g, px in c.occluders.items():
                        if px > 0 and objs[g].c2f.category not in (c.category, "generic"):
                            cross.append((c.category, objs[g].c2f.category, px))
                if o.obj_id not in meshes:
                    meshes[o.obj_id] = trimesh.load(records.model_path(root, o.obj_id))
                m = meshes[o.obj_id]
                # BOP millimetres -> metres, then the instance's scale (occluders are scaled)
                v = np.asarray(m.vertices) / 1000.0 * extras[str(frame.im_id)][k]["scale"]
                world_from_obj = frame.camera.world_from_cam @ o.cam_from_obj
                lowest = se3.transform_points(world_from_obj, v)[:, 2].min()
                assert abs(lowest) < 1e-4, (scene.name, k, c.category, lowest)  # on the ground
                items.append((str(k), v, np.asarray(m.faces), world_from_obj))
            assert not colliding_pairs(items), scene.name
    assert frames == 2  # both scenes of the seed kept
    assert len(target_cats) >= 2, target_cats
    assert cross, "no target is hidden by an object of another category"
    assert check_dataset(root) == []
