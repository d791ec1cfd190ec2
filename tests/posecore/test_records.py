import dataclasses
import json

import numpy as np
import pytest

from posecore import records, se3
from posecore.pascal3d import Viewpoint
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    GTInfo,
    ModelInfo,
    ObjectRecord,
    RecordError,
)


def make_frames(rng):
    K = np.array([[500.0, 0, 320], [0, 505.0, 240], [0, 0, 1]])
    frames = []
    for im_id in (0, 3):
        objs = []
        for gt_id in range(2):
            T = se3.make_transform(se3.random_rotation(rng), rng.uniform([-1, -1, 3], [1, 1, 6]))
            objs.append(
                ObjectRecord(
                    obj_id=gt_id + 1,
                    cam_from_obj=T,
                    info=GTInfo([1, 2, 30, 40], [1, 2, 20, 40], 1200, 1100, 900, 0.75),
                    c2f=C2FInfo(
                        category="car",
                        instance=f"car_{gt_id}",
                        role="target" if gt_id == 0 else "occluder",
                        viewpoint=Viewpoint(0.1, 0.2, 0.3, 4.5, 300.0, 200.0, 500.0),
                        occ_ratio=0.25,
                        trunc_ratio=0.0,
                        level=1 if gt_id == 0 else None,
                        occluders={1: 300} if gt_id == 0 else {},
                        seed=42,
                    ),
                )
            )
        objs.append(ObjectRecord(obj_id=1, cam_from_obj=None, info=objs[0].info, c2f=objs[0].c2f))
        world_from_cam = se3.look_at([0, -4, 1], [0, 0, 0])
        frames.append(FrameRecord(im_id, CameraRecord(K, 1.0, world_from_cam), objs))
    return frames


def test_scene_labels_round_trip(tmp_path, rng):
    frames = make_frames(rng)
    records.write_scene_labels(tmp_path, frames)
    back = records.read_scene_labels(tmp_path)
    assert [f.im_id for f in back] == [0, 3]
    for a, b in zip(frames, back, strict=True):
        np.testing.assert_allclose(b.camera.K, a.camera.K)
        np.testing.assert_allclose(b.camera.world_from_cam, a.camera.world_from_cam, atol=1e-12)
        for oa, ob in zip(a.objects, b.objects, strict=True):
            assert ob.obj_id == oa.obj_id
            if oa.cam_from_obj is None:
                assert ob.cam_from_obj is None
            else:
                np.testing.assert_allclose(ob.cam_from_obj, oa.cam_from_obj, atol=1e-12)
            assert ob.info == oa.info
            assert ob.c2f == oa.c2f
    # BOP units on disk: millimetres
    gt = json.loads((tmp_path / "scene_gt.json").read_text())
    t_mm = np.array(gt["0"][0]["cam_t_m2c"])
    np.testing.assert_allclose(t_mm / 1000, frames[0].objects[0].cam_from_obj[:3, 3])


def test_dataset_info_round_trip(tmp_path):
    info = DatasetInfo(
        name="tiny",
        length_unit="m",
        categories={"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
        models={1: ModelInfo("car", "sedan"), 2: ModelInfo("car", "suv")},
        generator={"name": "test", "base_seed": 3},
    )
    records.write_dataset_info(tmp_path, info)
    assert records.read_dataset_info(tmp_path) == info
    assert records.read_dataset_info(tmp_path).category_of(2) == "car"
    assert "files" not in json.loads((tmp_path / "dataset.json").read_text())  # undeclared
    info = dataclasses.replace(info, files=("mask_visib", "rgb"))  # IMAGE_FILES order out
    assert info.files == ("rgb", "mask_visib")
    records.write_dataset_info(tmp_path, info)
    assert json.loads((tmp_path / "dataset.json").read_text())["files"] == ["rgb", "mask_visib"]
    assert records.read_dataset_info(tmp_path) == info


def test_dataset_info_files_declaration(tmp_path):
    """`files`: optional (older dataset.json files read as undeclared), validated when given."""
    data = {
        "schema_version": 1,
        "name": "old",
        "length_unit": "m",
        "categories": {"car": {"cuboid_lower": [-1, -1, -1], "cuboid_upper": [1, 1, 1]}},
        "models": {"1": {"category": "car", "instance": "a"}},
        "generator": {"name": "written before files existed"},
    }
    (tmp_path / "dataset.json").write_text(json.dumps(data))
    assert records.read_dataset_info(tmp_path).files is None
    for bad in (["rgb", "normals"], ["mask"], ["rgb", "rgb"], "rgb"):
        (tmp_path / "dataset.json").write_text(json.dumps({**data, "files": bad}))
        with pytest.raises(RecordError, match=r"dataset.json.files: expected"):
            records.read_dataset_info(tmp_path)
    with pytest.raises(ValueError, match="files: expected"):
        DatasetInfo(name="x", files=("depth",))
    assert records.derived_files(None, records.IMAGE_FILES) is None
    assert records.derived_files(records.IMAGE_FILES, records.RGB_AND_MASKS) == (
        "rgb",
        "mask",
        "mask_visib",
    )
    assert records.derived_files(("rgb", "depth"), records.RGB_AND_MASKS) == ("rgb",)


def test_images_masks_depth_round_trip(tmp_path, rng):
    rgb = rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    records.write_rgb(tmp_path / "a.png", rgb)
    np.testing.assert_array_equal(records.read_rgb(tmp_path / "a.png"), rgb)
    mask = rng.random((12, 16)) > 0.5
    records.write_mask(tmp_path / "m.png", mask)
    np.testing.assert_array_equal(records.read_mask(tmp_path / "m.png", (12, 16)), mask)
    depth = rng.uniform(0.5, 5, size=(12, 16)).astype(np.float32)
    depth[0, 0] = 0
    records.write_depth(tmp_path / "d.exr", depth)
    np.testing.assert_array_equal(records.read_depth(tmp_path / "d.exr"), depth)
    with pytest.raises(RecordError, match="expected mask of shape"):
        records.read_mask(tmp_path / "m.png", (10, 16))


def test_corrupt_files_name_path_and_field(tmp_path, rng):
    frames = make_frames(rng)
    records.write_scene_labels(tmp_path, frames)
    gt_path = tmp_path / "scene_gt.json"
    good = gt_path.read_text()
    gt_path.write_text(good[: len(good) // 2])  # truncated
    with pytest.raises(RecordError, match=r"scene_gt.json: invalid JSON at line"):
        records.read_scene_labels(tmp_path)
    data = json.loads(good)
    data["3"][1]["cam_R_m2c"] = [1, 0, 0]
    gt_path.write_text(json.dumps(data))
    with pytest.raises(RecordError, match=r"scene_gt.json\[3\]\[1\].cam_R_m2c: expected 9 numbers"):
        records.read_scene_labels(tmp_path)
    data = json.loads(good)
    del data["0"][0]["obj_id"]
    gt_path.write_text(json.dumps(data))
    with pytest.raises(RecordError, match=r"\[0\]\[0\].obj_id: missing field"):
        records.read_scene_labels(tmp_path)
    gt_path.write_text(good)
    c2f = json.loads((tmp_path / "scene_gt_c2f.json").read_text())
    c2f["0"][0]["level"] = 7
    (tmp_path / "scene_gt_c2f.json").write_text(json.dumps(c2f))
    with pytest.raises(RecordError, match=r"scene_gt_c2f.json\[0\]\[0\].level"):
        records.read_scene_labels(tmp_path)
    (tmp_path / "d.exr").write_bytes(b"not an exr")
    with pytest.raises(RecordError, match="d.exr: cannot read EXR"):
        records.read_depth(tmp_path / "d.exr")
    (tmp_path / "x.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(RecordError, match="x.png: cannot decode"):
        records.read_rgb(tmp_path / "x.png")
    with pytest.raises(RecordError, match="dataset.json: file not found"):
        records.read_dataset_info(tmp_path)


def test_failed_write_leaves_old_file_intact(tmp_path):
    path = tmp_path / "scene_gt.json"
    records.atomic_write_json(path, {"a": 1})
    with pytest.raises(ValueError):
        records.atomic_write_json(path, {"a": float("nan")})  # refused before touching the file
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["scene_gt.json"]  # no temp files left


def test_scene_transaction_is_all_or_nothing(tmp_path):
    scene = records.scene_dir(tmp_path, "train", 7)
    with records.scene_transaction(scene) as tmp:
        (tmp / "scene_gt.json").write_text("{}")
    assert (scene / "scene_gt.json").read_text() == "{}"
    with pytest.raises(RuntimeError), records.scene_transaction(scene) as tmp:
        (tmp / "scene_gt.json").write_text('{"new": 1}')
        raise RuntimeError("killed mid-scene")
    assert (scene / "scene_gt.json").read_text() == "{}"  # the finished scene survives
    assert records.list_scenes(tmp_path, "train") == [scene]


def test_models_and_info(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(0.4, 0.2, 0.1))
    records.write_model(tmp_path, 1, box.vertices, box.faces)
    back = trimesh.load(records.model_path(tmp_path, 1), process=False)
    np.testing.assert_allclose(np.ptp(back.vertices, axis=0), [400, 200, 100])  # mm
    info = records.model_info_from_vertices(box.vertices)
    assert info["diameter"] == pytest.approx(1000 * np.linalg.norm([0.4, 0.2, 0.1]))
    assert info["size_x"] == pytest.approx(400)


def test_finite_or_none_replaces_nan_and_inf_in_nested_records(tmp_path):
    obj = {"a": float("nan"), "b": [1.0, float("inf"), {"c": -float("inf"), "d": 2}], "e": "x"}
    clean = records.finite_or_none(obj)
    assert clean == {"a": None, "b": [1.0, None, {"c": None, "d": 2}], "e": "x"}
    records.atomic_write_json(tmp_path / "ok.json", clean)  # valid JSON now
    with pytest.raises(ValueError):
        records.atomic_write_json(tmp_path / "bad.json", obj)
