"""`c2f check`: accepts the imported fixture datasets, rejects corrupted copies with a report
naming each defect's file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from datasets.check import Defect, check_dataset, main, run_check
from posecore import records


def _copy(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / src.name
    shutil.copytree(src, dst)
    return dst


def _edit_json(path: Path, edit) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _report(root: Path, capsys) -> str:
    assert main([str(root)]) == 1
    return capsys.readouterr().out


@pytest.mark.parametrize("name", ["pascal3d", "occluded", "bop"])
def test_accepts_the_imported_datasets(imported, name, capsys):
    assert main([str(imported[name])]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"c2f check {imported[name]}: OK")
    if name != "pascal3d":  # the datasets with masks report the projection figures
        assert "labels vs masks: model IoU min" in out
    assert check_dataset(imported[name]) == []


def test_projection_figures_are_reported(imported):
    report = run_check(imported["occluded"])
    assert report.ok and len(report.projections) == 4
    assert min(score for _, score in report.projections) > 0.95
    quick = run_check(imported["occluded"], project=False)
    assert quick.ok and quick.projections == []


def test_non_orthonormal_rotation_and_truncated_json(imported, tmp_path, capsys):
    root = _copy(imported["pascal3d"], tmp_path)
    first, second = records.list_scenes(root, "train")[:2]
    gt = first / "scene_gt.json"
    _edit_json(gt, lambda d: d["0"][0].update(cam_R_m2c=[v * 1.1 for v in d["0"][0]["cam_R_m2c"]]))
    cam = second / "scene_camera.json"
    cam.write_text(cam.read_text()[: len(cam.read_text()) // 2])
    out = _report(root, capsys)
    assert f"train/{first.name}/scene_gt.json: [0][0].cam_R_m2c: expected a rotation" in out
    assert f"train/{second.name}/scene_camera.json: invalid JSON at line" in out
    assert "2 defect(s)" in out


def test_mask_of_the_wrong_size(imported, tmp_path, capsys):
    root = _copy(imported["occluded"], tmp_path)
    mask = records.mask_path(records.scene_dir(root, "val", 0), 0, 0)
    cv2.imwrite(str(mask), np.full((10, 10), 255, np.uint8))
    out = _report(root, capsys)
    assert "val/000000/mask/000000_000000.png: expected mask of shape (72, 96), got (10, 10)" in out


def test_overlapping_visible_masks_and_bad_counts(imported, tmp_path, capsys):
    root = _copy(imported["bop"], tmp_path)
    scene = records.scene_dir(root, "test", 3)
    full2 = records.read_mask(records.mask_path(scene, 0, 1))
    records.write_mask(records.mask_path(scene, 0, 1, visible=True), full2)  # over object 0
    _edit_json(scene / "scene_gt_info.json", lambda d: d["0"][0].update(px_count_all=7))
    out = _report(root, capsys)
    assert "test/000003/mask_visib/000000_000001.png: overlaps mask_visib/000000_000000.png" in out
    assert "test/000003/scene_gt_info.json: [0][0].px_count_all: 7 but the mask has" in out
    assert "[0][1].px_count_visib" in out  # the visible mask no longer matches its count
    assert "[0][1].occ_ratio" in out


def test_label_that_misses_its_mask(imported, tmp_path, capsys):
    root = _copy(imported["occluded"], tmp_path)
    scene = records.scene_dir(root, "val", 2)

    def shift(d):
        t = d["0"][0]["cam_t_m2c"]
        t[0] += 0.4 * t[2] * 96 / 3000  # 40% of the image width sideways

    _edit_json(scene / "scene_gt.json", shift)
    out = _report(root, capsys)
    assert "val/000002/mask/000000_000000.png: the label does not project onto the mask" in out
    assert "model IoU 0." in out
    # The viewpoint kept in scene_gt_c2f.json no longer describes the pose either.
    assert "val/000002/scene_gt_c2f.json: [0][0].viewpoint: disagrees" in out


def test_ratio_and_level_inconsistencies(imported, tmp_path, capsys):
    root = _copy(imported["occluded"], tmp_path)
    c2f = records.scene_dir(root, "val", 0) / "scene_gt_c2f.json"
    _edit_json(c2f, lambda d: d["0"][0].update(level=3))
    c2f1 = records.scene_dir(root, "val", 1) / "scene_gt_c2f.json"
    _edit_json(c2f1, lambda d: d["0"][0].update(occ_ratio=0.9))
    out = _report(root, capsys)
    assert "val/000000/scene_gt_c2f.json: [0][0].level: 3 but occ_ratio" in out
    assert "is in level 1" in out
    assert "val/000001/scene_gt_c2f.json: [0][0].occ_ratio: 0.9000 but the masks give" in out


def test_missing_files_orphans_and_unknown_ids(imported, tmp_path, capsys):
    root = _copy(imported["occluded"], tmp_path)
    records.find_rgb(records.scene_dir(root, "val", 0), 0).unlink()
    orphan = records.mask_path(records.scene_dir(root, "val", 1), 0, 5)
    shutil.copyfile(records.mask_path(records.scene_dir(root, "val", 1), 0, 0), orphan)
    _edit_json(
        records.scene_dir(root, "val", 2) / "scene_gt.json", lambda d: d["0"][0].update(obj_id=77)
    )
    (root / "models" / "obj_003002.ply").unlink()
    out = _report(root, capsys)
    assert "val/000000/rgb/000000.png|.jpg: file not found" in out
    assert "val/000001/mask/000000_000005.png: mask file of no object" in out
    assert "val/000002/scene_gt.json: [0][0].obj_id: 77 is not in dataset.json models" in out
    assert "models/obj_003002.ply: model file of obj_id 3002" in out


def test_undecodable_image_and_broken_dataset_json(imported, tmp_path, capsys):
    root = _copy(imported["pascal3d"], tmp_path)
    scene = records.list_scenes(root, "train")[0]
    records.find_rgb(scene, 0).write_bytes(b"\xff\xd8 not a jpeg")
    (root / "dataset.json").write_text("{")
    out = _report(root, capsys)
    assert f"train/{scene.name}/rgb/000000.jpg: cannot decode image" in out
    assert "dataset.json: invalid JSON" in out


def test_library_api_and_missing_folder(tmp_path):
    defects = check_dataset(tmp_path / "nowhere")
    assert len(defects) == 1 and "dataset folder not found" in str(defects[0])
    assert isinstance(defects[0], Defect)
    (tmp_path / "empty").mkdir()
    msgs = [str(d) for d in check_dataset(tmp_path / "empty")]
    assert any("dataset.json: file not found" in m for m in msgs)
    assert any("no scenes" in m for m in msgs)


def test_cli_exit_codes_bad_input_2_defects_1(imported, tmp_path, capsys):
    """Not a dataset at all (bad input) exits 2 with one line on stderr; a dataset that was read
    and has defects exits 1 with the report (test_undecodable_image_and_broken_dataset_json)."""
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("")
    for root, why in (
        (tmp_path / "nowhere", "dataset folder not found"),
        (tmp_path / "file", "expected a dataset folder, got a file"),
        (tmp_path / "empty", "not a dataset (no dataset.json and no <split>/<scene_id>/ folders)"),
    ):
        assert main([str(root)]) == 2
        cap = capsys.readouterr()
        assert cap.err == f"c2f check: error: {root}: {why}\n" and cap.out == ""
    assert main([str(imported["bop"]), "--min-iou", "1.5"]) == 2
    assert (
        capsys.readouterr().err
        == "c2f check: error: --min-iou: expected a number in (0, 1], got 1.5\n"
    )
    assert main([str(imported["bop"]), "--min-iou", "x"]) == 2  # argparse's own usage error
    assert "argument --min-iou: invalid float value: 'x'" in capsys.readouterr().err
    # Scenes without dataset.json: a dataset with a defect, not "not a dataset".
    root = _copy(imported["bop"], tmp_path)
    (root / "dataset.json").unlink()
    assert "dataset.json: file not found" in _report(root, capsys)


def test_undeclared_masks_are_optional_and_noted_once(imported, tmp_path, capsys):
    """Files dataset.json does not declare (PASCAL3D+ declares rgb only; an older dataset.json
    declares nothing): a missing mask is no defect, and a dataset without any says so once in
    the summary, not per file."""
    assert records.read_dataset_info(imported["pascal3d"]).files == ("rgb",)
    assert main([str(imported["pascal3d"])]) == 0
    out = capsys.readouterr().out
    assert out.count("no amodal masks in this dataset") == 1
    assert "no visible masks in this dataset" in out and "no depth in this dataset" in out
    root = _copy(imported["occluded"], tmp_path)
    info = records.read_dataset_info(root)
    assert info.files == records.RGB_AND_MASKS  # declared by the importer
    info.files = None  # as an older dataset.json: nothing declared
    records.write_dataset_info(root, info)
    records.mask_path(records.scene_dir(root, "val", 0), 0, 0).unlink()
    assert main([str(root)]) == 0
    out = capsys.readouterr().out
    assert "amodal masks for 3 of 4 object(s) only" in out
    assert "visible masks" not in out  # all there


def test_declared_files_are_required(imported, tmp_path, capsys):
    root = _copy(imported["occluded"], tmp_path)
    info = records.read_dataset_info(root)
    info.files = records.RGB_AND_MASKS
    records.write_dataset_info(root, info)
    assert main([str(root)]) == 0
    assert "amodal masks" not in capsys.readouterr().out
    records.mask_path(records.scene_dir(root, "val", 0), 0, 0).unlink()
    records.mask_path(records.scene_dir(root, "val", 1), 0, 0, visible=True).unlink()
    out = _report(root, capsys)
    assert (
        "val/000000/mask/000000_000000.png: file not found (dataset.json declares 'mask' for "
        "every object)" in out
    )
    assert "val/000001/mask_visib/000000_000000.png: file not found" in out
    assert "amodal masks for" not in out  # declared kinds are reported per file, not noted
    _edit_json(root / "dataset.json", lambda d: d.update(files=["rgb", "normals"]))
    assert "dataset.json: .files: expected distinct names of" in _report(root, capsys)
