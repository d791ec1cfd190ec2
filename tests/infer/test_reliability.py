"""The reliability report (infer.reliability) with known values, and `c2f eval`'s use of it:
the ECE and diagram of calibrated probabilities against the eval's own matching."""

import json
import math

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import evaluate
from infer.evaluate import main as eval_main
from infer.reliability import reliability
from posecore import records, se3
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    ModelInfo,
    ObjectRecord,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def test_ece_and_brier_known_values():
    # bins [0, .1): p .05, y 0; [.1, .2): .15, 0; [.9, 1]: .95 and .95, one real -> gaps .05,
    # .15, .45 (twice): ECE = (.05 + .15 + 2 x .45) / 4
    r = reliability([0.05, 0.15, 0.95, 0.95], [0, 0, 1, 0])
    assert r["ece"] == pytest.approx((0.05 + 0.15 + 0.9) / 4)
    assert r["brier"] == pytest.approx((0.05**2 + 0.15**2 + 0.05**2 + 0.95**2) / 4)
    assert [b["n"] for b in r["bins"]] == [1, 1, 0, 0, 0, 0, 0, 0, 0, 2]
    assert r["bins"][9]["positive_rate"] == 0.5 and r["bins"][2]["mean_probability"] is None
    assert (r["n"], r["positives"]) == (4, 1)


def test_a_calibrated_set_scores_near_zero_and_p_one_is_in_the_last_bin():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 1, 200_000)
    y = rng.uniform(0, 1, p.shape) < p  # real with exactly the stated probability
    assert reliability(p, y)["ece"] < 0.01
    assert reliability([1.0, 0.0], [1, 0])["ece"] == 0.0
    assert reliability([1.0], [1])["bins"][9]["n"] == 1
    assert reliability([], [])["ece"] is None
    with pytest.raises(ValueError, match="shapes"):
        reliability([0.5], [1, 0])


def _pose(x):
    return se3.make_transform(se3.rotation_about("z", 0.3), [x, 0.0, 12.0])


def test_eval_reports_the_ece_of_predicted_probabilities(tmp_path):
    """Two images, one car each. Estimates (probability): on the car 0.9 and a duplicate on it
    0.8 (a duplicate claims nothing: label 0), 20 m off 0.7 (label 0), and in the second image
    on its car 0.6. Bins: [.9, 1] 0.9/1 -> gap .1; [.8, .9) .8/0 -> .8; [.7, .8) .7/0 -> .7;
    [.6, .7) .6/1 -> .4; ECE = (.1 + .8 + .7 + .4) / 4 = 0.5."""
    root = tmp_path / "ds"
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
                       {1: ModelInfo("car", "a")})  # fmt: skip
    records.write_dataset_info(root, info)
    for sid in range(2):
        obj = ObjectRecord(1, _pose(0), None, C2FInfo("car", "a", "target", level=0))
        records.write_scene_labels(records.scene_dir(root, "test", sid),
                                   [FrameRecord(0, CameraRecord(K), [obj])])  # fmt: skip
    P = preds.PredictedObject
    images = [
        preds.ImagePrediction("test", 0, 0, "", 0.1, [
            P("car", 3.0, _pose(0), probability=0.9), P("car", 2.0, _pose(0.1), probability=0.8),
            P("car", 1.0, _pose(20), probability=0.7)]),
        preds.ImagePrediction("test", 1, 0, "", 0.1, [P("car", 1.0, _pose(0), probability=0.6)]),
    ]  # fmt: skip
    pred = tmp_path / "p.json"
    preds.write(pred, images, "ckpt", ["car"])
    cal = evaluate(pred, root)["calibration"]
    assert (cal["n"], cal["positives"]) == (4, 2)
    assert cal["ece"] == pytest.approx(0.5)
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(root), "--out", str(out)]) == 0
    assert math.isclose(json.loads(out.read_text())["calibration"]["ece"], 0.5)
    assert (tmp_path / "m.reliability.png").stat().st_size > 1000
    assert "ECE 0.500" in (tmp_path / "m.md").read_text()


def test_predictions_without_probabilities_have_no_calibration_section(tmp_path):
    root = tmp_path / "ds"
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
                       {1: ModelInfo("car", "a")})  # fmt: skip
    records.write_dataset_info(root, info)
    obj = ObjectRecord(1, _pose(0), None, C2FInfo("car", "a", "target", level=0))
    records.write_scene_labels(records.scene_dir(root, "test", 0),
                               [FrameRecord(0, CameraRecord(K), [obj])])  # fmt: skip
    pred = tmp_path / "p.json"
    preds.write(pred, [preds.ImagePrediction("test", 0, 0, "", 0.1,
                                             [preds.PredictedObject("car", 1.0, _pose(0))])],
                "ckpt", ["car"])  # fmt: skip
    assert "calibration" not in evaluate(pred, root)
