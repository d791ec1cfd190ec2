"""`c2f import`: PASCAL3D+ (both subsets), ObjectNet3D, OccludedPASCAL3D+ and BOP fixtures in
their own layouts (testing.source_datasets) imported into our format and read back."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from datasets.importers import cli
from datasets.importers.bop import OTHER_CATEGORY, import_bop, parse_category_map
from datasets.importers.common import DatasetImportError, read_off
from datasets.importers.objectnet3d import import_objectnet3d
from datasets.importers.occluded_pascal3d import import_occluded_pascal3d, load_occlusion_annotation
from datasets.importers.pascal3d import (
    import_pascal3d,
    pascal3d_intrinsics,
    viewpoint_from_annotation,
)
from datasets.importers.pascal3d_record import AnnotationError, load_record
from posecore import camera, records, se3
from posecore.cuboid import cuboid_bounds
from posecore.pascal3d import project_pascal3d, to_cam_from_obj
from testing import source_datasets as F

ROOT = Path(__file__).resolve().parents[2]


def _objects(root: Path, split: str):
    """(scene, frame, gt_id, object) of every object of a split."""
    for scene in records.list_scenes(root, split):
        for fr in records.read_scene_labels(scene):
            for gt_id, obj in enumerate(fr.objects):
                yield scene, fr, gt_id, obj


def _model_vertices(root: Path, obj_id: int) -> np.ndarray:
    mesh = trimesh.load(records.model_path(root, obj_id), force="mesh", process=False)
    return np.asarray(mesh.vertices, float) * 1e-3  # BOP mm -> code units


# --------------------------------------------------------------------------- PASCAL3D+


def test_labels_reproduce_the_pascal3d_projection(imported):
    """The written (K, R, t) project the written CAD model where the published PASCAL3D+
    formula puts it (raw viewpoint, px, py 1-based -> 0-based): under 0.5 px for an object at
    the image centre, within 1% of the object's image size elsewhere."""
    root = imported["pascal3d"]
    seen = set()
    for _, fr, _, obj in _objects(root, "train"):
        if obj.cam_from_obj is None:
            continue
        name = Path(obj.c2f.extra["source"]["image"]).stem
        folder, _, (w, h), objs = F.P3D_IMAGES[name]
        cls, cad, raw = objs[obj.c2f.extra["source"]["object_index"]]
        assert obj.c2f.extra["pascal3d_raw"]["azimuth"] == raw["azimuth"]  # kept as in the file
        np.testing.assert_allclose(fr.camera.K, pascal3d_intrinsics(w, h, 3000.0))
        assert fr.camera.K[0, 2] == (w - 1) / 2 and fr.camera.K[1, 2] == (h - 1) / 2
        v_model = _model_vertices(root, obj.obj_id)
        v_cad, _ = F.box_vertices(cls, cad)
        np.testing.assert_allclose(v_model, v_cad, atol=1e-5)  # CAD frame kept, float32 mm
        ref = project_pascal3d(v_cad, F.raw_viewpoint(raw))
        got = camera.project(se3.transform_points(obj.cam_from_obj, v_model), fr.camera.K)
        err = float(np.linalg.norm(got - ref, axis=1).max())
        origin = camera.project(obj.cam_from_obj[None, :3, 3], fr.camera.K)[0]
        np.testing.assert_allclose(origin, [raw["px"] - 1, raw["py"] - 1], atol=1e-9)
        if name == "n02958343_centre":
            assert err < 0.5, err
            seen.add("centre")
        else:
            size = float(np.ptp(ref, axis=0).max())
            assert err < 0.01 * size, (name, err, size)
            seen.add("elsewhere")
    assert seen == {"centre", "elsewhere"}


def test_off_centre_conversion_on_full_size_images(rng):
    """The same bound on PASCAL3D+-sized images (500 x 375, f = 3000) with objects near the
    corners, where the ray correction matters most."""
    w, h = 500, 375
    K = pascal3d_intrinsics(w, h, 3000.0)
    v_cad, _ = F.box_vertices("car", 1)
    v_cad = v_cad / 4.0  # a unit-length car, as PASCAL3D+'s normalised CAD models
    for _ in range(40):
        raw = {
            "azimuth": rng.uniform(0, 360),
            "elevation": rng.uniform(-10, 60),
            "theta": rng.uniform(-20, 20),
            "distance": rng.uniform(6, 20),
            "px": rng.choice([rng.uniform(30, 90), rng.uniform(410, 470)]),
            "py": rng.choice([rng.uniform(30, 80), rng.uniform(300, 350)]),
            "focal": 1.0,
            "viewport": 3000.0,
        }
        vp, defaults = viewpoint_from_annotation(raw)
        assert defaults == []
        T = to_cam_from_obj(vp, K)
        ref = project_pascal3d(v_cad, F.raw_viewpoint(raw))
        got = camera.project(se3.transform_points(T, v_cad), K)
        size = float(np.ptp(ref, axis=0).max())
        assert np.linalg.norm(got - ref, axis=1).max() < 0.01 * size


def test_viewpoint_conversion_units_and_defaults():
    vp, defaults = viewpoint_from_annotation(
        {"azimuth": 370.0, "elevation": 30.0, "theta": 190.0, "distance": 5.0, "px": 11.0,
         "py": 21.0, "focal": 1.0, "viewport": 3000.0}
    )  # fmt: skip
    assert math.isclose(vp.azimuth, math.radians(10.0))
    assert math.isclose(vp.elevation, math.radians(30.0))
    assert math.isclose(vp.theta, math.radians(-170.0))
    assert (vp.px, vp.py, vp.focal, vp.distance) == (10.0, 20.0, 3000.0, 5.0)
    # The release toolbox's fallbacks: coarse angles, focal 1, the release's viewport.
    vp, defaults = viewpoint_from_annotation(
        {"azimuth_coarse": 90.0, "elevation_coarse": 0.0, "theta": 0.0, "distance": 5.0,
         "px": 1.0, "py": 1.0}, default_viewport=2000.0
    )  # fmt: skip
    assert vp.focal == 2000.0 and vp.azimuth == pytest.approx(math.pi / 2)
    assert set(defaults) == {"azimuth=azimuth_coarse", "elevation=elevation_coarse", "focal=1",
                             "viewport=2000"}  # fmt: skip
    assert viewpoint_from_annotation({"azimuth": 1.0, "distance": 0.0}) == (None, [])
    assert viewpoint_from_annotation(None) == (None, [])
    with pytest.raises(AnnotationError, match="viewpoint.px: missing field"):
        viewpoint_from_annotation({"azimuth": 1, "elevation": 1, "theta": 0, "distance": 3})


def test_record_with_one_object_and_with_an_array_of_objects(sources):
    ann = sources["pascal3d"] / "Annotations" / "car_imagenet"
    one = load_record(ann / "n02958343_centre.mat")
    two = load_record(ann / "n02958343_corner.mat")
    assert len(one.objects) == 1 and len(two.objects) == 2
    assert (one.width, one.height, one.filename) == (96, 72, "n02958343_centre.JPEG")
    assert two.objects[0].cad_index == 2 and two.objects[0].viewpoint["azimuth"] == 300.0
    voc = load_record(sources["pascal3d"] / "Annotations" / "car_pascal" / f"{F.VOC_IMAGE}.mat")
    assert [o.category for o in voc.objects] == ["car", "bus", "person"]
    assert voc.objects[2].viewpoint is None  # an empty [] viewpoint


def test_unlabelled_objects_are_kept(imported):
    objs = {
        (Path(o.c2f.extra["source"]["image"]).stem, o.c2f.extra["source"]["object_index"]): o
        for _, _, _, o in _objects(imported["pascal3d"], "train")
    }
    coarse = objs[("n02958343_corner", 1)]
    assert coarse.cam_from_obj is None and coarse.c2f.viewpoint is None
    assert coarse.c2f.extra["pascal3d_raw"]["distance"] == 0.0
    assert coarse.obj_id == 3001 and coarse.c2f.instance == "01"
    nopx = objs[("n02958343_nopx", 0)]
    assert nopx.cam_from_obj is None
    summary = imported["pascal3d_summary"]
    assert summary.unlabelled == 2 and summary.labelled == 3
    assert any("n02958343_nopx.mat" in w.path and "px" in w.reason for w in summary.warnings)


def test_bad_items_are_skipped_named_and_counted(sources, tmp_path, capsys):
    out = tmp_path / "ds"
    argv = ["pascal3d", "--root", str(sources["pascal3d"]), "--out", str(out), "--split", "train"]
    assert cli.main(argv) == 0
    cap = capsys.readouterr()
    assert "n02958343_nosize.mat: bad annotation: record.size: missing field" in cap.err
    assert "n02958343_badjpg.JPEG: bad image: image fails to decode" in cap.err
    assert "skipped 2 item(s): 1 bad image, 1 bad annotation" in cap.out
    assert "4 image(s)" in cap.out
    # The run continued past them: every good image of the list has its scene.
    assert len(records.list_scenes(out, "train")) == 4


def test_not_a_release_and_unknown_category_are_errors(sources, tmp_path, capsys):
    bogus = tmp_path / "not_a_release"
    bogus.mkdir()
    with pytest.raises(DatasetImportError, match="not a PASCAL3D.* release"):
        import_pascal3d(bogus, tmp_path / "o1")
    argv = ["pascal3d", "--root", str(bogus), "--out", str(tmp_path / "o1")]
    assert cli.main(argv) == 2  # bad input: one line naming the folder, nothing written
    err = capsys.readouterr().err
    assert err.startswith("c2f import pascal3d: error: ") and str(bogus) in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "o1").exists()
    with pytest.raises(DatasetImportError, match=r"sheep_imagenet: category 'sheep' is not in"):
        import_pascal3d(sources["pascal3d"], tmp_path / "o2", categories=["sheep"])
    # A category with CAD models but no annotations of the subset is not in it either.
    with pytest.raises(DatasetImportError, match="'aeroplane' is not in"):
        import_pascal3d(sources["pascal3d"], tmp_path / "o2", categories=["aeroplane"])
    with pytest.raises(DatasetImportError, match="_imagenet_test.txt: image list"):
        import_pascal3d(sources["pascal3d"], tmp_path / "o3", split="test")
    assert not (tmp_path / "o2").exists() and not (tmp_path / "o3").exists()


def test_models_units_obj_ids_and_category_cuboid(imported):
    root = imported["pascal3d"]
    info = records.read_dataset_info(root)
    assert info.length_unit == "pascal3d_cad_unit" and info.generator["approximate_models"]
    # obj_id = 1000 * rank among the release's CAD folders (aeroplane, bus, car) + cad_index.
    assert {k: (m.category, m.instance) for k, m in info.models.items()} == {
        2000: ("bus", ""),
        2001: ("bus", "01"),
        3000: ("car", ""),
        3001: ("car", "01"),
        3002: ("car", "02"),
    }
    cad = [F.box_vertices("car", 1)[0], F.box_vertices("car", 2)[0]]
    lo, hi = cuboid_bounds(cad, coverage=0.99)
    np.testing.assert_allclose(info.categories["car"].cuboid_lower, lo)
    np.testing.assert_allclose(info.categories["car"].cuboid_upper, hi)
    raw_mm = trimesh.load(records.model_path(root, 3002), process=False).vertices
    np.testing.assert_allclose(raw_mm, cad[1] * 1000.0, atol=1e-3)  # 1 CAD unit = 1000 in BOP
    models_info = json.loads((root / "models" / "models_info.json").read_text())
    assert set(models_info) == {"2001", "3001", "3002"}
    assert models_info["3001"]["size_y"] == pytest.approx(4000.0, abs=1e-2)
    assert info.generator["splits"]["train"]["images"] == 4


def test_pascal_subset_merges_an_image_listed_under_two_categories(sources, tmp_path):
    out = tmp_path / "voc"
    s = import_pascal3d(sources["pascal3d"], out, split="train", subset="pascal")
    assert (s.written, s.objects, s.labelled, s.dropped_objects) == (1, 2, 2, 2)  # 2 persons
    (scene,) = records.list_scenes(out, "train")
    (fr,) = records.read_scene_labels(scene)
    assert [o.c2f.category for o in fr.objects] == ["bus", "car"]
    assert records.find_rgb(scene, 0).name == "000000.jpg"
    src = sources["pascal3d"] / "Images" / "car_pascal" / f"{F.VOC_IMAGE}.jpg"
    assert records.find_rgb(scene, 0).read_bytes() == src.read_bytes()  # bytes kept


def test_resume_overwrite_and_option_mismatch(sources, tmp_path):
    out = tmp_path / "val"
    s = import_pascal3d(sources["pascal3d"], out, split="val")
    assert (s.written, s.kept) == (2, 0)
    s = import_pascal3d(sources["pascal3d"], out, split="val")
    assert (s.written, s.kept) == (0, 2)
    shutil.rmtree(records.scene_dir(out, "val", 1))  # as if interrupted
    s = import_pascal3d(sources["pascal3d"], out, split="val")
    assert (s.written, s.kept) == (1, 1)
    s = import_pascal3d(sources["pascal3d"], out, split="train")  # a second split: same options
    assert s.written == 4
    info = records.read_dataset_info(out)
    assert set(info.generator["splits"]) == {"train", "val"}
    with pytest.raises(DatasetImportError, match="written by another import"):
        import_pascal3d(sources["pascal3d"], out, split="val", categories=["car"])
    s = import_pascal3d(sources["pascal3d"], out, split="val", categories=["car"], overwrite=True)
    assert (s.written, s.kept) == (2, 0)
    assert not (out / "train").exists()  # the earlier import's splits are gone
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetImportError, match="not empty"):
        import_pascal3d(sources["pascal3d"], tmp_path / "full", split="val")


def test_read_off_variants(tmp_path):
    p = tmp_path / "a.off"
    p.write_text("OFF4 1 0\n# a comment\n0 0 0\n1 0 0\n1 1 0\n0 1 0 # colour ignored\n4 0 1 2 3\n")
    v, f = read_off(p)
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2], [0, 2, 3]]
    p.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n")
    with pytest.raises(ValueError, match="a.off: expected 3 vertices"):
        read_off(p)


# --------------------------------------------------------------------------- ObjectNet3D


def test_objectnet3d_import(sources, tmp_path):
    out = tmp_path / "on3d"
    s = import_objectnet3d(sources["objectnet3d"], out, categories=["car", "chair"])
    assert (s.written, s.objects, s.labelled) == (2, 3, 3) and not s.skipped
    for _, fr, _, obj in _objects(out, "train"):
        raw = obj.c2f.extra["pascal3d_raw"]
        assert fr.camera.K[0, 0] == 2000.0  # ObjectNet3D's viewport
        origin = camera.project(obj.cam_from_obj[None, :3, 3], fr.camera.K)[0]
        np.testing.assert_allclose(origin, [raw["px"] - 1, raw["py"] - 1], atol=1e-9)
        if "viewport" not in raw:
            assert obj.c2f.extra["pascal3d_defaults"] == ["viewport=2000"]
    only_car = import_objectnet3d(sources["objectnet3d"], tmp_path / "car", categories=["car"])
    # The chair-only image is passed over silently; both chairs are counted as dropped.
    assert (only_car.written, only_car.skipped, only_car.dropped_objects) == (1, [], 2)
    with pytest.raises(DatasetImportError, match=r"CAD/off/sheep: category 'sheep'"):
        import_objectnet3d(sources["objectnet3d"], tmp_path / "x", categories=["sheep"])
    with pytest.raises(DatasetImportError, match="not an ObjectNet3D folder"):
        import_objectnet3d(sources["pascal3d"], tmp_path / "y")


# --------------------------------------------------------------------------- OccludedPASCAL3D+


def test_occluded_pascal3d_links_labels_and_writes_masks(sources, imported, tmp_path):
    root = imported["occluded"]
    s = imported["occluded_summary"]
    assert (s.written, s.labelled, s.skipped) == (4, 4, [])
    val = tmp_path / "val"
    import_pascal3d(sources["pascal3d"], val, split="val", categories=["car"])
    plain = {
        Path(o.c2f.extra["source"]["image"]).stem: o.cam_from_obj
        for _, _, _, o in _objects(val, "val")
    }
    levels = []
    for scene, _, gt_id, obj in _objects(root, "val"):
        occ = obj.c2f.extra["occluded_pascal3d"]
        name = Path(occ["source"]).stem
        np.testing.assert_allclose(obj.cam_from_obj, plain[name], atol=1e-12)
        full = records.read_mask(records.mask_path(scene, 0, gt_id))
        visib = records.read_mask(records.mask_path(scene, 0, gt_id, visible=True))
        np.testing.assert_array_equal(full, sources["p3d_masks"][name])
        assert not (visib & ~full).any()
        want = sources["occluded_ratios"][(occ["folder"], name)]
        assert obj.c2f.occ_ratio == pytest.approx(want, abs=1e-12)
        assert obj.c2f.level == occ["fg_level"] == occ["bg_level"]
        assert obj.info.px_count_all == full.sum() and obj.info.px_count_visib == visib.sum()
        levels.append(obj.c2f.level)
        img = records.find_rgb(scene, 0)
        assert (
            img.read_bytes()
            == (sources["occluded"] / obj.c2f.extra["source"]["image"]).read_bytes()
        )
    assert sorted(levels) == [1, 1, 2, 3]
    two = import_occluded_pascal3d(
        sources["occluded"], sources["pascal3d"], tmp_path / "l2", levels=[2]
    )
    assert two.written == 1
    with pytest.raises(DatasetImportError, match="category 'bus' is not in this Occluded"):
        import_occluded_pascal3d(
            sources["occluded"], sources["pascal3d"], tmp_path / "b", categories=["bus"]
        )
    with pytest.raises(DatasetImportError, match="not a PASCAL3D.* release"):
        import_occluded_pascal3d(sources["occluded"], tmp_path, tmp_path / "c")


def test_occlusion_annotation_is_read_without_unpickling(sources, tmp_path):
    npz = sources["occluded"] / "annotations" / "carFGL1_BGL1" / "n02958343_val1.npz"
    ann = load_occlusion_annotation(npz)  # occluder_box is a pickled object array: untouched
    assert ann.mask.dtype == bool and ann.mask.shape == (72, 96)
    bad = tmp_path / "bad.npz"
    np.savez(bad, source="x.JPEG", mask=np.zeros((4, 4), np.uint8))
    with pytest.raises(AnnotationError, match="missing key 'occluder_mask'"):
        load_occlusion_annotation(bad)
    np.savez(bad, source="x.JPEG", mask=np.array([None], dtype=object), occluder_mask=np.zeros(3))
    with pytest.raises(AnnotationError, match="bad.npz"):
        load_occlusion_annotation(bad)


# --------------------------------------------------------------------------- BOP


def test_bop_round_trip(sources, imported):
    out, src = imported["bop"], sources["bop"]
    exp = sources["bop_expected"]
    s = imported["bop_summary"]
    assert (s.written, s.objects, s.labelled) == (1, 2, 2)
    info = records.read_dataset_info(out)
    assert info.length_unit == "m" and set(info.categories) == {"box", OTHER_CATEGORY}
    assert info.models[1].category == "box" and info.models[2].category == OTHER_CATEGORY
    for f in ("obj_000001.ply", "obj_000002.ply"):
        assert (out / "models" / f).read_bytes() == (src / "models" / f).read_bytes()
    scene = records.scene_dir(out, "test", 3)  # scene ids kept
    (fr,) = records.read_scene_labels(scene)
    np.testing.assert_allclose(fr.camera.K, F.BOP_K)
    # the EXR is metres; the BOP depth PNG written beside it has its own scale (the source's
    # 0.1 mm here), which scene_camera.json states
    png = records.depth_png_path(scene, 0)
    assert fr.camera.depth_scale == records.depth_png_scale(png) == 0.1
    for gt_id, (obj, obj_id) in enumerate(zip(fr.objects, (1, 2), strict=True)):
        assert obj.obj_id == obj_id
        np.testing.assert_allclose(obj.cam_from_obj, exp["poses"][obj_id], atol=1e-12)
        full = records.read_mask(records.mask_path(scene, 0, gt_id))
        visib = records.read_mask(records.mask_path(scene, 0, gt_id, visible=True))
        np.testing.assert_array_equal(full, exp["full"][obj_id])
        np.testing.assert_array_equal(visib, exp["visib"][obj_id])
        assert obj.info.px_count_visib == visib.sum()
    assert (exp["visib"][2] != exp["full"][2]).any()  # box 1 occludes object 2
    box, other = fr.objects[0].c2f, fr.objects[1].c2f
    assert (box.category, box.role, box.occ_ratio, box.level) == ("box", "target", 0.0, 0)
    assert (other.category, other.role) == (OTHER_CATEGORY, "occluder")
    want = 1.0 - exp["visib"][2].sum() / exp["full"][2].sum()
    assert other.occ_ratio == pytest.approx(want)
    depth = records.read_depth(records.depth_path(scene, 0))
    np.testing.assert_allclose(depth, exp["depth"] * 0.1 * 1e-3, rtol=1e-6)  # depth_scale, mm
    np.testing.assert_array_equal(records.read_depth_png(png), exp["depth"])  # as in the source
    src_rgb = src / "test" / "000003" / "rgb" / "000000.png"
    assert records.find_rgb(scene, 0).read_bytes() == src_rgb.read_bytes()


def test_bop_errors_and_category_maps(sources, tmp_path, capsys):
    assert parse_category_map("1=mug, 2=bowl") == {1: "mug", 2: "bowl"}
    (tmp_path / "m.json").write_text('{"1": "mug"}')
    (tmp_path / "m.yaml").write_text("1: mug\n2: bowl\n")
    assert parse_category_map(str(tmp_path / "m.json")) == {1: "mug"}
    assert parse_category_map(str(tmp_path / "m.yaml")) == {1: "mug", 2: "bowl"}
    for bad, match in (("1:mug", "obj_id=category"), ("x=mug", "not an integer"), ("", "empty")):
        with pytest.raises(DatasetImportError, match=match):
            parse_category_map(bad)
    with pytest.raises(DatasetImportError, match=r"obj_id\(s\) \[9\] of the category map"):
        import_bop(sources["bop"], tmp_path / "o", split="test", category_map={9: "x"})
    with pytest.raises(DatasetImportError, match="not a BOP dataset with split 'train'"):
        import_bop(sources["bop"], tmp_path / "o", split="train", category_map={1: "x"})
    # A scene whose image does not decode is skipped, named, counted; the CLI still exits 0
    # only if something was imported.
    broken = tmp_path / "bop"
    shutil.copytree(sources["bop"], broken)
    (broken / "test" / "000003" / "rgb" / "000000.png").write_bytes(b"garbage")
    s = import_bop(broken, tmp_path / "o2", split="test", category_map={1: "box"})
    assert s.written == 0 and "000000.png" in s.skipped[0].path
    argv = ["bop", "--root", str(broken), "--out", str(tmp_path / "o3"), "--split", "test",
            "--category-map", "1=box"]  # fmt: skip
    assert cli.main(argv) == 1  # a failed run: it ran, and nothing was imported
    assert "c2f import bop: failed: nothing was imported" in capsys.readouterr().err
    argv = ["bop", "--root", str(sources["bop"]), "--out", str(tmp_path / "o4"), "--split", "test",
            "--category-map", "1:box"]  # fmt: skip
    assert cli.main(argv) == 2  # bad input: a malformed map, named
    err = capsys.readouterr().err
    assert err.startswith("c2f import bop: error: ") and "obj_id=category" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "o4").exists()


def test_bop_depth_is_optional(sources, tmp_path):
    out = tmp_path / "nodepth"
    import_bop(sources["bop"], out, split="test", category_map={1: "box"})
    assert not records.depth_path(records.scene_dir(out, "test", 3), 0).exists()
    mask = records.mask_path(records.scene_dir(out, "test", 3), 0, 1)
    assert cv2.imread(str(mask), cv2.IMREAD_GRAYSCALE).max() == 255


# --------------------------------------------------------------------------- command line


def test_cli_help_and_usage_errors(tmp_path, capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: c2f import")
    for name in ("pascal3d", "objectnet3d", "occluded-pascal3d", "bop"):
        assert name in out
    argv = ["occluded-pascal3d", "--root", "r", "--pascal3d-root", "p", "--out", str(tmp_path)]
    assert cli.main([*argv, "--levels", "7"]) == 2
    err = capsys.readouterr().err
    assert "argument --levels: expected levels in 0-3, got '7'" in err.splitlines()[-1]
    assert cli.main(["frobnicate"]) == 2


def test_import_and_check_load_no_torch():
    code = (
        "import sys\n"
        "import datasets.importers.cli, datasets.importers.pascal3d, datasets.importers.bop\n"
        "import datasets.importers.occluded_pascal3d, datasets.check\n"
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
