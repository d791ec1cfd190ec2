"""`c2f eval`: mAP per occlusion level (other levels' targets ignored) and the mAP's ADD
threshold as a share of the category diameter or a length, with known values."""

import json
import math

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import evaluate, markdown_table
from infer.evaluate import main as eval_main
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

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
LOWER, UPPER = [-2.0, -1.0, -0.7], [2.0, 1.0, 0.7]
DIAMETER = math.sqrt(4**2 + 2**2 + 1.4**2)  # 4.686: 0.1d = 0.469


def _pose(x, angle=0.0, z=12.0):
    return se3.make_transform(se3.rotation_about("z", 0.3), [x, 0.0, z]) @ se3.make_transform(
        se3.rotation_about("x", angle), [0, 0, 0]
    )


def _write(root, scenes):
    """scenes: [[(pose, level), ...] per scene]: one image per scene, car targets."""
    info = DatasetInfo("t", "m", {"car": CategoryInfo(LOWER, UPPER)}, {1: ModelInfo("car", "a")})
    records.write_dataset_info(root, info)
    for sid, targets in enumerate(scenes):
        objs = [ObjectRecord(1, T, None, C2FInfo("car", "a", "target", level=lv))
                for T, lv in targets]  # fmt: skip
        frame = FrameRecord(0, CameraRecord(K), objs)
        records.write_scene_labels(records.scene_dir(root, "test", sid), [frame])


def _predict(path, per_scene):
    """per_scene: [[(score, pose), ...] per scene]."""
    images = [preds.ImagePrediction("test", sid, 0, "", 0.1,
                                    [preds.PredictedObject("car", s, T) for s, T in objs])
              for sid, objs in enumerate(per_scene)]  # fmt: skip
    preds.write(path, images, "ckpt", ["car"])
    return path


def _levels_case(tmp_path):
    """Image A: g1 (L0, x=-3) and g2 (L1, x=+3); B: g3 (L1); C: g4 (L0). Predictions by
    score: p1 0.9 exact on g2, p2 0.8 exact on g1, p3 0.7 far off in A (18 m behind), p4 0.6
    on g3 40 degrees off (ADD 0.7 > 0.1d: a false positive), p5 0.5 exact on g4."""
    g1, g2, g3, g4 = _pose(-3), _pose(3), _pose(0), _pose(0)
    _write(tmp_path / "ds", [[(g1, 0), (g2, 1)], [(g3, 1)], [(g4, 0)]])
    pred = [[(0.9, g2), (0.8, g1), (0.7, _pose(0, z=30.0))],
            [(0.6, _pose(0, math.radians(40)))], [(0.5, g4)]]  # fmt: skip
    return _predict(tmp_path / "pred.json", pred)


def test_map_per_level_ignores_the_other_levels_targets(tmp_path):
    res = evaluate(_levels_case(tmp_path), tmp_path / "ds", add_threshold="0.1d")
    # Overall, 4 positives: TP TP FP FP TP -> PR (1/4, 1) (2/4, 1) (2/4, 2/3) (2/4, 1/2)
    # (3/4, 3/5): AP = 2/4 x 1 + 1/4 x 3/5.
    assert res["overall"]["map"] == pytest.approx(0.5 + 0.25 * 0.6)
    # L0: images A and C; g2 ignored, so p1 (exact on g2) is dropped, not a false positive:
    # p2 TP, p3 FP, p5 TP -> PR (1/2, 1) (1/2, 1/2) (1, 2/3): AP = 1/2 + 1/2 x 2/3.
    # (Counted as a false positive, p1 would make it 1/2 x 1/2 + 1/2 x 1/2 = 0.5.)
    assert res["per_level"]["0"]["map"] == pytest.approx(0.5 + 0.5 * 2 / 3)
    # L1: images A and B; g1 ignored: p1 TP, p2 dropped, p3 FP, p4 FP -> AP = 1/2 x 1.
    assert res["per_level"]["1"]["map"] == pytest.approx(0.5)
    assert res["per_level"]["0"]["n"] == 2 and res["per_level"]["0"]["acc_pi6"] == 1.0
    assert res["per_level"]["1"]["n"] == 2 and res["per_level"]["1"]["acc_pi6"] == 0.5
    assert "ladder" not in res  # no ladder data
    table = markdown_table(res)
    assert "| L0 | 2 | 1.000 | 1.000 |" in table and table.count("0.833") == 2  # map, map_01d


def test_map_ignored_ground_truth_rules():
    """A prediction passing on an ignored ground truth is dropped; one failing the thresholds
    on it (its nearest) is a false positive; a second one on it is a duplicate (FP)."""
    kp = add_keypoints(LOWER, UPPER)
    pos, ign = _pose(-3), _pose(3)
    gts = [metrics.GroundTruth("a", pos), metrics.GroundTruth("a", ign, ignore=True)]

    def ap(*dets):
        d = [metrics.Detection("a", s, T) for s, T in dets]
        return metrics.mean_average_precision(d, gts, kp, add_threshold=0.5)

    assert ap((0.9, ign), (0.8, pos)) == 1.0  # dropped, then TP
    off = _pose(3, math.radians(40))  # nearest is the ignored one, ADD 0.7 > 0.5
    assert ap((0.9, off), (0.8, pos)) == pytest.approx(0.5)  # FP then TP: PR (1, 1/2)
    assert ap((0.9, ign), (0.8, ign), (0.7, pos)) == pytest.approx(0.5)  # dropped, FP, TP
    assert math.isnan(metrics.mean_average_precision([], gts[1:], kp))  # no positive
    assert ap((0.9, ign)) == 0.0  # nothing left on the curve: no positive found


def _one_target(tmp_path, offset):
    """One L0 target; its prediction offset by `offset` metres along x (ADD = offset)."""
    T = _pose(0)
    _write(tmp_path / "ds", [[(T, 0)]])
    P = T.copy()
    P[0, 3] += offset
    return _predict(tmp_path / "pred.json", [[(1.0, P)]])


@pytest.mark.parametrize(
    ("threshold", "map_", "value", "unit", "length"),
    [
        ("0.1d", 1.0, 0.1, "diameter", 0.1 * DIAMETER),  # 0.3 < 0.469
        ("0.05d", 0.0, 0.05, "diameter", 0.05 * DIAMETER),  # 0.3 > 0.234
        ("0.35", 1.0, 0.35, "m", 0.35),
        (0.25, 0.0, 0.25, "m", 0.25),  # a float is a length, as before
    ],
)
def test_add_threshold_share_of_diameter_or_length(tmp_path, threshold, map_, value, unit, length):
    pred = _one_target(tmp_path, 0.3)
    res = evaluate(pred, tmp_path / "ds", add_threshold=threshold)
    assert res["overall"]["map"] == map_ and res["per_level"]["0"]["map"] == map_
    th = res["thresholds"]
    assert th["map_add"] == value and th["map_add_unit"] == unit and th["length_unit"] == "m"
    assert th["map_add_by_category"]["car"] == pytest.approx(length)
    assert th["map_rot"] == pytest.approx(math.pi / 3) and th["map_rot_unit"] == "rad"


def test_cli_default_is_the_papers_5_units_beside_the_strict_tenth_of_the_diameter(
    tmp_path, capsys
):
    pred = _one_target(tmp_path, 0.6)  # 0.6 m: inside 5.0 m, outside 0.1 x 4.69 m
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(tmp_path / "ds"), "--out", str(out)]) == 0
    m = json.loads(out.read_text())
    assert m["overall"]["map"] == 1.0 and m["thresholds"]["map_add_unit"] == "m"
    assert m["thresholds"]["map_add"] == 5.0 and m["overall"]["map_01d"] == 0.0
    md = out.with_suffix(".md").read_text()
    assert "ADD < 5 m" in md or "ADD < 5.0 m" in md
    assert "rotation error < 60.0 deg" in md
    capsys.readouterr()
    args = ["--pred", str(pred), "--gt", str(tmp_path / "ds"), "--out", str(out)]
    assert eval_main([*args, "--add-threshold", "0.25"]) == 0
    assert json.loads(out.read_text())["overall"]["map"] == 0.0
    assert "ADD < 0.25 m" in out.with_suffix(".md").read_text()
    out.unlink()
    for bad in ("0d", "xd", "-1", "inf", "nan"):
        assert eval_main([*args, "--add-threshold", bad]) == 2, bad
        err = capsys.readouterr().err
        assert f"--add-threshold: expected a number > 0, got {bad}" in err and "0.1d" in err
        assert not out.exists()
