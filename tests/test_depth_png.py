"""BOP depth PNGs (posecore.records.write_depth / write_depth_png): known values, the
per-image depth_scale, scene_camera.json agreeing with the PNG, and `c2f check` comparing the
PNG with the EXR within one depth_scale quantum."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import imageio.v2 as iio
import numpy as np
import pytest

from datasets.check import run_check
from posecore import records
from posecore.records import CameraRecord, FrameRecord, RecordError
from testing import box_dataset as fx


@pytest.mark.parametrize(
    ("max_m", "scale"),
    [(0.0, 0.1), (1.0, 0.1), (6.5535, 0.1), (6.56, 0.2), (13.1, 0.2), (20.0, 0.5),
     (32.7675, 0.5), (40.0, 1.0), (65.535, 1.0), (65.6, 2.0), (200.0, 5.0), (1e5, 2000.0)],
)  # fmt: skip
def test_depth_scale_is_the_finest_one_two_five_step_that_fits(max_m, scale):
    depth = np.array([[0.0, max_m / 2], [max_m, 0.0]])
    assert records.depth_scale_for(depth) == scale
    assert records.depth_png_values(depth, scale).max() <= records.DEPTH_PNG_MAX


def test_write_depth_writes_the_exr_and_a_bop_png_of_known_values(tmp_path):
    depth = np.array(
        [[0.0, 1.23456, 20.0], [0.00001, 6.0, 33.0], [1e-9, 0.0005, 65.5]], dtype=np.float32
    )
    exr = tmp_path / "depth" / "000000.exr"
    scale = records.write_depth(exr, depth)
    assert scale == 1.0  # 65.5 m needs 1 mm per unit
    np.testing.assert_array_equal(records.read_depth(exr), depth)  # the EXR is exact, as before
    png = tmp_path / "depth" / "000000.png"
    assert png == records.depth_png_path(tmp_path, 0)
    want = np.array([[0, 1235, 20000], [1, 6000, 33000], [1, 1, 65500]], dtype=np.uint16)
    # read as BOP's toolkit reads it (imageio) and as OpenCV does: 16-bit, single channel
    for values in (iio.imread(png), cv2.imread(str(png), cv2.IMREAD_UNCHANGED)):
        assert values.dtype == np.uint16 and values.shape == (3, 3)
        np.testing.assert_array_equal(values, want)
    np.testing.assert_array_equal(records.read_depth_png(png), want)
    assert records.depth_png_scale(png) == 1.0
    # decoded as BOP says (mm = value * depth_scale): within half a quantum, except a surface
    # nearer than half a quantum, kept at 1 so that 0 still means "no depth"
    mm = depth.astype(np.float64) * 1000.0
    err = np.abs(want * scale - mm)
    assert err[mm >= scale / 2].max() <= scale / 2 + 1e-6
    assert np.all((want == 0) == (depth == 0))


def test_a_fine_scale_for_a_near_scene(tmp_path):
    depth = np.full((2, 2), 0.7523, dtype=np.float32)
    depth[0, 0] = 0.0
    assert records.write_depth(tmp_path / "d.exr", depth) == 0.1
    values = records.read_depth_png(tmp_path / "d.png")
    np.testing.assert_array_equal(values, [[0, 7523], [7523, 7523]])


def test_write_depth_refuses_other_names_and_bad_values(tmp_path):
    with pytest.raises(ValueError, match=r"\.exr"):
        records.write_depth(tmp_path / "d.png", np.ones((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        records.write_depth(tmp_path / "d.exr", np.full((2, 2), np.inf))
    with pytest.raises(ValueError, match="does not fit"):
        records.depth_png_values(np.full((1, 1), 100.0), 0.1)
    assert not list(tmp_path.iterdir())


def test_scene_camera_gets_the_scale_of_the_png(tmp_path):
    """Callers pass depth_scale 1.0 (c2f synth does); the PNG of a far scene needs 5 mm per
    unit, and that is what scene_camera.json says, so BOP readers decode metres correctly."""
    scene = tmp_path / "000000"
    far = np.full((4, 5), 150.0, dtype=np.float32)
    near = np.full((4, 5), 2.0, dtype=np.float32)
    assert records.write_depth(records.depth_path(scene, 0), far) == 5.0
    assert records.write_depth(records.depth_path(scene, 1), near) == 0.1
    K = fx.camera_K()
    frames = [FrameRecord(i, CameraRecord(K, 1.0)) for i in range(3)]  # image 2: no depth
    records.write_scene_labels(scene, frames)
    cams = json.loads((scene / "scene_camera.json").read_text())
    assert [cams[k]["depth_scale"] for k in ("0", "1", "2")] == [5.0, 0.1, 1.0]
    assert [f.camera.depth_scale for f in records.read_scene_labels(scene)] == [5.0, 0.1, 1.0]
    png = iio.imread(records.depth_png_path(scene, 0)).astype(np.float64)
    np.testing.assert_allclose(png * cams["0"]["depth_scale"] / 1000.0, far)


@pytest.mark.parametrize("bad", [0, -1.0, "1", [1.0]])
def test_a_bad_depth_scale_is_a_record_error(tmp_path, bad):
    scene = tmp_path / "000000"
    records.write_scene_labels(scene, [FrameRecord(0, CameraRecord(fx.camera_K()))])
    path = scene / "scene_camera.json"
    data = json.loads(path.read_text())
    data["0"]["depth_scale"] = bad
    path.write_text(json.dumps(data))
    with pytest.raises(RecordError, match=r"scene_camera\.json\[0\]\.depth_scale"):
        records.read_scene_labels(scene)


# --------------------------------------------------------------------------- c2f check


@pytest.fixture(scope="module")
def boxes(tmp_path_factory) -> Path:
    root = fx.make_box_dataset(tmp_path_factory.mktemp("depth") / "boxes", 1, with_depth=True)
    assert "depth_png" in records.read_dataset_info(root).files
    return root


def _check(root: Path) -> list[str]:
    return [str(d) for d in run_check(root, project=False).defects]


def test_box_dataset_with_depth_passes_check(boxes):
    report = run_check(boxes, project=False)
    assert report.ok, report.format()
    assert records.depth_png_path(boxes / "train" / "000001", 0).is_file()


SCENE = "train/000001"


def _copy(boxes: Path, tmp_path: Path) -> Path:
    root = tmp_path / "boxes"
    shutil.copytree(boxes, root)
    return root


def test_check_finds_a_png_at_another_scale_than_scene_camera(boxes, tmp_path):
    root = _copy(boxes, tmp_path)
    scene = root / SCENE
    depth = records.read_depth(records.depth_path(scene, 0))
    scale = json.loads((scene / "scene_camera.json").read_text())["0"]["depth_scale"]
    records.write_depth_png(records.depth_png_path(scene, 0), depth, 2 * scale)
    (defect,) = _check(root)
    assert defect.startswith(f"{SCENE}/depth/000000.png: times scene_camera.json[0].depth_scale")
    assert f"the PNG was written at depth_scale {2 * scale:g}" in defect


def test_check_finds_a_wrong_depth_scale_in_scene_camera(boxes, tmp_path):
    root = _copy(boxes, tmp_path)
    path = root / SCENE / "scene_camera.json"
    data = json.loads(path.read_text())
    data["0"]["depth_scale"] *= 1.5
    path.write_text(json.dumps(data))
    (defect,) = _check(root)
    assert defect.startswith(f"{SCENE}/depth/000000.png: ") and "one quantum" in defect


def test_check_finds_holes_that_differ(boxes, tmp_path):
    root = _copy(boxes, tmp_path)
    png = records.depth_png_path(root / SCENE, 0)
    values = records.read_depth_png(png)
    values[values > 0] = 0  # depth lost where the EXR has it
    cv2.imwrite(str(png), values)
    (defect,) = _check(root)
    assert defect.startswith(f"{SCENE}/depth/000000.png: 0 (no depth) at other pixels")


def test_check_wants_16_bits_of_the_image_size(boxes, tmp_path):
    root = _copy(boxes, tmp_path)
    png = records.depth_png_path(root / SCENE, 0)
    cv2.imwrite(str(png), np.zeros((fx.HEIGHT, fx.WIDTH), np.uint8))
    (defect,) = _check(root)
    assert defect == f"{SCENE}/depth/000000.png: expected a 16-bit single-channel depth PNG " + (
        f"(BOP), got uint8 {fx.HEIGHT}x{fx.WIDTH}"
    )
    cv2.imwrite(str(png), np.zeros((4, 4), np.uint16))
    (defect,) = _check(root)
    assert "expected depth of shape (144, 192), got (4, 4)" in defect


def test_a_declared_png_is_required_an_undeclared_one_noted(boxes, tmp_path):
    root = _copy(boxes, tmp_path)
    pngs = sorted(root.glob("train/*/depth/*.png"))
    pngs[0].unlink()
    (defect,) = _check(root)
    rel = pngs[0].relative_to(root).as_posix()
    assert defect == f"{rel}: file not found (dataset.json declares 'depth_png' for every image)"
    # a dataset written before depth PNGs existed: files without depth_png, no PNG at all
    path = root / "dataset.json"
    data = json.loads(path.read_text())
    data["files"] = ["rgb", "depth", "mask", "mask_visib"]
    path.write_text(json.dumps(data))
    for p in pngs[1:]:
        p.unlink()
    report = run_check(root, project=False)
    assert report.ok and "no BOP depth PNGs in this dataset" in report.notes
