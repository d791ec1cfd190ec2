"""infer.calibrate: the logistic fit against known parameters, the detection labels on known
poses, the file's checks, and `c2f infer` applying a calibration (probabilities written,
estimates under estimate.min_probability dropped; none by default)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from infer import calibrate
from infer.calibrate import Calibration, detection_labels, features, fit
from posecore import records
from posecore.cuboid import add_keypoints


def test_features_are_known_values():
    x = features({"evidence_explained": 50.0, "silhouette_cells": 200})
    assert x == pytest.approx([0.5, 0.25, math.log(200)])


def test_fit_recovers_a_known_logistic_model():
    """Labels drawn from sigmoid(2 z0 - 1 z1 + 0.5) over standardised features: the fit finds
    those weights and calibrated probabilities."""
    rng = np.random.default_rng(0)
    X = rng.normal([1.0, 0.2, 4.0], [0.5, 0.1, 0.3], size=(20000, 3))
    Z = (X - X.mean(0)) / X.std(0)
    p = 1 / (1 + np.exp(-(Z @ np.array([2.0, -1.0, 0.0]) + 0.5)))
    y = (rng.uniform(size=len(p)) < p).astype(float)
    c = fit(X, y, {"data": "synthetic"})
    assert c.weights == pytest.approx([2.0, -1.0, 0.0], abs=0.1)
    assert c.intercept == pytest.approx(0.5, abs=0.1)
    assert c.fitted_on["data"] == "synthetic" and c.fitted_on["estimates"] == 20000
    # probability of one row equals the closed form with the fitted numbers
    row = {"evidence_explained": 100 * X[0, 0], "silhouette_cells": math.exp(X[0, 2])}
    z = (features(row) - np.array(c.mean)) / np.array(c.std)
    assert c.probability(row) == pytest.approx(1 / (1 + math.exp(-(z @ c.weights + c.intercept))))


def test_fit_needs_both_labels():
    X = np.ones((20, 3))
    with pytest.raises(ValueError, match="at least 5 estimates of each label"):
        fit(X, np.r_[np.ones(17), np.zeros(3)])


def _pose(x: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, 0.0, 10.0]
    return T


class _E:
    def __init__(self, x):
        self.cam_from_obj = _pose(x)


def test_detection_labels_claim_each_target_once():
    """Targets at x = 0 and x = 10 (a 4 x 2 x 1.5 cuboid: diameter ~4.7): the first estimate
    near 0 is a detection, the second near 0 a duplicate, one at 5 is near neither, and one
    near 10 is a detection."""
    kp = add_keypoints(np.array([-2.0, -1.0, -0.75]), np.array([2.0, 1.0, 0.75]))
    labels = detection_labels([_E(0.2), _E(-0.3), _E(5.0), _E(9.5)], [_pose(0), _pose(10)], kp)
    assert labels == [1, 0, 0, 1]
    assert detection_labels([_E(0.0)], [], kp) == [0]


def _calibration_file(tmp_path, intercept: float, change: dict | None = None) -> str:
    c = Calibration([0.0] * 3, [1.0] * 3, [0.0] * 3, intercept, {"data": "hand-made"})
    data = c.to_json() | (change or {})
    path = tmp_path / "calib.json"
    path.write_text(json.dumps(data))
    return str(path)


def test_the_file_round_trips_and_bad_fields_are_named(tmp_path):
    path = _calibration_file(tmp_path, math.log(0.7 / 0.3))
    c = Calibration.read(path)
    assert c.probability({"evidence_explained": 3.0, "silhouette_cells": 9}) == pytest.approx(0.7)
    for change, field in (({"schema": "x"}, "schema"), ({"std": [1.0, 0.0, 1.0]}, "std"),
                          ({"weights": [1.0]}, "weights"), ({"intercept": "a"}, "intercept"),
                          ({"features": ["a", "b", "c"]}, "features")):  # fmt: skip
        bad = _calibration_file(tmp_path, 0.0, change)
        with pytest.raises(records.RecordError, match=rf"calib\.json\.{field}"):
            Calibration.read(bad)


def test_default_path_is_beside_the_checkpoint():
    assert str(calibrate.default_path("run/checkpoints/last.pt")).endswith(
        "run/checkpoints/last.calibration.json"
    )


# c2f infer with a calibration: `setup` (tests/infer/conftest.py) is a tiny checkpoint


def _predict_synthetic(setup, calib: str | None, min_probability: float):
    """The predictor's estimates of a synthetic feature map showing one cuboid (the 2-step
    checkpoint finds nothing; the calibration step after the estimator is what is tested)."""

    from infer.config import EstimateConfig, InferConfig, RefineConfig
    from infer.estimate import CategoryModel
    from infer.predictor import Predictor, Prepared
    from posecore import pascal3d
    from posecore.cuboid import make_cuboid
    from posecore.pascal3d import Viewpoint
    from testing.features import smooth_vertex_features, synthetic_feature_map

    ckpt, _, _ = setup
    K = np.array([[375.0, 0, 27.5], [0, 375.0, 19.5], [0, 0, 1]])
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 600)
    vfeat = smooth_vertex_features(mesh.vertices, 64, 0, length=0.2)
    gt = pascal3d.to_cam_from_obj(Viewpoint(2.2, 0.25, 0.05, 26.0, 28.0, 20.0, 375.0), K)
    rng = np.random.default_rng(3)
    fmap, clutter, _, _ = synthetic_feature_map(mesh, vfeat, [gt], K, (40, 56), rng, 0.06, 0.0)
    cfg = InferConfig(refine=RefineConfig(steps=3, milestones=(1,)), calibration=calib,
                      estimate=EstimateConfig(min_probability=min_probability,
                                              second_round_steps=1))  # fmt: skip
    predictor = Predictor(ckpt, "cpu", cfg)
    predictor.models = [CategoryModel("car", mesh, vfeat, clutter)]
    from infer.coarse import Proposal

    init = {"car": [Proposal(gt, 1.0, 0, 0, (28.0, 20.0))]}
    predictor.box_proposals = lambda prep, boxes: init  # start at the truth: no coarse search
    ests, _ = predictor.predict_prepared(Prepared(fmap, K, 1.0, (0, 0), 0.0), boxes={})
    return ests


def test_the_predictor_adds_probabilities_and_drops_the_unlikely(setup, tmp_path):
    """A calibration giving every estimate probability 0.7: the estimate is kept at
    min_probability 0.5 with probability 0.7, dropped at 0.8; without one, no probability."""
    calib = _calibration_file(tmp_path, math.log(0.7 / 0.3))
    (plain,) = _predict_synthetic(setup, None, 0.5)
    assert "probability" not in plain.extra
    (kept,) = _predict_synthetic(setup, calib, 0.5)
    assert kept.extra["probability"] == pytest.approx(0.7)
    assert _predict_synthetic(setup, calib, 0.8) == []


def test_a_calibration_beside_the_checkpoint_is_found(tmp_path):
    from infer.calibration import load_calibration

    ckpt = tmp_path / "last.pt"
    assert load_calibration(ckpt, "") == (None, None)
    calibrate.default_path(ckpt).write_text(open(_calibration_file(tmp_path, 0.0)).read())
    calib, path = load_calibration(ckpt, "")
    assert path == calibrate.default_path(ckpt) and calib.intercept == 0.0
    assert load_calibration(ckpt, None) == (None, None)
    with pytest.raises(ValueError, match="calibration: .*nope.json not found"):
        load_calibration(ckpt, str(tmp_path / "nope.json"))


def test_predictions_keep_the_probability():
    from infer import predictions as preds

    objs = [preds.PredictedObject("car", 3.0, np.eye(4), None, 0.25),
            preds.PredictedObject("car", 1.0, np.eye(4))]  # fmt: skip
    im = preds.ImagePrediction("s", 0, 0, "x.png", 0.0, objs)
    data = preds.to_json([im], "ck")
    assert data["images"][0]["objects"][0]["probability"] == 0.25
    assert "probability" not in data["images"][0]["objects"][1]


def test_calibrate_bad_input_exits_2_and_writes_nothing(setup, tmp_path, capsys):
    ckpt, data, conf = setup
    out = str(tmp_path / "c.json")
    cases = (
        (["--data", str(tmp_path / "none"), "--out", out], "none"),
        (["--data", str(data), "--max-images", "0", "--out", out], "--max-images"),
        (["--data", str(data), "--out", str(tmp_path)], "--out"),
    )
    for args, named in cases:
        rc = calibrate.main(["--checkpoint", str(ckpt), "--config", str(conf), *args])
        assert rc == 2
        assert named in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()
