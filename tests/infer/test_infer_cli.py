"""`c2f infer` on bad input and the predictor's canvas: a 2-step checkpoint of the tiny preset
(the pose quality does not matter here, only what the command does with what it is given)."""

from __future__ import annotations

import json
import os
import warnings

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import cv2
import numpy as np
import pytest

from infer import predictions as preds
from infer.cli import main
from infer.predictor import InferConfig, Predictor
from posecore import records
from testing.toydata import write_toy_dataset
from train.config import DataSource, load_config
from train.loop import train

from ..train.conftest import TINY

FAST = {"grid": {"azimuths": 4, "elevations": 1, "thetas": 1, "locations": [3, 3],
                 "distances": 2}, "refine": {"steps": 3, "milestones": [1]},
        "estimate": {"second_round_steps": 1, "proposal_rounds": 1}}  # fmt: skip


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """(checkpoint path, toy dataset, a fast infer config file)."""
    root = tmp_path_factory.mktemp("infer_cli")
    data = write_toy_dataset(root / "toy", n_images=4, seed=5)
    cfg = load_config(TINY)
    cfg.data.sources = [DataSource(str(data), 1.0, "toy")]
    train(cfg, root / "run", progress=False)
    conf = root / "fast.yaml"
    conf.write_text(json.dumps({**FAST, "cache_dir": str(root / "cache")}))
    return root / "run" / "checkpoints" / "last.pt", data, conf


def _run(setup, tmp_path, *args):
    ckpt, _, conf = setup
    out = tmp_path / "pred.json"
    rc = main(["--checkpoint", str(ckpt), "--out", str(out), "--config", str(conf), "--quiet",
               *args])  # fmt: skip
    return rc, out


def test_missing_checkpoint_is_a_clear_error(setup, tmp_path, capsys):
    _, data, conf = setup
    rc = main(["--checkpoint", str(tmp_path / "nope.pt"), "--input", str(data),
               "--out", str(tmp_path / "p.json"), "--config", str(conf)])  # fmt: skip
    assert rc == 2
    assert "nope.pt" in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


def test_folder_without_images_is_a_clear_error(setup, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "notes.txt").write_text("no images here")
    rc, out = _run(setup, tmp_path, "--input", str(tmp_path / "empty"))
    assert rc == 2
    err = capsys.readouterr().err
    assert "no images" in err and "empty" in err
    assert not out.exists()


def test_bad_images_warn_and_the_others_go_on(setup, tmp_path):
    _, data, _ = setup
    rgb = records.read_rgb(records.find_rgb(records.list_scenes(data, "train")[0], 0))
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "a_colour.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(folder / "b_grey.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    cv2.imwrite(str(folder / "c_16bit.png"), rgb[:, :, ::-1].astype(np.uint16) * 257)
    (folder / "d_broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc, out = _run(setup, tmp_path, "--input", str(folder))
    assert rc == 0
    messages = [str(w.message) for w in caught]
    assert any("d_broken.png" in m and "decode" in m for m in messages), messages
    images, _, _ = preds.read(out)
    assert sorted(os.path.basename(im.path) for im in images) == [
        "a_colour.png", "b_grey.png", "c_16bit.png"]  # fmt: skip


def test_dataset_of_another_category_is_a_clear_error(setup, tmp_path, capsys):
    _, data, _ = setup
    other = tmp_path / "chairs"
    write_toy_dataset(other, n_images=2, seed=9)
    info = json.loads((other / "dataset.json").read_text())
    for key in ("categories",):
        info[key] = {"chair" if k == "car" else k: v for k, v in info[key].items()}
    for m in info.get("models", {}).values():
        if m.get("category") == "car":
            m["category"] = "chair"
    (other / "dataset.json").write_text(json.dumps(info))
    rc, out = _run(setup, tmp_path, "--input", str(other))
    assert rc == 2
    err = capsys.readouterr().err
    assert "car" in err and "chair" in err
    assert not out.exists()


def test_image_scale_canvas_and_intrinsics(setup):
    """With image_scale the canvas follows the image (rounded up to multiples of 32) and the
    feature-map K maps a 3D point to the feature pixel of its image pixel."""
    ckpt, _, _ = setup
    p = Predictor(ckpt, config=InferConfig(image_scale=1.0, cache_dir=None))
    assert p.canvas_for(240, 320) == (256, 320)
    assert p.canvas_for(100, 130) == (128, 160)
    K = np.array([[300.0, 0, 60.0], [0, 300.0, 47.0], [0, 0, 1]])
    rgb = np.zeros((100, 130, 3), np.uint8)
    prep = p.prepare(rgb, K)
    assert prep.feature_map.shape[1:] == (128 // 8, 160 // 8)
    X = np.array([0.3, -0.2, 4.0])
    u_img = (K @ X)[:2] / X[2]
    u_canvas = prep.scale * (u_img + 0.5) - 0.5 + np.array(prep.offset)
    u_feat = (prep.K_feat @ X)[:2] / X[2]
    np.testing.assert_allclose(u_feat, (u_canvas + 0.5) / 8 - 0.5, atol=1e-9)
    with pytest.raises(ValueError, match="image_scale"):
        InferConfig(image_scale=0.0, cache_dir=None)


def test_unknown_confidence_rule_is_a_clear_error(tmp_path):
    from infer.cli import load_infer_config

    conf = tmp_path / "bad.yaml"
    conf.write_text("estimate:\n  confidence: loudest\n")
    with pytest.raises(ValueError, match="confidence.*loudest"):
        load_infer_config(str(conf))
    conf.write_text("estimate:\n  duplicates_by: size\n")
    with pytest.raises(ValueError, match="duplicates_by.*'size'"):
        load_infer_config(str(conf))


def test_trace_records_every_hypothesis_and_eval_reads_it(setup, tmp_path, capsys):
    """c2f infer --trace on the toy dataset: every hypothesis is proposed once, refined, and
    either dropped (with a reason) or final; final events are the predictions; c2f eval
    --trace counts every target once, in exactly one 'lost' stage."""
    from infer import trace as trace_module
    from infer.evaluate import main as eval_main

    _, data, _ = setup
    tpath = tmp_path / "trace.json"
    rc, out = _run(setup, tmp_path, "--input", str(data), "--trace", str(tpath))
    assert rc == 0
    traces = trace_module.read_trace(tpath)
    images, _, _ = preds.read(out)
    assert set(traces) == {(im.split, im.scene_id, im.im_id) for im in images}
    for im in images:
        events = traces[(im.split, im.scene_id, im.im_id)]
        proposed = [e["id"] for e in events if e["event"] == "proposed"]
        assert len(proposed) == len(set(proposed)) > 0
        assert {e["id"] for e in events if e["event"] == "refined"} == set(proposed)
        ends = [e["id"] for e in events if e["event"] in ("final", "dropped")]
        assert sorted(ends) == sorted(proposed)  # each ends exactly once
        finals = sorted(
            (e for e in events if e["event"] == "final"), key=lambda e: -e["confidence"]
        )
        assert len(finals) == len(im.objects)
        for e, o in zip(finals, sorted(im.objects, key=lambda o: -o.score), strict=True):
            np.testing.assert_allclose(np.asarray(e["pose"]), o.cam_from_obj, atol=1e-5)
    metrics_path = tmp_path / "m.json"
    assert eval_main(["--pred", str(out), "--gt", str(data), "--out", str(metrics_path),
                      "--trace", str(tpath)]) == 0  # fmt: skip
    assert "lost: duplicate" in capsys.readouterr().out
    res = json.loads(metrics_path.read_text())
    assert sum(res["trace"]["overall"]["lost"].values()) == res["overall"]["n"]
    (tmp_path / "bad.json").write_text('{"schema": "other"}')
    assert eval_main(["--pred", str(out), "--gt", str(data), "--trace",
                      str(tmp_path / "bad.json")]) == 1  # fmt: skip
    assert "bad.json" in capsys.readouterr().err
