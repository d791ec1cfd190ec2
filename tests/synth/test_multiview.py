"""views_per_scene: several camera views of one arranged scene (issue #29 item 1).

A tiny 2-scene x 3-view render (96 x 72, 4 spp, photo backdrops and a distractor): the views
agree on world poses (read as BOP files with plain json, independently of posecore.records),
c2f check passes (each view's labels project onto its masks, ratios agree with the masks) and
fails on a view moved by 1 mm, occlusion is measured per view, COCO export is exact per view;
views_per_scene 1 gives the same files, byte for byte, as a config without the key. The
sampler's views (no bpy): deterministic, view 0 unchanged, every target in every view."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from posecore import camera, records
from synth.config import ConfigError, load_config

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "configs" / "synth" / "tiny.yaml"
VIEWS = 3
#: the multi-view fixture: backdrops (which follow each view) and one distractor besides the
#: tiny preset's targets and occluders
MULTI = {"resolution": (96, 72), "backdrops": "builtin", "distractors": (1, 1)}


@pytest.fixture(scope="module")
def multiview(tmp_path_factory):
    from synth.pipeline import run

    out = tmp_path_factory.mktemp("multiview") / "ds"
    cfg = load_config(TINY, {**MULTI, "views_per_scene": VIEWS})
    summary = run(cfg, out, scenes=2, base_seed=5, workers=1, split="train", progress=False)
    return out, summary


def _bop_world_poses(scene: Path) -> dict[tuple[int, int], np.ndarray]:
    """{(im_id, gt_id): world_from_obj (4, 4), mm} read as BOP's readers do: row-major R, t in
    mm, x_cam = R_m2c x + t_m2c and x_cam = R_w2c x_world + t_w2c."""
    cams = json.loads((scene / "scene_camera.json").read_text())
    gts = json.loads((scene / "scene_gt.json").read_text())
    out = {}
    for key, objs in gts.items():
        c = cams[key]
        cam_from_world = np.eye(4)
        cam_from_world[:3, :3] = np.reshape(c["cam_R_w2c"], (3, 3))
        cam_from_world[:3, 3] = c["cam_t_w2c"]
        for gt_id, g in enumerate(objs):
            cam_from_obj = np.eye(4)
            cam_from_obj[:3, :3] = np.reshape(g["cam_R_m2c"], (3, 3))
            cam_from_obj[:3, 3] = g["cam_t_m2c"]
            out[(int(key), gt_id)] = np.linalg.inv(cam_from_world) @ cam_from_obj
    return out


@pytest.mark.bpy
@pytest.mark.slow
def test_views_agree_on_world_poses(multiview):
    out, summary = multiview
    assert summary.rendered == 2 and summary.images == 2 * VIEWS
    for scene in records.list_scenes(out, "train"):
        frames = records.read_scene_labels(scene)
        assert [fr.im_id for fr in frames] == list(range(VIEWS))
        # one K, N different cameras, the same objects (obj_ids in order) in every view
        for fr in frames[1:]:
            np.testing.assert_array_equal(fr.camera.K, frames[0].camera.K)
            assert not np.allclose(fr.camera.world_from_cam, frames[0].camera.world_from_cam)
            assert [o.obj_id for o in fr.objects] == [o.obj_id for o in frames[0].objects]
        poses = _bop_world_poses(scene)
        n = len(frames[0].objects)
        for gt_id in range(n):
            ref = poses[(0, gt_id)]
            for v in range(1, VIEWS):
                world = poses[(v, gt_id)]
                # full-precision JSON: agreement to rounding (positions in mm, ~10 m away)
                assert np.abs(world[:3, :3] - ref[:3, :3]).max() < 1e-12
                assert np.abs(world[:3, 3] - ref[:3, 3]).max() < 1e-8


@pytest.mark.bpy
@pytest.mark.slow
def test_check_passes_and_names_a_moved_view(multiview, tmp_path):
    from datasets.check import run_check

    out, _ = multiview
    report = run_check(out, show_progress=False)
    assert report.ok, report.format()
    assert report.images == 2 * VIEWS
    # every labelled object of every view projected onto its mask
    assert len(report.projections) == report.labelled
    assert min(score for _, score in report.projections) >= 0.9
    # Move view 1 of scene 0 by 1 mm: its objects' world poses now differ from view 0's.
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    cam_file = records.scene_dir(bad, "train", 0) / "scene_camera.json"
    cams = json.loads(cam_file.read_text())
    cams["1"]["cam_t_w2c"][0] += 1.0
    cam_file.write_text(json.dumps(cams))
    report = run_check(bad, project=False, show_progress=False)
    moved = [d for d in report.defects if "world pose" in d.message]
    n = len(records.read_scene_labels(records.scene_dir(bad, "train", 0))[1].objects)
    assert [d.path for d in moved] == ["train/000000/scene_gt.json"] * n
    assert moved[0].message.startswith("[1][0]: world pose")


@pytest.mark.bpy
@pytest.mark.slow
def test_occlusion_is_measured_per_view(multiview):
    out, _ = multiview
    for scene in records.list_scenes(out, "train"):
        frames = records.read_scene_labels(scene)
        W, H = 96, 72
        for fr in frames:
            for gt_id, o in enumerate(fr.objects):
                full = records.read_mask(records.mask_path(scene, fr.im_id, gt_id), (H, W))
                visib = records.read_mask(records.mask_path(scene, fr.im_id, gt_id, True), (H, W))
                if o.c2f.role != "target":
                    continue
                # requested levels hold in view 0 only; the other views are measured
                req = o.c2f.extra["requested_level"]
                if fr.im_id == 0 and req is not None:
                    assert o.c2f.level == req
                if fr.im_id > 0:
                    assert req is None
                # every hidden pixel of a target is hidden by a labelled object of this view
                # (never by the backdrop: it stands behind every object of each view)
                hidden = int(full.sum() - visib.sum())
                assert sum(o.c2f.occluders.values()) == hidden, (scene.name, fr.im_id, gt_id)
                assert full.any() and visib.any()
        # the views see the scene differently: some target's occlusion differs between views
    ratios = [
        [o.c2f.occ_ratio for o in fr.objects]
        for scene in records.list_scenes(out, "train")
        for fr in records.read_scene_labels(scene)
    ]
    assert len({json.dumps(r) for r in ratios}) == len(ratios)


@pytest.mark.bpy
@pytest.mark.slow
def test_coco_export_is_exact_per_view(multiview, tmp_path):
    from pycocotools.coco import COCO

    from datasets.export_coco import export_coco

    out, _ = multiview
    ann = tmp_path / "ann.json"
    export_coco(out, ann)
    coco = COCO(str(ann))
    images = coco.loadImgs(sorted(coco.getImgIds()))
    assert len(images) == 2 * VIEWS
    for img in images:
        scene = records.scene_dir(out, img["split"], img["scene_id"])
        fr = records.read_scene_labels(scene)[img["im_id"]]
        np.testing.assert_allclose(np.reshape(img["cam_K"], (3, 3)), fr.camera.K)
        anns = coco.loadAnns(coco.getAnnIds(imgIds=[img["id"]]))
        seen = [g for g, o in enumerate(fr.objects) if o.info.px_count_visib > 0]
        assert [a["gt_id"] for a in anns] == seen
        for a in anns:
            visib = records.read_mask(records.mask_path(scene, fr.im_id, a["gt_id"], True))
            np.testing.assert_array_equal(coco.annToMask(a).astype(bool), visib)
            assert a["obj_id"] == fr.objects[a["gt_id"]].obj_id


def _digests(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.name.startswith("synth_summary")
    }


@pytest.mark.bpy
@pytest.mark.slow
def test_one_view_is_byte_identical_to_no_key(tmp_path):
    from synth.pipeline import run

    over = {"resolution": (96, 72), "backdrops": "builtin", "roll_deg": (5.0, 20.0)}
    a, b = tmp_path / "without", tmp_path / "one"
    run(load_config(TINY, over), a, scenes=2, base_seed=5, workers=1, progress=False)
    cfg = load_config(TINY, {**over, "views_per_scene": 1})
    run(cfg, b, scenes=2, base_seed=5, workers=1, progress=False)
    da, db = _digests(a), _digests(b)
    assert len([k for k in da if k.endswith("/scene_gt.json")]) == 2
    assert da == db


# ----------------------------------------------------------------------------- no bpy


def _sample(overrides: dict, scene_id: int = 0):
    from synth.pool import build_pool
    from synth.sampler import bundled_hdris, sample_scene
    from synth.templates import load_template

    cfg = load_config(TINY, overrides)
    pool = build_pool(cfg, 5)
    return cfg, sample_scene(cfg, pool, load_template(cfg.template), bundled_hdris(), 5, scene_id)


@pytest.mark.bpy  # the sampler draws from bpy's bundled HDRIs (never skipped in CI)
def test_sampled_views_keep_view_0_and_see_every_target():
    from synth.sampler import bundled_hdris

    assert bundled_hdris(), "bpy's bundled HDRIs are not installed"
    for scene_id in range(4):
        _, one = _sample({"roll_deg": (0.0, 30.0)}, scene_id)
        cfg, many = _sample({"roll_deg": (0.0, 30.0), "views_per_scene": 4}, scene_id)
        assert one.views == [] and one.image_count() == 1
        assert len(many.views) == 3 and many.image_count() == 4
        # view 0 and the whole layout are the single-view scene's: the views draw from
        # streams of their own
        assert {**vars(many), "views": []} == vars(one)
        _, again = _sample({"roll_deg": (0.0, 30.0), "views_per_scene": 4}, scene_id)
        assert again.views == many.views  # seeded
        K = np.asarray(many.K)
        W, H = cfg.resolution
        for v in range(1, 4):
            world_from_cam = np.asarray(many.camera(v))
            R = world_from_cam[:3, :3]
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
            cam_from_world = np.linalg.inv(world_from_cam)
            assert world_from_cam[2, 3] > 0  # above the ground
            for o in many.targets():
                p = cam_from_world @ np.asarray(o.world_from_obj)[:, 3]
                assert p[2] > 0
                u, vv = camera.project(p[None, :3], K)[0]
                assert 0 <= u <= W - 1 and 0 <= vv <= H - 1, (scene_id, v, u, vv)
            assert many.requested_level(many.targets()[0], v) is None
        assert many.requested_level(many.targets()[0], 0) == many.targets()[0].level


def test_views_config_is_validated():
    with pytest.raises(ConfigError, match=r"views_per_scene: expected an integer in \[1, 100\]"):
        load_config(TINY, {"views_per_scene": 0})
    with pytest.raises(ConfigError, match="views_per_scene: 3 with occlusion.level ladder"):
        load_config(TINY, {"views_per_scene": 3, "occlusion.level": "ladder"})
    assert load_config(TINY).views_per_scene == 1


def test_ladder_with_views_exits_2_with_one_line(tmp_path, capsys):
    from synth.cli import main

    config = tmp_path / "views.yaml"
    config.write_text(TINY.read_text() + "views_per_scene: 2\n")
    out = tmp_path / "out"
    code = main(["--config", str(config), "--out", str(out), "--occlusion-level", "ladder"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "views_per_scene: 2 with occlusion.level ladder" in err[0]
    assert not out.exists()
