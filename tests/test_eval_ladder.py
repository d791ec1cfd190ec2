"""`c2f eval` on occlusion ladders: the paired drop in accuracy between consecutive levels,
its bootstrap interval over ladders, and the paired accuracy per level, with hand-computed
values."""

import json
import math

import numpy as np
import pytest

from infer import evaluate as ev
from infer import predictions as preds
from infer.evaluate import evaluate, markdown_table
from infer.evaluate import main as eval_main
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
OK, NEAR, WRONG, MISSED = "ok", "near", "wrong", "missed"  # 0, 12, 40 degrees off; no estimate
OFF_DEG = {OK: 0.0, NEAR: 12.0, WRONG: 40.0}


def _pose(x):
    return se3.make_transform(se3.rotation_about("z", 0.3), [x, 0.0, 12.0])


def _write_ladders(root, ladders):
    """ladders: {scene_id: {gt_id: [(measured level, outcome) per level 0..3]}}: image im_id
    requests level im_id; targets 6 m apart (over the 4.7 m matching gate)."""
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
                       {1: ModelInfo("car", "a")})  # fmt: skip
    records.write_dataset_info(root, info)
    images = []
    for sid, targets in ladders.items():
        frames = []
        for im_id in range(4):
            objs, found = [], []
            for gt_id, steps in targets.items():
                measured, outcome = steps[im_id]
                T = _pose(6.0 * gt_id)
                extra = {"ladder": sid, "requested_level": im_id}
                c2f = C2FInfo("car", "a", "target", level=measured, extra=extra)
                objs.append(ObjectRecord(1, T, None, c2f))
                if outcome != MISSED:
                    P = T.copy()
                    P[:3, :3] = se3.rotation_about("x", math.radians(OFF_DEG[outcome])) @ T[:3, :3]
                    found.append(preds.PredictedObject("car", 1.0, P))
            frames.append(FrameRecord(im_id, CameraRecord(K), objs))
            images.append(preds.ImagePrediction("test", sid, im_id, "", 0.1, found))
        records.write_scene_labels(records.scene_dir(root, "test", sid), frames)
    return images


LADDERS = {
    # ladder 0: a0 right, right, wrong, wrong; a1 right, then missed
    0: {0: [(0, OK), (1, OK), (2, WRONG), (3, WRONG)],
        1: [(0, OK), (1, MISSED), (2, MISSED), (3, MISSED)]},
    # ladder 1: b0 right throughout, but its L3 image measured L2: absent at L3
    1: {0: [(0, OK), (1, OK), (2, OK), (3 - 1, OK)]},
    # ladder 2: c0 12 degrees off throughout: right at pi/6, wrong at pi/18
    2: {0: [(0, NEAR), (1, NEAR), (2, NEAR), (3, NEAR)]},
}  # fmt: skip


def _scored(tmp_path):
    images = _write_ladders(tmp_path / "ds", LADDERS)
    pred = tmp_path / "pred.json"
    preds.write(pred, images, "ckpt", ["car"])
    return pred, evaluate(pred, tmp_path / "ds")


def test_paired_drops_and_levels_known_values(tmp_path):
    _, res = _scored(tmp_path)
    lad = res["ladder"]
    p01, p12, p23 = lad["pairs"]
    # L0 -> L1 (acc_pi6): a0 1-1, a1 1-0, b0 1-1, c0 1-1 -> 1/4 over 4 pairs, 3 ladders.
    assert (p01["from"], p01["to"], p01["n_pairs"], p01["n_ladders"]) == (0, 1, 4, 3)
    assert p01["drop_acc_pi6"] == pytest.approx(0.25)
    assert p01["drop_acc_pi18"] == pytest.approx(0.25)  # c0 is 0 - 0 at pi/18
    # L1 -> L2: a0 1-0, a1 0-0, b0 1-1, c0 1-1 -> 1/4.
    assert p12["n_pairs"] == 4 and p12["drop_acc_pi6"] == pytest.approx(0.25)
    # L2 -> L3: b0 is not present at L3 (measured L2): a0 0-0, a1 0-0, c0 1-1 -> 0.
    assert (p23["n_pairs"], p23["n_ladders"]) == (3, 2) and p23["drop_acc_pi6"] == 0.0
    assert p23["ci95_acc_pi6"] == [0.0, 0.0]
    # L0 -> L1 interval: ladder sums (2 pairs, drop 1), (1, 0), (1, 0); a resample without
    # ladder 0 (p = 8/27) gives 0, one of ladder 0 thrice (p = 1/27 > 2.5%) gives 3/6.
    assert p01["ci95_acc_pi6"] == pytest.approx([0.0, 0.5])
    # Levels: targets present at all four levels of their ladder: a0, a1, c0 (not b0).
    lv = lad["levels"]
    assert set(lv) == {"0", "1", "2", "3"}
    assert all(lv[k]["n"] == 3 and lv[k]["n_ladders"] == 2 for k in lv)
    expect_pi6 = {"0": 1.0, "1": 2 / 3, "2": 1 / 3, "3": 1 / 3}
    expect_pi18 = {"0": 2 / 3, "1": 1 / 3, "2": 0.0, "3": 0.0}
    for k in lv:
        assert lv[k]["acc_pi6"] == pytest.approx(expect_pi6[k])
        assert lv[k]["acc_pi18"] == pytest.approx(expect_pi18[k])
    assert lad["resamples"] == ev.BOOTSTRAP_RESAMPLES and lad["seed"] == ev.BOOTSTRAP_SEED
    # The per-level table is the unpaired one (b0's L3 image counts at L2 there).
    assert res["per_level"]["2"]["n"] == 5 and res["per_level"]["3"]["n"] == 3


def test_level_intervals_and_ratios_to_l0_known_values(tmp_path):
    _, res = _scored(tmp_path)
    lad = res["ladder"]
    # Complete targets: a0, a1 (ladder 0) and c0 (ladder 2). L1 at pi/6: a0 1, a1 0, c0 1.
    # Ladder sums (1 of 2) and (1 of 1): resamples give 2/4, 2/3, 2/3, 1 -> [0.5, 1].
    assert lad["levels"]["1"]["ci95_acc_pi6"] == pytest.approx([0.5, 1.0])
    assert lad["levels"]["0"]["ci95_acc_pi6"] == [1.0, 1.0]
    r = lad["ratios"]
    assert set(r) == {"1", "2", "3"} and all(r[k]["n"] == 3 for k in r)
    # acc(L) / acc(L0): pi/6 L0 3/3, so the ratios are the accuracies; pi/18 L0 2/3 (a0, a1).
    assert r["1"]["acc_pi6"] == pytest.approx(2 / 3) and r["2"]["acc_pi6"] == pytest.approx(1 / 3)
    assert r["1"]["acc_pi18"] == pytest.approx(0.5) and r["2"]["acc_pi18"] == 0.0
    # L1 pi/6 ratio per ladder (num, den): (1, 2), (1, 1): the same resamples as above.
    assert r["1"]["ci95_acc_pi6"] == pytest.approx([0.5, 1.0])
    # pi/18: ladder 2 has den 0; the resample of ladder 2 twice (no denominator) is left out,
    # the rest give 1/2 (ladder 0 twice) or 1/2 (mixed): [0.5, 0.5].
    assert r["1"]["ci95_acc_pi18"] == pytest.approx([0.5, 0.5])
    md = ev.markdown_table(res)
    assert "acc_pi6 / L0" in md and "0.667 [0.500, 1.000]" in md


def test_ratio_bootstrap_zero_denominator():
    ratio, ci = ev._cluster_bootstrap_ratio([np.array([[1.0, 0.0]])] * 2, 1)
    assert np.isnan(ratio[0]) and np.isnan(ci[0][0]) and np.isnan(ci[1][0])
    assert ev._finite(ratio[0]) is None
    ratio, ci = ev._cluster_bootstrap_ratio([np.array([[1.0, 2.0]])], 1)
    assert ratio[0] == 0.5 and ci is None  # one ladder: no interval


def test_bootstrap_interval_known_values_and_determinism():
    # Two ladders of one pair each, drops 1 and 0: resamples give 1, 1/2, 1/2, 0 equally
    # likely, so the 2.5% and 97.5% quantiles are 0 and 1.
    mean, (lo, hi) = ev.cluster_bootstrap([np.array([[1.0]]), np.array([[0.0]])])
    assert mean[0] == 0.5 and lo[0] == 0.0 and hi[0] == 1.0
    clusters = [np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([[-1.0, 0.0]]), np.array([[1.0, 1.0]])]
    a, b = ev.cluster_bootstrap(clusters), ev.cluster_bootstrap(clusters)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])  # fixed seed
    assert np.allclose(a[0], [0.25, 0.5])  # over all rows, not the mean of ladder means
    assert ev.cluster_bootstrap([np.array([[1.0]])])[1] is None  # one ladder: no interval


def test_cli_writes_the_ladder_section(tmp_path):
    pred, _ = _scored(tmp_path)
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(tmp_path / "ds"), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["ladder"]["pairs"][0]["drop_acc_pi6"] == 0.25
    md = out.with_suffix(".md").read_text()
    assert "Occlusion ladders, paired" in md
    assert "| L0 -> L1 | 4 | 3 | 0.250 [0.000, 0.500] | 0.250 [0.000, 0.500] |" in md
    assert (
        "| L1 | 3 | 2 | 0.667 [0.500, 1.000] | 0.333 [0.000, 0.500] | 0.667 [0.500, 1.000] | "
        "0.500 [0.500, 0.500] |" in md
    )
    text = markdown_table({k: v for k, v in json.loads(out.read_text()).items() if k != "ladder"})
    assert "Occlusion ladders" not in text


def test_only_predicted_images_count(tmp_path):
    """Without predictions for ladder 0's L1 image, a0 and a1 are absent at L1: no L0 -> L1
    or L1 -> L2 pair from that ladder, and they drop out of the complete-ladder levels."""
    images = _write_ladders(tmp_path / "ds", LADDERS)
    pred = tmp_path / "pred.json"
    preds.write(pred, [im for im in images if (im.scene_id, im.im_id) != (0, 1)], "ckpt", ["car"])
    lad = evaluate(pred, tmp_path / "ds")["ladder"]
    assert [p["n_pairs"] for p in lad["pairs"]] == [2, 2, 3]
    assert lad["pairs"][0]["drop_acc_pi6"] == 0.0
    assert lad["levels"]["0"]["n"] == 1  # c0 only


def test_a_malformed_requested_level_is_bad_input(tmp_path, capsys):
    images = _write_ladders(tmp_path / "ds", {0: LADDERS[1]})
    path = records.scene_dir(tmp_path / "ds", "test", 0) / "scene_gt_c2f.json"
    data = json.loads(path.read_text())
    data["2"][0]["requested_level"] = 7
    path.write_text(json.dumps(data))
    pred = tmp_path / "pred.json"
    preds.write(pred, images, "ckpt", ["car"])
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(tmp_path / "ds"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "scene_gt_c2f.json[2][0].requested_level: expected 0-3" in err and "7" in err
    assert not out.exists()
