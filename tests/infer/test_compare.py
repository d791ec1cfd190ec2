"""`c2f compare`: two predictions of the same ladders paired target by target, with
hand-computed accuracies, differences, counts and bootstrap intervals; agreement with `c2f
eval`'s per-level accuracies; the refusals (other images, a dataset twice)."""

import json
import math

import numpy as np
import pytest

from c2f.cli import main as c2f_main
from infer import compare as cmp
from infer import predictions as preds
from infer.evaluate import evaluate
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
#: outcome -> degrees off the truth about x (None: no estimate, a missed target)
OFF = {"ok": 0.0, "near": 12.0, "wrong": 40.0, "miss": None}


def _pose(x):
    return se3.make_transform(se3.rotation_about("z", 0.3), [x, 0.0, 12.0])


def _ladders(root, outcomes):
    """A ladder dataset and its predictions under each model. outcomes: {scene_id: {gt_id:
    {model: [outcome at level 0..3]}}}; image im_id of a ladder requests (and measures) level
    im_id; targets 6 m apart (over the matching gate). Returns {model: [ImagePrediction]}."""
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
                       {1: ModelInfo("car", "a")})  # fmt: skip
    records.write_dataset_info(root, info)
    models = sorted({m for t in outcomes.values() for per in t.values() for m in per})
    images = {m: [] for m in models}
    for sid, targets in outcomes.items():
        frames = []
        for im_id in range(4):
            objs, found = [], {m: [] for m in models}
            for gt_id, per_model in targets.items():
                T = _pose(6.0 * gt_id)
                c2f = C2FInfo("car", "a", "target", level=im_id,
                              extra={"ladder": sid, "requested_level": im_id})  # fmt: skip
                objs.append(ObjectRecord(1, T, None, c2f))
                for m, steps in per_model.items():
                    off = OFF[steps[im_id]]
                    if off is not None:
                        P = T.copy()
                        P[:3, :3] = se3.rotation_about("x", math.radians(off)) @ T[:3, :3]
                        found[m].append(preds.PredictedObject("car", 1.0, P))
            frames.append(FrameRecord(im_id, CameraRecord(K), objs))
            for m in models:
                images[m].append(preds.ImagePrediction("test", sid, im_id, "", 0.1, found[m]))
        records.write_scene_labels(records.scene_dir(root, "test", sid), frames)
    return images


# A baseline "a" and a lever "b" on three ladders (levels 0..3 left to right).
OUTCOMES = {
    0: {0: {"a": ["ok", "ok", "wrong", "miss"], "b": ["ok", "ok", "ok", "wrong"]},
        1: {"a": ["ok", "wrong", "wrong", "wrong"], "b": ["ok", "ok", "near", "wrong"]}},
    1: {0: {"a": ["ok", "ok", "ok", "ok"], "b": ["ok", "wrong", "ok", "near"]}},
    2: {0: {"a": ["near", "near", "wrong", "wrong"], "b": ["near", "near", "near", "wrong"]}},
}  # fmt: skip


def _files(tmp_path, outcomes=OUTCOMES, name="ds"):
    images = _ladders(tmp_path / name, outcomes)
    paths = {}
    for m, ims in images.items():
        paths[m] = tmp_path / f"{name}_{m}.json"
        preds.write(paths[m], ims, f"ckpt_{m}", ["car"])
    return tmp_path / name, paths["a"], paths["b"]


def test_known_values_per_level(tmp_path):
    gt, a, b = _files(tmp_path)
    res = cmp.compare([(str(gt), str(a), str(b))])
    lv = res["levels"]
    assert list(lv) == ["0", "1", "2", "3", "1-3", "all"]
    assert all(lv[k]["n"] == 4 and lv[k]["n_scenes"] == 3 for k in "0123")
    # L1 at pi/6: a right on (0,0), (1,0), (2,0): 3/4; b on (0,0), (0,1), (2,0): 3/4.
    # b only: (0,1); a only: (1,0).
    assert lv["1"]["acc_pi6_a"] == pytest.approx(0.75) and lv["1"]["acc_pi6_b"] == 0.75
    assert (lv["1"]["b_only_acc_pi6"], lv["1"]["a_only_acc_pi6"]) == (1, 1)
    assert lv["1"]["diff_acc_pi6"] == pytest.approx(0.0)
    # L2: a right on (1,0) only; b on all four (near counts at pi/6): +3/4; at pi/18 b has
    # (0,0) and (1,0), a has (1,0): +1/4.
    assert lv["2"]["acc_pi6_a"] == 0.25 and lv["2"]["acc_pi6_b"] == 1.0
    assert lv["2"]["diff_acc_pi6"] == pytest.approx(0.75)
    assert lv["2"]["diff_acc_pi18"] == pytest.approx(0.25)
    assert (lv["2"]["b_only_acc_pi6"], lv["2"]["a_only_acc_pi6"]) == (3, 0)
    # L3: a right on (1,0); b on (1,0) (12 degrees): equal at pi/6, b loses it at pi/18.
    assert lv["3"]["diff_acc_pi6"] == 0.0 and lv["3"]["diff_acc_pi18"] == pytest.approx(-0.25)
    # Over L1-L3: a 3 + 1 + 1 = 5 of 12, b 3 + 4 + 1 = 8 of 12.
    g = lv["1-3"]
    assert (g["n"], g["acc_pi6_a"], g["acc_pi6_b"]) == (12, pytest.approx(5 / 12),
                                                        pytest.approx(8 / 12))  # fmt: skip
    assert g["diff_acc_pi6"] == pytest.approx(3 / 12)
    assert lv["all"]["n"] == 16 and lv["0"]["diff_acc_pi6"] == 0.0
    # L2's interval over 3 scenes: per-scene sums of b - a (2 of 2, 0 of 1, 1 of 1); the
    # resample of scene 1 thrice (p = 1/27 > 2.5%) gives 0, of scene 0 thrice 1.
    assert lv["2"]["ci95_diff_acc_pi6"] == pytest.approx([0.0, 1.0])
    # L0: no target differs, so every resample gives 0.
    assert lv["0"]["ci95_diff_acc_pi6"] == [0.0, 0.0]


def test_accuracies_are_c2f_evals(tmp_path):
    gt, a, b = _files(tmp_path)
    res = cmp.compare([(str(gt), str(a), str(b))])
    for path, side in ((a, "a"), (b, "b")):
        ev = evaluate(path, gt)
        for level, figures in ev["per_level"].items():
            for name in ("acc_pi6", "acc_pi18"):
                assert res["levels"][level][f"{name}_{side}"] == pytest.approx(figures[name])


def test_same_predictions_no_difference(tmp_path):
    gt, a, _ = _files(tmp_path)
    res = cmp.compare([(str(gt), str(a), str(a))])
    for v in res["levels"].values():
        assert v["diff_acc_pi6"] == 0.0 and v["ci95_diff_acc_pi6"] == [0.0, 0.0]
        assert v["b_only_acc_pi6"] == v["a_only_acc_pi6"] == 0


def test_sets_pool_as_one(tmp_path):
    """Two datasets pooled give the figures of their targets together: here the same ladders
    written twice under two names, so the accuracies equal one set's and the counts double."""
    one = cmp.compare([tuple(map(str, _files(tmp_path, name="d1")))])
    two = cmp.compare([tuple(map(str, _files(tmp_path, name="d1"))),
                       tuple(map(str, _files(tmp_path, name="d2")))])  # fmt: skip
    for k, v in two["levels"].items():
        assert v["n"] == 2 * one["levels"][k]["n"]
        assert v["n_scenes"] == 2 * one["levels"][k]["n_scenes"]
        assert v["diff_acc_pi6"] == pytest.approx(one["levels"][k]["diff_acc_pi6"])
        assert v["b_only_acc_pi6"] == 2 * one["levels"][k]["b_only_acc_pi6"]
    # Twice the scenes: the interval of the mean narrows (or stays) at L2.
    w1 = np.diff(one["levels"]["2"]["ci95_diff_acc_pi6"])[0]
    w2 = np.diff(two["levels"]["2"]["ci95_diff_acc_pi6"])[0]
    assert w2 < w1


def test_cli_writes_json_and_table(tmp_path, capsys):
    gt, a, b = _files(tmp_path)
    out = tmp_path / "cmp" / "c.json"
    code = c2f_main(["compare", "--set", str(gt), str(a), str(b), "--names", "base", "lever",
                     "--out", str(out)])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "| L2 | 4 | 3 | 0.250 | 1.000 | +0.750 [+0.000, +1.000] | 3 | 0 |" in printed
    data = json.loads(out.read_text())
    assert data["names"] == ["base", "lever"] and data["sets"][0]["images"] == 12
    assert data["sets"][0]["targets"] == 16
    assert out.with_suffix(".md").read_text() == printed
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_other_images_refused(tmp_path, capsys):
    gt, a, b = _files(tmp_path)
    images, ckpt, cats = preds.read(b)
    short = tmp_path / "short.json"
    preds.write(short, images[:-1], ckpt, cats)
    out = tmp_path / "c.json"
    code = c2f_main(["compare", "--set", str(gt), str(a), str(short), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "predict different images" in err and str(short) in err
    assert "1 only in the first" in err and "('test', 2, 3)" in err
    assert not out.exists()


def test_dataset_twice_refused(tmp_path, capsys):
    gt, a, b = _files(tmp_path)
    code = c2f_main(["compare", "--set", str(gt), str(a), str(b), "--set", str(gt), str(b),
                     str(a)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "--set 2" in err and "already set 1's" in err


def test_out_over_an_input_refused(tmp_path, capsys):
    gt, a, b = _files(tmp_path)
    code = c2f_main(["compare", "--set", str(gt), str(a), str(b), "--out", str(a)])
    assert code == 2 and "--out" in capsys.readouterr().err
    assert json.loads(a.read_text())  # the input is untouched
