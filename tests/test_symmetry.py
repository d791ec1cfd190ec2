"""Symmetric categories (dataset.json `symmetry`): rotation error and ADD-S modulo the symmetry
(posecore.metrics), its validation (posecore.records) and `c2f eval` scoring a flipped pose as
right."""

import math

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import evaluate
from posecore import metrics, records, se3
from posecore.cuboid import add_keypoints
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    ModelInfo,
    ObjectRecord,
)

Rz, Rx = (lambda a: se3.rotation_about("z", a)), (lambda a: se3.rotation_about("x", a))
R_GT = se3.rotation_about("y", 0.4) @ Rx(1.1)  # any rotation
T_GT = se3.make_transform(R_GT, [0.3, -0.2, 9.0])


def _pose(R, t=(0.3, -0.2, 9.0)):
    return se3.make_transform(R, list(t))


def test_rotation_error_modulo_z2():
    flipped = R_GT @ Rz(math.pi)  # the object turned by pi about its up axis
    assert metrics.rotation_error(flipped, R_GT, "z2") == pytest.approx(0.0, abs=1e-9)
    assert metrics.rotation_error(flipped, R_GT) == pytest.approx(math.pi)  # "none"
    # pi - 0.1 about z: 0.1 from the flipped copy.
    assert metrics.rotation_error(R_GT @ Rz(math.pi - 0.1), R_GT, "z2") == pytest.approx(0.1)
    # A tilt is not a symmetry: 0.3 about x stays 0.3.
    assert metrics.rotation_error(R_GT @ Rx(0.3), R_GT, "z2") == pytest.approx(0.3)
    # Batched, with a failure: NaN stays NaN.
    err = metrics.rotation_error(np.stack([flipped, np.full((3, 3), np.nan)]), R_GT, "z2")
    assert err[0] == pytest.approx(0.0, abs=1e-9) and np.isnan(err[1])


def test_rotation_error_modulo_zinf_is_the_angle_between_up_axes():
    assert metrics.rotation_error(R_GT @ Rz(0.7), R_GT, "zinf") == pytest.approx(0.0, abs=1e-9)
    # Any turn about z, then a tilt of 0.2 about x: the up axes are 0.2 apart.
    pred = R_GT @ Rz(1.3) @ Rx(0.2)
    assert metrics.rotation_error(pred, R_GT, "zinf") == pytest.approx(0.2)
    assert metrics.rotation_error(pred, R_GT) > 1.0
    upside_down = R_GT @ Rx(math.pi)
    assert metrics.rotation_error(upside_down, R_GT, "zinf") == pytest.approx(math.pi)


def test_add_s_z2_is_zero_for_the_flip_and_the_offset_otherwise():
    kp = add_keypoints([-2.0, -1.0, -0.7], [2.4, 1.0, 0.7])  # not centred: no keypoint mapping
    flipped = _pose(R_GT @ Rz(math.pi))
    assert metrics.add_error(flipped, T_GT, kp, "z2") == pytest.approx(0.0, abs=1e-9)
    assert metrics.add_error(flipped, T_GT, kp) > 2.0
    shifted = flipped.copy()
    shifted[:3, 3] += [0.0, 0.3, 0.4]  # 0.5 away from the flipped copy
    assert metrics.add_error(shifted, T_GT, kp, "z2") == pytest.approx(0.5)


def test_add_s_zinf():
    kp = add_keypoints([-0.2, -0.2, -0.5], [0.2, 0.2, 0.5])  # a bottle's cuboid, centred
    turned = _pose(R_GT @ Rz(0.9))
    assert metrics.add_error(turned, T_GT, kp, "zinf") == pytest.approx(0.0, abs=1e-9)
    assert metrics.add_error(turned, T_GT, kp) > 0.1
    shifted = turned.copy()
    shifted[:3, 3] += [0.12, 0.0, -0.05]  # the aligned copy is theta = 0.9: ADD = |offset|
    assert metrics.add_error(shifted, T_GT, kp, "zinf") == pytest.approx(0.13)
    nan = np.full((4, 4), np.nan)
    assert np.isnan(metrics.add_error(nan, T_GT, kp, "zinf"))


def test_map_with_symmetry():
    kp = add_keypoints([-1, -1, -1], [1, 1, 1])
    gts = [metrics.GroundTruth("a", T_GT)]
    dets = [metrics.Detection("a", 1.0, _pose(R_GT @ Rz(math.pi)))]
    assert metrics.mean_average_precision(dets, gts, kp, add_threshold=0.1) == 0.0
    assert metrics.mean_average_precision(dets, gts, kp, add_threshold=0.1, symmetry="z2") == 1.0


def test_unknown_symmetry_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="symmetry: expected one of"):
        metrics.rotation_error(R_GT, R_GT, "z3")
    with pytest.raises(ValueError, match="symmetry: expected one of"):
        metrics.add_error(T_GT, T_GT, np.zeros((1, 3)), "mirror")
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-1, -1, -1], [1, 1, 1], symmetry="z3")})
    with pytest.raises(ValueError, match=r"categories\['car'\].symmetry"):
        records.write_dataset_info(tmp_path, info)
    info.categories["car"].symmetry = "z2"
    records.write_dataset_info(tmp_path, info)
    assert records.read_dataset_info(tmp_path).categories["car"].symmetry == "z2"
    text = (tmp_path / "dataset.json").read_text().replace('"z2"', '"z3"')
    (tmp_path / "dataset.json").write_text(text)
    with pytest.raises(records.RecordError, match=r"categories\.car\.symmetry: .*'z3'"):
        records.read_dataset_info(tmp_path)


@pytest.mark.parametrize(("symmetry", "acc", "err_deg"), [("z2", 1.0, 0.0), ("none", 0.0, 180.0)])
def test_eval_scores_a_flipped_pose_by_the_category_symmetry(tmp_path, symmetry, acc, err_deg):
    """One target, predicted turned by pi about z (ADD 3.4 without symmetry: under the 4.7
    matching gate, so it is matched either way): right for z2, 180 degrees off for none."""
    root = tmp_path / "ds"
    cat = CategoryInfo([-2, -1, -0.7], [2, 1, 0.7], symmetry=symmetry)
    records.write_dataset_info(
        root, DatasetInfo("t", "m", {"car": cat}, {1: ModelInfo("car", "a")})
    )
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    obj = ObjectRecord(1, T_GT, None, C2FInfo("car", "a", "target", level=0))
    frame = FrameRecord(0, CameraRecord(K), [obj])
    records.write_scene_labels(records.scene_dir(root, "test", 0), [frame])
    flipped = _pose(R_GT @ Rz(math.pi))
    pred = tmp_path / "pred.json"
    im = preds.ImagePrediction("test", 0, 0, "", 0.1, [preds.PredictedObject("car", 1.0, flipped)])
    preds.write(pred, [im], "ckpt", ["car"])
    o = evaluate(pred, root)["overall"]
    assert o["n"] == 1 and o["acc_pi6"] == acc and o["map"] == acc
    assert o["median_rot_err_deg"] == pytest.approx(err_deg, abs=1e-6)
    assert o["add_01d"] == acc
