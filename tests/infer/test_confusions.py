"""`c2f eval`'s cross-category confusions, with known values on hand-written predictions: an
estimate of category A left without a target of A that falls within the matching gate of a
target of category B (ADD over B's keypoints below B's diameter) is a confusion A -> B."""

import json
import math

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import evaluate, markdown_table
from infer.evaluate import main as eval_main
from posecore import metrics, records, se3
from posecore.cuboid import add_keypoints, diagonal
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
CAR = ([-0.9, -2.2, -0.7], [0.9, 2.2, 0.7])
BUS = ([-1.3, -6.0, -1.6], [1.3, 6.0, 1.6])
IDS = {"car": 1, "bus": 2}


def _pose(x, yaw=0.0, z=30.0):
    return se3.make_transform(se3.rotation_about("z", yaw), [x, 0.0, z])


def _write(root, scenes):
    """scenes: [[(category, pose), ...] per scene], one image each, all targets at L0."""
    info = DatasetInfo("t", "m", {"car": CategoryInfo(*CAR), "bus": CategoryInfo(*BUS)},
                       {1: ModelInfo("car", "a"), 2: ModelInfo("bus", "b")})  # fmt: skip
    records.write_dataset_info(root, info)
    for sid, targets in enumerate(scenes):
        objs = [ObjectRecord(IDS[c], T, None, C2FInfo(c, "x", "target", level=0))
                for c, T in targets]  # fmt: skip
        records.write_scene_labels(
            records.scene_dir(root, "test", sid), [FrameRecord(0, CameraRecord(K), objs)]
        )
    return root


def _predict(path, per_scene, categories=("car", "bus")):
    """per_scene: [[(category, score, pose), ...] per scene]."""
    images = [preds.ImagePrediction("test", sid, 0, "", 0.1,
                                    [preds.PredictedObject(c, s, T) for c, s, T in objs])
              for sid, objs in enumerate(per_scene)]  # fmt: skip
    preds.write(path, images, "ckpt", list(categories))
    return path


def _case(tmp_path):
    """Image A: a car at x = -5, a bus at x = +5. B: a bus. C: a car.
    A: car 0.9 exact on its car (own), car 0.8 exact on the bus (car -> bus), bus 0.7 exact on
       the bus (own: the per-category matching is not affected by the car on it).
    B: car 0.6 on the bus turned 20 degrees (ADD over the bus's keypoints 1.57 m, under its
       12.69 m diameter: car -> bus), bus 0.5 30 m behind (no target near: not matched).
    C: car 0.4 exact (own), car 0.3 exact again (a duplicate: no target left, and no target of
       another category: nothing), bus 0.35 exact on the car (bus -> car)."""
    car_a, bus_a, bus_b, car_c = _pose(-5), _pose(5), _pose(0), _pose(0)
    ds = _write(tmp_path / "ds", [[("car", car_a), ("bus", bus_a)], [("bus", bus_b)],
                                  [("car", car_c)]])  # fmt: skip
    pred = [[("car", 0.9, car_a), ("car", 0.8, bus_a), ("bus", 0.7, bus_a)],
            [("car", 0.6, _pose(0, math.radians(20))), ("bus", 0.5, _pose(0, z=60.0))],
            [("car", 0.4, car_c), ("car", 0.3, car_c), ("bus", 0.35, car_c)]]  # fmt: skip
    return _predict(tmp_path / "pred.json", pred), ds


def test_confusions_known_values(tmp_path):
    pred, ds = _case(tmp_path)
    # the premise of image B: the turned car estimate is inside the bus's gate
    kp = add_keypoints(*BUS)
    add = float(metrics.add_error(_pose(0, math.radians(20)), _pose(0), kp))
    assert 1.0 < add < diagonal(*map(np.array, BUS))
    res = evaluate(pred, ds)
    con = res["confusions"]
    assert con["pairs"] == {"bus->car": 1, "car->bus": 2}
    # matched: 3 estimates on their own category's target (A car, A bus, C car) + 3 confused
    assert con["confused"] == 3 and con["matched"] == 6 and con["share"] == pytest.approx(0.5)
    assert con["categories"] == ["bus", "car"]
    # the accuracies keep the per-category matching: every target was found exactly but B's
    # bus (its only bus estimate is 30 m off)
    assert res["per_category"]["car"]["acc_pi18"] == 1.0
    assert res["per_category"]["bus"]["n"] == 2 and res["per_category"]["bus"]["acc_pi6"] == 0.5
    line = [x for x in markdown_table(res).splitlines() if x.startswith("Cross-category")]
    assert line and "3 of 6 matched estimates (50.0%): bus->car 1, car->bus 2." in line[0]


def test_an_estimate_is_confused_once_and_only_without_its_own_target(tmp_path):
    """Two car estimates on one bus: the first claims it (car -> bus), the second finds no
    unclaimed bus (nothing). A car estimate that claims a car target next to a bus is no
    confusion even when it is also within the bus's gate."""
    car, bus = _pose(-1.0), _pose(1.0)  # 2 m apart: the car estimate is near both
    ds = _write(tmp_path / "ds", [[("car", car), ("bus", bus)]])
    pred = _predict(tmp_path / "p.json", [[("car", 0.9, car), ("car", 0.8, bus),
                                           ("car", 0.7, bus)]])  # fmt: skip
    assert float(metrics.add_error(car, bus, add_keypoints(*BUS))) == pytest.approx(2.0)  # < 12.69
    con = evaluate(pred, ds)["confusions"]
    assert con["pairs"] == {"car->bus": 1} and con["matched"] == 2


def test_a_single_category_model_counts_its_estimates_on_other_categories(tmp_path):
    """A car-only model (predictions' categories ["car"]) on a dataset with a bus: its estimate
    on the bus is a confusion, and the table line says so; the bus is not scored."""
    ds = _write(tmp_path / "ds", [[("car", _pose(-5)), ("bus", _pose(5))]])
    pred = _predict(tmp_path / "p.json", [[("car", 0.9, _pose(-5)), ("car", 0.8, _pose(5))]],
                    categories=("car",))  # fmt: skip
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(ds), "--out", str(out)]) == 0
    m = json.loads(out.read_text())
    assert set(m["per_category"]) == {"car"}
    assert m["confusions"]["pairs"] == {"car->bus": 1} and m["confusions"]["share"] == 0.5
    assert "car->bus 1." in out.with_suffix(".md").read_text()


def test_one_category_no_confusion_line(tmp_path):
    """A car-only dataset and model: the section says none, and the table has no line."""
    info = DatasetInfo("t", "m", {"car": CategoryInfo(*CAR)}, {1: ModelInfo("car", "a")})
    root = tmp_path / "ds"
    records.write_dataset_info(root, info)
    T = _pose(0)
    records.write_scene_labels(
        records.scene_dir(root, "test", 0),
        [FrameRecord(0, CameraRecord(K), [ObjectRecord(1, T, None, C2FInfo("car", "a", "target",
                                                                         level=0))])],
    )  # fmt: skip
    pred = _predict(tmp_path / "p.json", [[("car", 0.9, T), ("car", 0.5, _pose(0, z=80.0))]],
                    categories=("car",))  # fmt: skip
    res = evaluate(pred, root)
    assert res["confusions"] == {"categories": ["car"], "pairs": {}, "confused": 0,
                                 "matched": 1, "share": 0.0}  # fmt: skip
    assert "Cross-category" not in markdown_table(res)
