"""The loss landscape is lowest at the true pose; c2f eval on known predictions."""

import json
import math

import numpy as np
import pytest

from infer import predictions as preds
from infer.evaluate import evaluate
from infer.evaluate import main as eval_main
from infer.landscape import loss_landscape, plot_landscape
from infer.refine import ImageScores
from posecore import pascal3d, records, se3
from posecore.cuboid import make_cuboid
from posecore.pascal3d import Viewpoint
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    ModelInfo,
    ObjectRecord,
)
from testing.features import smooth_vertex_features, synthetic_feature_map


def test_landscape_minimum_at_the_true_pose(tmp_path):
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 600)
    vf = smooth_vertex_features(mesh.vertices, 64, 0, length=0.2)
    K = np.array([[375.0, 0, 27.5], [0, 375.0, 19.5], [0, 0, 1]])
    gt = pascal3d.to_cam_from_obj(Viewpoint(1.1, 0.3, 0.0, 25.0, 28.0, 20.0, 375.0), K)
    fmap, clutter, _, _ = synthetic_feature_map(
        mesh, vf, gt, K, (40, 56), np.random.default_rng(0), 0.06, 0.0
    )
    land = loss_landscape(ImageScores.compute(fmap, vf, clutter), mesh, K, gt)
    for dim, (offsets, losses) in land.items():
        centre = 1.0 if dim == "distance" else 0.0
        best = offsets[int(np.argmin(losses))]
        step = offsets[1] - offsets[0]
        assert abs(best - centre) <= step + 1e-9, (dim, best)
    plot_landscape(land, tmp_path / "l.png")
    assert (tmp_path / "l.png").stat().st_size > 1000


def _dataset(tmp_path):
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
                       {1: ModelInfo("car", "a")})  # fmt: skip
    records.write_dataset_info(tmp_path, info)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    poses = []
    for sid in range(4):
        T = se3.make_transform(se3.rotation_about("z", 0.3 * sid), [0.1 * sid, 0, 10.0])
        poses.append(T)
        c2f = C2FInfo("car", "a", "target", level=sid % 2, occ_ratio=0.0)
        frame = FrameRecord(0, CameraRecord(K), [ObjectRecord(1, T, None, c2f)])
        records.write_scene_labels(records.scene_dir(tmp_path, "test", sid), [frame])
    return poses


def test_eval_known_values(tmp_path):
    poses = _dataset(tmp_path / "ds")
    images = []
    for sid, T in enumerate(poses):
        P = T.copy()
        if sid == 1:  # 40 degrees off: wrong at pi/6 and pi/18
            P[:3, :3] = se3.rotation_about("x", math.radians(40)) @ T[:3, :3]
        if sid == 2:  # 12 degrees off: right at pi/6, wrong at pi/18
            P[:3, :3] = se3.rotation_about("x", math.radians(12)) @ T[:3, :3]
        objs = [] if sid == 3 else [preds.PredictedObject("car", 1.0, P)]  # scene 3: missed
        images.append(preds.ImagePrediction("test", sid, 0, "", 0.1, objs))
    pred_path = tmp_path / "pred.json"
    preds.write(pred_path, images, "ckpt", ["car"])
    res = evaluate(pred_path, tmp_path / "ds", add_threshold=0.5)
    o = res["overall"]
    assert o["n"] == 4
    assert o["acc_pi6"] == pytest.approx(2 / 4) and o["acc_pi18"] == pytest.approx(1 / 4)
    assert res["per_level"]["0"]["n"] == 2 and res["per_level"]["1"]["n"] == 2
    assert res["per_level"]["1"]["acc_pi6"] == pytest.approx(
        0.0
    )  # scenes 1 (40 deg) and 3 (missed)
    # mAP with ADD < 0.5: scene 0 TP (ADD 0), scene 1 FP (40 deg: ADD 0.70), scene 2 TP
    # (12 deg: ADD 0.21), 4 ground truths: PR (1/4, 1), (1/4, 1/2), (2/4, 2/3).
    assert o["map"] == pytest.approx(0.25 * 1.0 + 0.25 * 2 / 3)
    # CLI writes JSON, a table and a plot
    out = tmp_path / "m.json"
    assert (
        eval_main(["--pred", str(pred_path), "--gt", str(tmp_path / "ds"), "--out", str(out)]) == 0
    )
    assert json.loads(out.read_text())["overall"]["n"] == 4
    assert out.with_suffix(".md").is_file() and out.with_suffix(".png").is_file()


def test_eval_bad_predictions_file(tmp_path, capsys):
    _dataset(tmp_path / "ds")
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 99, "images": []}')
    assert eval_main(["--pred", str(bad), "--gt", str(tmp_path / "ds")]) == 2
    assert "schema_version" in capsys.readouterr().err


def test_landscape_bad_arguments_exit_2_before_the_model_loads(tmp_path, capsys):
    """Each bad argument is named (the checkpoint, missing too, is not reached) and an
    existing --out is left as it was."""
    from infer.landscape import viz_main

    _dataset(tmp_path / "ds")
    out = tmp_path / "l.png"
    out.write_bytes(b"earlier plot")
    base = ["landscape", "--checkpoint", str(tmp_path / "nope.pt"), "--input",
            str(tmp_path / "ds"), "--out", str(out)]  # fmt: skip
    for args, words in [
        (["--im", "3"], ["--im", "no image 3"]),
        (["--scene", "9"], ["--scene", "test/9"]),
        (["--gt-id", "1"], ["--gt-id", "1 objects"]),
        (["--split", "val"], ["--scene", "val/0"]),
    ]:
        assert viz_main(base + args) == 2, args
        err = capsys.readouterr().err
        assert all(w in err for w in words) and "nope.pt" not in err, (args, err)
        assert out.read_bytes() == b"earlier plot"
    assert viz_main([*base[:-1], str(tmp_path / "l.txt")]) == 2
    assert "--out" in capsys.readouterr().err


def test_eval_a_prediction_far_from_every_target_uses_none_up(tmp_path):
    """Two targets 3 units apart (the cuboid's diagonal is 4.6). The most confident prediction
    sits 20 units away, nearest to target A, with a wrong rotation; a less confident one is A
    at 5 degrees. Without a gate the far one would take A (rotation 90 deg) and the right one
    would go to B (ADD ~3, rotation off); with it, A is right and B unclaimed."""
    info = DatasetInfo("t", "m", {"car": CategoryInfo([-2, -1, -0.7], [2, 1, 0.7])},
                       {1: ModelInfo("car", "a")})  # fmt: skip
    root = tmp_path / "ds"
    records.write_dataset_info(root, info)
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    A = se3.make_transform(se3.rotation_about("z", 0.2), [-1.5, 0, 12.0])
    B = se3.make_transform(se3.rotation_about("z", 1.4), [1.5, 0, 12.0])
    objs = [ObjectRecord(1, T, None, C2FInfo("car", "a", "target", level=2, occ_ratio=0.4))
            for T in (A, B)]  # fmt: skip
    frame = FrameRecord(0, CameraRecord(K), objs)
    records.write_scene_labels(records.scene_dir(root, "test", 0), [frame])
    far = se3.make_transform(se3.rotation_about("x", math.pi / 2) @ A[:3, :3], [-1.5, 0, 32.0])
    right = A.copy()
    right[:3, :3] = se3.rotation_about("x", math.radians(5)) @ A[:3, :3]
    pred = [preds.PredictedObject("car", 9.0, far), preds.PredictedObject("car", 5.0, right)]
    pred_path = tmp_path / "pred.json"
    preds.write(pred_path, [preds.ImagePrediction("test", 0, 0, "", 0.1, pred)], "ckpt", ["car"])
    res = evaluate(pred_path, root)
    lv = res["per_level"]["2"]
    assert lv["n"] == 2 and lv["acc_pi6"] == pytest.approx(0.5)
    assert lv["acc_pi18"] == pytest.approx(0.5)  # A at 5 degrees; B unclaimed


def test_trace_stages_of_a_target_lost_to_a_wrong_duplicate():
    """Known events: a wrong proposal (id 0) refined onto the target (right), a second one
    (id 1) refined wrong; 0 dropped as 1's duplicate; 1 final. Lost at 'duplicate'; had 0
    been kept and final, 'ok'."""
    from infer.trace import target_stages

    kp = np.array([[-2, -1, -0.7], [2, 1, 0.7]], float)
    gt = se3.make_transform(se3.rotation_about("z", 0.3), [0.0, 0.0, 10.0])
    wrong = se3.make_transform(se3.rotation_about("z", 0.3 + math.pi), [0.0, 0.0, 10.0])
    near = gt.copy()
    near[:3, 3] += [0.2, 0.0, 0.3]

    def ev(event, i, pose, **kw):
        return {"event": event, "id": i, "round": 0, "category": "car", "pose": pose.tolist(), **kw}

    events = [ev("proposed", 0, wrong), ev("proposed", 1, wrong), ev("refined", 0, near),
              ev("refined", 1, wrong), ev("dropped", 0, near, reason="duplicate", by=1),
              ev("final", 1, wrong, confidence=3.0)]  # fmt: skip
    st = target_stages(events, gt, "car", kp)
    assert st == {"proposed": False, "refined": True, "kept": False, "final": False,
                  "lost": "duplicate"}  # fmt: skip
    events = events[:4] + [ev("dropped", 1, wrong, reason="duplicate", by=0),
                           ev("final", 0, near, confidence=3.0)]  # fmt: skip
    assert target_stages(events, gt, "car", kp)["lost"] == "ok"
    assert target_stages(events, gt, "bicycle", kp)["lost"] == "coarse"  # other category
    # A category symmetric under a half turn about z: the flipped pose is right everywhere.
    st = target_stages(events[:4] + events[-1:], gt, "car", kp, "z2")
    assert st["proposed"] and st["lost"] == "ok"
    assert target_stages(events[:4], gt, "car", kp, "none")["proposed"] is False


def test_trace_summary_counts_what_refinement_fixed_and_kept():
    """Four targets: wrong proposal fixed by refinement; wrong and not fixed; right and still
    right; right and lost in refinement. Known counts and the table's cells."""
    from infer.trace import markdown_table, summary

    def st(p, r, lost):
        return {"proposed": p, "refined": r, "kept": r, "final": lost == "ok", "lost": lost}

    stages = [st(False, True, "ok"), st(False, False, "coarse"), st(True, True, "ok"),
              st(True, False, "coarse")]  # fmt: skip
    s = summary(stages)
    assert s["n"] == 4 and s["proposed"] == 0.5 and s["refined"] == 0.5
    assert s["refinement"] == {"fixed": 1, "not_proposed": 2, "still_right": 1, "proposed": 2}
    assert s["lost"] == {"coarse": 2, "duplicate": 0, "round2": 0, "ok": 2}
    table = markdown_table({"overall": s, "per_level": {"1": summary(stages[:1])}})
    assert (
        "| overall | 4 | 0.500 | 0.500 | 0.500 | 0.500 | 2 | 0 | 0 | 2 | 1 / 2 | 1 / 2 |" in table
    )
    assert "| L1 | 1 | 0.000 | 1.000 | 1.000 | 1.000 | 0 | 0 | 0 | 1 | 1 / 1 | 0 / 0 |" in table
    assert summary([])["refinement"] == {"fixed": 0, "not_proposed": 0, "still_right": 0,
                                         "proposed": 0}  # fmt: skip


def _write_raw_predictions(path, R, t=(0.0, 0.0, 10000.0), n_images=2):
    """A predictions file written as JSON text (NaN allowed): image 1 holds R, t."""
    images = []
    for sid in range(n_images):
        rot = list(np.eye(3).ravel()) if sid != 1 else list(np.asarray(R, float).ravel())
        tt = [0.0, 0.0, 10000.0] if sid != 1 else list(t)
        obj = {"category": "car", "score": 1.0, "cam_R_m2c": rot, "cam_t_m2c": tt,
               "viewpoint": None}  # fmt: skip
        images.append({"split": "test", "scene_id": sid, "im_id": 0,
                       "path": f"test/{sid:06d}/rgb/000000.png", "time_s": 0.1,
                       "objects": [obj]})  # fmt: skip
    data = {"schema_version": 1, "checkpoint": "ckpt", "categories": ["car"], "images": images}
    path.write_text(json.dumps(data))  # json writes NaN / Infinity literals, as Python reads
    return path


@pytest.mark.parametrize(
    ("R", "t", "words"),
    [
        (np.full((3, 3), np.nan), (0.0, 0.0, 1e4), r"non-finite rotation entries \(9 of 9\)"),
        (2 * np.eye(3), (0.0, 0.0, 1e4), r"max \|R\^T R - I\| = 3 > 0\.001"),
        (np.diag([1.0, -1.0, 1.0]), (0.0, 0.0, 1e4), r"det R = -1"),
        (np.eye(3), (0.0, float("nan"), 1e4), r"non-finite translation entries \(1 of 3\)"),
    ],
    ids=["nan-rotation", "scaled-rotation", "reflection", "nan-translation"],
)
def test_eval_rejects_a_pose_that_is_not_one(tmp_path, capsys, R, t, words):
    """Exit 2, one line naming the file, the image (index, path, scene, im_id), the object and
    the defect; no traceback and no output written."""
    import re

    _dataset(tmp_path / "ds")
    pred = _write_raw_predictions(tmp_path / "pred.json", R, t)
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(tmp_path / "ds"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert f"{pred}.images[1].objects[0]" in err and "test/000001/rgb/000000.png" in err
    assert "scene_id 1, im_id 0" in err and re.search(words, err), err
    assert not out.exists() and not out.with_suffix(".md").exists()
    with pytest.raises(records.RecordError, match=words):
        evaluate(pred, tmp_path / "ds")


def test_eval_accepts_rotations_rounded_within_the_tolerance(tmp_path):
    poses = _dataset(tmp_path / "ds")
    R = np.round(poses[1][:3, :3], 5)  # |R^T R - I| ~1e-5
    pred = _write_raw_predictions(tmp_path / "pred.json", R, poses[1][:3, 3] * 1000.0)
    res = evaluate(pred, tmp_path / "ds")
    assert res["overall"]["n"] == 2 and res["overall"]["acc_pi18"] == 1.0  # scenes 0 and 1
