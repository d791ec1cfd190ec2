"""User meshes beside built-in shapes (issue #28 item 5): with `meshes:` set, a category without
a folder falls back to its procedural shapes with a one-line notice; a folder without a usable
mesh is still an error. One tiny render (a user-mesh car, built-in bottles) passes `c2f check`,
and its dataset.json labels the bottle zinf, which `c2f eval` scores modulo."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from datasets import check
from infer import predictions as preds
from infer.evaluate import evaluate
from posecore import records, se3
from synth.config import load_config
from synth.objects import load_user_meshes
from synth.pipeline import run
from synth.pool import build_pool

# One target a scene: targets of a scene share the camera distance, so a bottle beside a car
# would be a few pixels tall; alone it fills its apparent size.
TINY = {"resolution": [160, 120], "samples": 2, "instances_per_category": 2,
        "occluder_categories": ["chair"], "targets_per_scene": [1, 1], "layout": "stress",
        "restart_every": 3, "occlusion": {"level": "0", "max_tries": 4}}  # fmt: skip


def _meshes(tmp_path):
    """A user mesh folder holding cars only: a box car as .obj and a lower one as .ply."""
    root = tmp_path / "meshes"
    (root / "car").mkdir(parents=True)
    trimesh.creation.box(extents=(1.8, 4.2, 1.4)).export(root / "car" / "box.obj")
    trimesh.creation.box(extents=(1.7, 3.9, 1.2)).export(root / "car" / "low.ply")
    return root


def test_a_category_without_a_folder_gets_its_built_in_shapes(tmp_path):
    root = _meshes(tmp_path)
    cfg = load_config(None, {**TINY, "categories": ["car", "bottle"], "meshes": str(root)})
    pool = build_pool(cfg, 5)
    assert pool.fallback == {"bottle": root / "bottle"}
    assert [e.instance for e in pool.by_category["car"]] == ["box.obj", "low.ply"]
    assert [e.source.kind for e in pool.by_category["car"]] == ["user", "user"]
    # The very bottles a built-in-only pool of the same seed has.
    builtin = build_pool(load_config(None, {**TINY, "categories": ["car", "bottle"]}), 5)
    assert [e.source for e in pool.by_category["bottle"]] == [
        e.source for e in builtin.by_category["bottle"]
    ]
    # load_user_meshes itself: still an error unless asked to report the missing folder.
    with pytest.raises(ValueError, match=r"no folder for 'bottle'"):
        load_user_meshes(root, categories=["car", "bottle"])
    read = load_user_meshes(root, categories=["car", "bottle"], missing_ok=True)
    assert sorted(read) == ["car"] and read.missing == {"bottle": root / "bottle"}


def test_what_cannot_fall_back_is_still_an_error(tmp_path):
    root = _meshes(tmp_path)
    (root / "bottle").mkdir()  # a folder that exists but holds no mesh
    cfg = load_config(None, {**TINY, "categories": ["car", "bottle"], "meshes": str(root)})
    with pytest.raises(ValueError, match=r"no mesh file .* in .*meshes/bottle"):
        build_pool(cfg, 5)
    (root / "bottle" / "bad.obj").write_text("this is no mesh\n")
    with pytest.warns(UserWarning), pytest.raises(ValueError, match=r"no readable mesh in"):
        build_pool(cfg, 5)
    # A category with no built-in shapes cannot fall back.
    cfg = load_config(None, {**TINY, "categories": ["car", "mug"], "meshes": str(root)})
    with pytest.raises(ValueError, match=r"no folder for 'mug': missing .*meshes/mug, and 'mug' "
                       r"has no built-in shapes"):  # fmt: skip
        build_pool(cfg, 5)
    # Mesh settings for a category without a folder say that a folder was meant.
    sofa = {"sofa": {"up_axis": "+y", "front_axis": "+z"}}
    cfg = load_config(
        None, {**TINY, "categories": ["car", "sofa"], "meshes": str(root), "mesh_settings": sofa}
    )
    with pytest.raises(ValueError, match=r"settings: given for \['sofa'\], which have no folder"):
        build_pool(cfg, 5)


@pytest.mark.bpy
@pytest.mark.slow(seconds=40)
def test_mixed_render_passes_check_with_one_notice(tmp_path, capsys):
    root = _meshes(tmp_path)
    cfg = load_config(None, {**TINY, "categories": ["car", "bottle"], "meshes": str(root)})
    out = tmp_path / "ds"
    summary = run(cfg, out, scenes=2, base_seed=1, workers=1, split="test", progress=False)
    err = capsys.readouterr().err
    notices = [line for line in err.splitlines() if "no mesh folder" in line]
    assert notices == [
        f"c2f synth: no mesh folder {root / 'bottle'} for 'bottle': using its built-in shapes"
    ]
    assert summary.rendered == 2, summary
    # Both kinds of target were rendered (seed 1: a car scene and a bottle scene), each large
    # enough for the check's projection test to mean something.
    assert summary.targets_per_category == {"bottle": 1, "car": 1}
    for scene in records.list_scenes(out, "test"):
        gt_info = records.read_json(scene / "scene_gt_info.json")
        assert gt_info["0"][0]["px_count_visib"] > 150, scene
    info = records.read_dataset_info(out)
    assert {m.instance for m in info.models.values() if m.category == "car"} == {
        "box.obj",
        "low.ply",
    }
    assert info.categories["bottle"].symmetry == "zinf"
    assert info.categories["car"].symmetry == "none"
    assert check.main([str(out)]) == 0, capsys.readouterr()

    # c2f eval on the rendered labels: every target predicted turned by 2 rad about its own
    # z axis. The bottles (zinf) score 0; the cars (none) 2 rad.
    turn = se3.make_transform(se3.rotation_about("z", 2.0), [0.0, 0.0, 0.0])
    images = []
    for scene in records.list_scenes(out, "test"):
        for fr in records.read_scene_labels(scene):
            objs = [
                preds.PredictedObject(o.c2f.category, 1.0, o.cam_from_obj @ turn)
                for o in fr.objects
                if o.c2f.role == "target"
            ]
            images.append(preds.ImagePrediction("test", int(scene.name), fr.im_id, "", 0.1, objs))
    pred = tmp_path / "pred.json"
    preds.write(pred, images, "ckpt", ["bottle", "car"])
    m = evaluate(pred, out)["per_category"]
    assert m["bottle"]["n"] >= 1 and m["bottle"]["acc_pi18"] == 1.0
    assert m["bottle"]["median_rot_err_deg"] == pytest.approx(0.0, abs=1e-4)
    assert m["bottle"]["median_add"] == pytest.approx(0.0, abs=1e-6)
    assert m["car"]["median_rot_err_deg"] == pytest.approx(math.degrees(2.0), abs=1e-4)
    assert np.isfinite(m["car"]["median_add"]) and m["car"]["median_add"] > 0.5
