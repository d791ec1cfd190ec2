"""Occlusion ladders (`occlusion.level: ladder`): each scene once per level with everything but
the occluders fixed.

bpy-free: the sampled specs of levels 0-3 of one seed share targets, camera, lights, world and
Cycles seed (the occluder sets come from streams of their own), and a ladder's occluders are
those of the single-level scenes. bpy: a rendered ladder keeps the targets' poses and amodal
masks in every image, meets each image's level, marks `ladder`, leaves the pixels away from
the occluders unchanged, and its image of level L is pixel for pixel the scene that
`--occlusion-level L` renders of the same seed.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from posecore import records
from synth.config import ConfigError, load_config
from synth.pool import build_pool
from synth.sampler import sample_scene
from synth.templates import load_template

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"
HDRIS = [f"hdri_{i}.exr" for i in range(8)]


def _spec(level: str, scene: int = 0, seed: int = 5):
    cfg = load_config(TINY, {"occlusion.level": level, "targets_per_scene": (2, 2)})
    return sample_scene(cfg, build_pool(cfg, seed), load_template(cfg.template), HDRIS, seed, scene)


def _without_occluders(spec) -> dict:
    d = dataclasses.asdict(spec)
    d["objects"] = [o for o in d["objects"] if o["role"] == "target"]
    for o in d["objects"]:
        o["level"] = None
    d["ladder"] = None
    return d


def _occluders(spec, image=None) -> list[dict]:
    keep = ("obj_id", "instance", "aimed_at", "materials")
    return [
        {k: v for k, v in dataclasses.asdict(o).items() if k in keep}
        for o in spec.objects
        if o.role == "occluder" and (image is None or o.image == image)
    ]


@pytest.mark.parametrize("scene", [0, 1, 2])
def test_levels_of_one_seed_differ_only_in_their_occluders(scene):
    specs = {lvl: _spec(lvl, scene) for lvl in ("0", "1", "2", "3", "ladder")}
    base = _without_occluders(specs["0"])
    for lvl, spec in specs.items():
        assert _without_occluders(spec) == base, lvl
    assert not _occluders(specs["0"])
    assert specs["ladder"].ladder == [0, 1, 2, 3]
    for image, lvl in enumerate(("0", "1", "2", "3")):
        assert _occluders(specs["ladder"], image) == _occluders(specs[lvl])
        if lvl != "0":
            assert _occluders(specs[lvl])  # 1-2 occluders per target


def test_ladder_levels_validated():
    with pytest.raises(ConfigError, match="occlusion.levels"):
        load_config(TINY, {"occlusion.level": "ladder", "occlusion.levels": [0, 1, 1]})
    with pytest.raises(ConfigError, match="occlusion.levels"):
        load_config(TINY, {"occlusion.level": "ladder", "occlusion.levels": [0, 5]})


# ------------------------------------------------------------------------------ rendered

#: One ladder: its 4 images and the 2 single-level scenes of its seed (levels 0 and 2, both
#: met at the first layout at seed 5) carry every check below; 3 of each took 2x the CPU.
SCENES = 1
#: the splits of the one `c2f synth` call (--split l{level}): the ladder first, as before
LADDER = "lladder"


@pytest.fixture(scope="module")
def ladders(tmp_path_factory):
    """The ladder and the two single-level splits of the same seed, rendered by one call
    (one Blender worker start instead of three: tests/synth/test_synth_splits.py shows the
    files are those of one call per level)."""
    out = tmp_path_factory.mktemp("ladder") / "ds"
    cmd = [sys.executable, "-m", "c2f", "synth", "--config", str(TINY), "--out", str(out),
           "--scenes", str(SCENES), "--seed", "5", "--workers", "1", "--quiet",
           "--occlusion-level", "ladder,0,2", "--split", "l{level}"]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=600)
    return out


def _scenes(out: Path, split: str) -> list[Path]:
    return sorted(p for p in (out / split).iterdir() if p.name.isdigit())


def _c2f(scene: Path) -> dict:
    return json.loads((scene / "scene_gt_c2f.json").read_text())


def _mask(scene: Path, im: int, gt: int, visible=False) -> np.ndarray:
    return cv2.imread(str(records.mask_path(scene, im, gt, visible=visible)), 0) > 0


@pytest.mark.bpy
def test_ladder_images_keep_targets_and_meet_each_level(ladders):
    scenes = _scenes(ladders, LADDER)
    assert scenes, "no ladder kept"
    for scene in scenes:
        gt = json.loads((scene / "scene_gt.json").read_text())
        c2f = _c2f(scene)
        assert sorted(gt) == ["0", "1", "2", "3"]
        targets = [k for k, o in enumerate(c2f["0"]) if o["role"] == "target"]
        assert targets == list(range(len(targets)))
        for im in range(4):
            for k in targets:
                o = c2f[str(im)][k]
                assert o["ladder"] == int(scene.name)
                assert o["requested_level"] == im and o["level"] == im
                assert gt[str(im)][k] == gt["0"][k]  # same obj_id and pose
                assert np.array_equal(_mask(scene, im, k), _mask(scene, 0, k))
        assert len(gt["0"]) == len(targets)  # level 0: no occluders


@pytest.mark.bpy
def test_ladder_pixels_change_only_near_the_occluders(ladders):
    for scene in _scenes(ladders, LADDER):
        gt = json.loads((scene / "scene_gt.json").read_text())
        base = cv2.imread(str(records.rgb_path(scene, 0))).astype(int)
        for im in (1, 2, 3):
            footprint = np.zeros(base.shape[:2], bool)
            for k, o in enumerate(_c2f(scene)[str(im)]):
                if o["role"] == "occluder":
                    footprint |= _mask(scene, im, k)
            near = cv2.dilate(footprint.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
            img = cv2.imread(str(records.rgb_path(scene, im))).astype(int)
            same = (img == base).all(axis=2)
            assert not same[footprint].all()  # the occluders show
            # away from the footprint only shadows and inter-reflections may differ (in the
            # tiny preset's bright studio a shadow can take a fifth of the image)
            assert same[~near].mean() > 0.6, (scene.name, im, same[~near].mean())
            assert np.median(np.abs(img - base)[~near]) == 0
            assert len(gt[str(im)]) > len(gt["0"])


def _source(gt: dict, c2f: dict) -> dict:
    """A scene_gt entry with the pool model (and scale) that a scaled instance was made of."""
    return {**gt, "obj_id": c2f.get("source_obj_id", gt["obj_id"]),
            "source_scale": c2f.get("source_scale", c2f["scale"])}  # fmt: skip


@pytest.mark.bpy
def test_ladder_image_is_the_single_level_scene_of_the_same_seed(ladders):
    compared = 0
    for scene in _scenes(ladders, LADDER):
        attempt = _c2f(scene)["0"][0]["attempt"]
        for lvl in (0, 2):
            single = ladders / f"l{lvl}" / scene.name
            if not single.is_dir() or _c2f(single)["0"][0]["attempt"] != attempt:
                continue  # that level alone was met at another attempt: another layout
            a = cv2.imread(str(records.rgb_path(scene, lvl)))
            b = cv2.imread(str(records.rgb_path(single, 0)))
            assert np.array_equal(a, b), (scene.name, lvl)
            gt_a = json.loads((scene / "scene_gt.json").read_text())[str(lvl)]
            gt_b = json.loads((single / "scene_gt.json").read_text())["0"]
            # a scaled occluder is a model of its own per split, scene and object
            # (synth.obj_ids.scaled_obj_id): the same scaled model under another obj_id
            a = [_source(g, c) for g, c in zip(gt_a, _c2f(scene)[str(lvl)], strict=True)]
            b = [_source(g, c) for g, c in zip(gt_b, _c2f(single)["0"], strict=True)]
            assert a == b
            for ga, gb in zip(gt_a, gt_b, strict=True):
                ply_a = records.model_path(ladders, ga["obj_id"]).read_bytes()
                assert ply_a == records.model_path(ladders, gb["obj_id"]).read_bytes()
            compared += 1
    assert compared >= 2


@pytest.mark.bpy
def test_ladder_dataset_passes_check(ladders):
    run = subprocess.run(
        [sys.executable, "-m", "c2f", "check", str(ladders)], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stdout + run.stderr
