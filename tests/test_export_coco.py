"""`c2f export coco` (datasets.export_coco): the annotation file read back through pycocotools'
own API (COCO, annToMask, getAnnIds, loadImgs, COCOeval) reproduces the dataset's masks, boxes
and categories; which objects are exported; bad input exits 2 with one line, writing nothing."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from pycocotools import mask as mask_util
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from c2f.cli import main as c2f_main
from datasets.export_coco import export_coco
from posecore import records
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    ModelInfo,
    ObjectRecord,
)
from testing import box_dataset as fx

H, W = 40, 60


def _rect(y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


@pytest.fixture(scope="module")
def boxes(tmp_path_factory) -> Path:
    """Rendered boxes (testing.box_dataset): one-box images, two boxes one hiding the other,
    and a crowd of four."""
    return fx.make_box_dataset(tmp_path_factory.mktemp("coco") / "boxes", 2, crowd=4)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory) -> Path:
    """Rectangles with known answers, two categories, two splits: per image a target partly
    hidden by an occluder of the other category, and a target hidden entirely (no visible
    pixel); the val split's object has no scene_gt_c2f entry and no full mask."""
    root = tmp_path_factory.mktemp("coco") / "mixed"
    records.write_dataset_info(
        root,
        DatasetInfo(
            name="mixed",
            categories={
                "car": CategoryInfo([-1, -1, -1], [1, 1, 1]),
                "chair": CategoryInfo([-1, -1, -1], [1, 1, 1]),
            },
            models={1: ModelInfo("car", "a"), 2: ModelInfo("car", "b"), 7: ModelInfo("chair", "c")},
        ),
    )
    K = np.array([[50.0, 0, 30], [0, 50.0, 20], [0, 0, 1]])
    target, occluder, hidden = _rect(5, 30, 10, 40), _rect(0, 40, 30, 50), _rect(10, 15, 32, 38)
    scene = records.scene_dir(root, "train", 0)
    for gt_id, (full, visib) in enumerate(
        [(target, target & ~occluder), (occluder, occluder), (hidden, np.zeros((H, W), bool))]
    ):
        records.write_mask(records.mask_path(scene, 0, gt_id), full)
        records.write_mask(records.mask_path(scene, 0, gt_id, visible=True), visib)
    records.write_rgb(records.rgb_path(scene, 0), np.zeros((H, W, 3), np.uint8))
    c2f = [
        C2FInfo("car", "a", occ_ratio=0.4, level=2),
        C2FInfo("chair", "c", role="occluder", occ_ratio=0.0, level=0),
        C2FInfo("car", "b", occ_ratio=1.0, level=None),
    ]
    objects = [
        ObjectRecord(obj_id, None, None, c) for obj_id, c in zip((1, 7, 2), c2f, strict=True)
    ]
    records.write_scene_labels(scene, [FrameRecord(0, CameraRecord(K), objects)])
    val = records.scene_dir(root, "val", 3)
    records.write_rgb(records.rgb_path(val, 5, ".jpg"), np.zeros((H, W, 3), np.uint8))
    records.write_mask(records.mask_path(val, 5, 0, visible=True), _rect(1, 3, 2, 9))
    records.write_scene_labels(val, [FrameRecord(5, CameraRecord(K), [ObjectRecord(1, None)])])
    return root


def _coco(path: Path) -> COCO:
    with contextlib.redirect_stdout(io.StringIO()):  # COCO() prints its progress
        return COCO(str(path))


def test_round_trip_through_pycocotools(boxes, tmp_path):
    out = tmp_path / "ann.json"
    assert c2f_main(["export", "coco", str(boxes), "--out", str(out), "--quiet"]) == 0
    coco = _coco(out)
    info = records.read_dataset_info(boxes)
    assert [c["name"] for c in coco.loadCats(coco.getCatIds())] == list(info.categories)
    frames = [
        (scene, fr)
        for scene in records.list_scenes(boxes, "train")
        for fr in records.read_scene_labels(scene)
    ]
    assert len(coco.getImgIds()) == len(frames) == 4
    n_objects = 0
    for (scene, fr), img in zip(frames, coco.loadImgs(sorted(coco.getImgIds())), strict=True):
        rgb = records.read_rgb(boxes / img["file_name"])  # relative to DIR
        assert (img["height"], img["width"]) == rgb.shape[:2] == (fx.HEIGHT, fx.WIDTH)
        assert (img["split"], img["scene_id"], img["im_id"]) == ("train", int(scene.name), fr.im_id)
        np.testing.assert_allclose(np.reshape(img["cam_K"], (3, 3)), fr.camera.K)
        anns = coco.loadAnns(coco.getAnnIds(imgIds=[img["id"]], iscrowd=False))
        assert [a["gt_id"] for a in anns] == list(range(len(fr.objects)))
        for ann, obj in zip(anns, fr.objects, strict=True):
            n_objects += 1
            visib = records.read_mask(records.mask_path(scene, fr.im_id, ann["gt_id"], True))
            full = records.read_mask(records.mask_path(scene, fr.im_id, ann["gt_id"]))
            np.testing.assert_array_equal(coco.annToMask(ann).astype(bool), visib)
            np.testing.assert_array_equal(mask_util.decode(ann["amodal_segmentation"]), full)
            assert ann["bbox"] == [float(v) for v in records.bbox_of_mask(visib)]
            assert ann["amodal_bbox"] == [float(v) for v in records.bbox_of_mask(full)]
            assert ann["area"] == visib.sum() == obj.info.px_count_visib
            assert ann["amodal_area"] == full.sum() == obj.info.px_count_all
            assert ann["iscrowd"] == 0 and ann["category_id"] == 1
            assert (ann["scene_id"], ann["im_id"], ann["obj_id"]) == (
                int(scene.name),
                fr.im_id,
                obj.obj_id,
            )
            assert (ann["role"], ann["level"]) == (obj.c2f.role, obj.c2f.level)
            assert ann["occ_ratio"] == pytest.approx(obj.c2f.occ_ratio)
    assert n_objects == len(coco.getAnnIds()) == 1 + 1 + 2 + 4
    # the ground truth as detections scores AP 1 in COCO's own evaluation (segm and bbox)
    dets = [
        {"image_id": a["image_id"], "category_id": a["category_id"], "score": 1.0,
         "segmentation": a["segmentation"], "bbox": a["bbox"]}
        for a in coco.loadAnns(coco.getAnnIds())
    ]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        results = coco.loadRes(dets)
        for iou_type in ("segm", "bbox"):
            ev = COCOeval(coco, results, iou_type)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
            assert ev.stats[0] == pytest.approx(1.0), iou_type


def test_which_objects_are_exported(mixed, tmp_path):
    out = tmp_path / "ann.json"
    summary = export_coco(mixed, out)
    assert (summary.images, summary.annotations, summary.empty) == (2, 3, 1)
    assert summary.without_amodal == 1  # the val object has no full mask
    coco = _coco(out)
    cats = {c["name"]: c for c in coco.loadCats(coco.getCatIds())}
    assert {n: (c["id"], c["obj_ids"]) for n, c in cats.items()} == {
        "car": (1, [1, 2]),
        "chair": (2, [7]),
    }
    train = coco.getAnnIds(imgIds=[1])
    anns = coco.loadAnns(train)
    # the hidden target (gt 2) has no visible pixel: left out, as BOP's calc_gt_coco does
    assert [(a["gt_id"], a["role"], a["category_id"]) for a in anns] == [
        (0, "target", 1),
        (1, "occluder", 2),
    ]
    assert anns[0]["bbox"] == [10.0, 5.0, 20.0, 25.0] and anns[0]["area"] == 20 * 25
    assert anns[0]["amodal_bbox"] == [10.0, 5.0, 30.0, 25.0] and anns[0]["amodal_area"] == 750
    assert (anns[0]["level"], anns[0]["occ_ratio"]) == (2, 0.4)
    assert coco.getAnnIds(catIds=[cats["chair"]["id"]]) == [anns[1]["id"]]
    (val,) = coco.loadImgs([2])
    assert val["file_name"] == "val/000003/rgb/000005.jpg" and val["split"] == "val"
    (ann,) = coco.loadAnns(coco.getAnnIds(imgIds=[2]))
    assert "amodal_segmentation" not in ann  # no mask/ file
    assert (ann["role"], ann["level"], ann["occ_ratio"]) == ("target", None, None)
    assert ann["bbox"] == [2.0, 1.0, 7.0, 2.0]


def test_roles_and_splits(mixed, tmp_path, capsys):
    out = tmp_path / "t.json"
    argv = ["export", "coco", str(mixed), "--out", str(out), "--roles", "target"]
    assert c2f_main([*argv, "--split", "train", "--quiet"]) == 0
    assert "1 annotation(s) (car 1)" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert [i["split"] for i in data["images"]] == ["train"]
    assert [a["role"] for a in data["annotations"]] == ["target"]
    assert c2f_main([*argv[:5], "--roles", "occluder", "--split", "val", "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert len(data["images"]) == 1 and data["annotations"] == []  # images stay, unannotated


def test_export_is_deterministic_and_atomic(boxes, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b" / "b.json"
    export_coco(boxes, a)
    export_coco(boxes, b)
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.json", "b", "b.json"]


def _break_mask(root: Path) -> str:
    path = records.mask_path(records.scene_dir(root, "train", 0), 0, 1, visible=True)
    path.unlink()
    return f"{path}: file not found"


def _break_labels(root: Path) -> str:
    (records.scene_dir(root, "train", 0) / "scene_gt.json").write_text("{")
    return "scene_gt.json: invalid JSON"


def _unknown_obj_id(root: Path) -> str:
    path = records.scene_dir(root, "train", 0) / "scene_gt.json"
    data = json.loads(path.read_text())
    data["0"][1]["obj_id"] = 99
    path.write_text(json.dumps(data))
    return "scene_gt.json[0][1].obj_id: 99 is not in dataset.json models"


def _small_mask(root: Path) -> str:
    path = records.mask_path(records.scene_dir(root, "train", 0), 0, 0, visible=True)
    records.write_mask(path, np.ones((4, 4), bool))
    return f"{path}: expected mask of shape ({H}, {W})"


@pytest.mark.parametrize(
    ("case", "argv", "named"),
    [
        ("dir", ["{root}/nowhere"], "DIR: {root}/nowhere is not a folder"),
        ("split", ["{root}/mixed", "--split", "test"], "--split: ['test'] not in"),
        ("roles", ["{root}/mixed", "--roles", "target,car"], "--roles: expected"),
        ("out", ["{root}/mixed", "--out", "{root}"], "is a folder"),
        ("mask", ["{root}/mixed"], _break_mask),
        ("labels", ["{root}/mixed"], _break_labels),
        ("obj_id", ["{root}/mixed"], _unknown_obj_id),
        ("shape", ["{root}/mixed"], _small_mask),
    ],
)
def test_bad_input_exits_2_with_one_line(mixed, tmp_path, capsys, case, argv, named):
    root = tmp_path / "case"
    shutil.copytree(mixed, root / "mixed")
    if callable(named):
        named = named(root / "mixed")
    argv = [a.replace("{root}", str(root)) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(root / "ann.json")]
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    assert c2f_main(["export", "coco", *argv, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("c2f export coco: error: ") and named.replace("{root}", str(root)) in err
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before  # nothing written


def test_help_and_usage(capsys):
    assert c2f_main(["export", "--help"]) == 0
    assert "coco" in capsys.readouterr().out
    assert c2f_main(["export", "coco", "--help"]) == 0
    assert "--roles" in capsys.readouterr().out
    assert c2f_main(["export"]) == 2
    assert c2f_main(["export", "yolo", "x", "--out", "y"]) == 2
