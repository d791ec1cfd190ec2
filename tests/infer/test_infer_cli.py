"""`c2f infer` on bad input (exit 2, before the model loads, nothing written) and on a failed
run (exit 1), `c2f eval`'s exit codes, and the predictor's canvas: a 2-step checkpoint of the
tiny preset (the pose quality does not matter here, only what the commands do with what they
are given)."""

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
from infer.config import ConfigError, InferConfig
from infer.evaluate import main as eval_main
from infer.predictor import Predictor
from posecore import records
from testing.toydata import write_toy_dataset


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
    with pytest.raises(ConfigError, match="image_scale: expected a number > 0.*got 0.0"):
        InferConfig(image_scale=0.0, cache_dir=None)


def _bad_argument(setup, tmp_path, capsys, *args, checkpoint=None):
    """Run c2f infer with an existing --out file; (exit code, stderr), the file untouched."""
    ckpt, data, conf = setup
    out = tmp_path / "pred.json"
    out.write_text("earlier predictions")
    argv = ["--checkpoint", str(checkpoint or ckpt), "--input", str(data), "--out", str(out),
            "--config", str(conf), "--quiet", *args]  # fmt: skip
    rc = main(argv)
    assert out.read_text() == "earlier predictions"
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return rc, err


def test_bad_input_exits_2_before_the_model_loads(setup, tmp_path, capsys):
    """Every argument is checked first: with a missing checkpoint as well, the message is
    about the bad argument, and the existing --out file is left as it was."""
    missing = tmp_path / "nope.pt"
    bad_conf = tmp_path / "nested.yaml"
    bad_conf.write_text("estimate:\n  coarse:\n    max_peaks: 3\n")
    images = tmp_path / "imgs"
    images.mkdir()
    cv2.imwrite(str(images / "a.png"), np.zeros((64, 64, 3), np.uint8))
    (tmp_path / "dir.json").mkdir()
    cases = [
        (("--config", str(bad_conf)), ["nested.yaml", "estimate", "'coarse'"]),
        (("--input", str(images), "--K", "300,300,32"), ["--K", "fx,fy,cx,cy", "300,300,32"]),
        (("--input", str(images), "--K", "0,300,32,32"), ["--K", "fx, fy > 0"]),
        (("--K", "300,300,32,32"), ["--K", "dataset"]),
        (("--trace", str(tmp_path / "dir.json")), ["--trace", "dir.json", "directory"]),
        (("--max-images", "0"), ["--max-images", "0"]),
        (("--device", "gpu7"), ["--device", "gpu7"]),
        (("--boxes", str(tmp_path / "boxes.json")), ["--boxes", "--init boxes"]),
        (("--split", "nope"), ["nope", "split folder not found"]),
        (("--input", str(tmp_path / "absent")), ["--input", "absent"]),
    ]
    for args, words in cases:
        rc, err = _bad_argument(setup, tmp_path, capsys, *args, checkpoint=missing)
        assert rc == 2, (args, err)
        assert all(w in err for w in words), (args, err)
        assert "nope.pt" not in err, (args, err)
    # --out itself a directory
    rc = main(["--checkpoint", str(missing), "--input", str(images), "--out",
               str(tmp_path / "dir.json"), "--quiet"])  # fmt: skip
    assert rc == 2 and "--out" in capsys.readouterr().err
    # then the checkpoint, still before --out is touched
    rc, err = _bad_argument(setup, tmp_path, capsys, checkpoint=missing)
    assert rc == 2 and "nope.pt" in err


def test_a_run_where_every_image_fails_exits_1_and_writes_nothing(setup, tmp_path, capsys):
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "a.png").write_bytes(b"\x89PNG\r\n\x1a\n not really a png")
    (folder / "b.jpg").write_bytes(b"neither")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc, out = _run(setup, tmp_path, "--input", str(folder))
    assert rc == 1
    err = capsys.readouterr().err
    assert "none of the 2 images" in err and "nothing written" in err
    assert not out.exists()


def test_eval_exit_codes(setup, tmp_path, capsys):
    """c2f eval: 0 with a table; 2 for a bad predictions file, --out or threshold (nothing
    written); 1 when the predictions hold no labelled image of the dataset."""
    _, data, _ = setup
    rc, pred = _run(setup, tmp_path, "--input", str(data), "--max-images", "1")
    assert rc == 0
    capsys.readouterr()
    out = tmp_path / "m.json"
    assert eval_main(["--pred", str(pred), "--gt", str(data), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["overall"]["n"] >= 1
    out.write_text("earlier metrics")
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 99, "images": []}')
    for args, words in [
        (["--pred", str(bad)], ["bad.json", "schema_version"]),
        (["--pred", str(tmp_path / "none.json")], ["none.json", "not found"]),
        (["--pred", str(pred), "--rot-threshold", "30"], ["--rot-threshold", "30"]),
        (["--pred", str(pred), "--gt", str(tmp_path / "nods")], ["nods", "dataset.json"]),
        (["--pred", str(pred), "--split", "nope"], ["nope", "split folder not found"]),
    ]:
        argv = ["--gt", str(data), "--out", str(out), *args]
        assert eval_main(argv) == 2, args
        err = capsys.readouterr().err
        assert all(w in err for w in words) and len(err.strip().splitlines()) == 1, (args, err)
        assert out.read_text() == "earlier metrics"
    # --out whose .md beside is a directory: refused before anything is written
    out.with_suffix(".md").unlink()
    out.with_suffix(".md").mkdir()
    assert eval_main(["--pred", str(pred), "--gt", str(data), "--out", str(out)]) == 2
    assert "m.md" in capsys.readouterr().err and out.read_text() == "earlier metrics"
    # predictions of images the dataset does not have: nothing to score, a failed run
    images, ckpt, cats = preds.read(pred)
    other = [preds.ImagePrediction(images[0].split, 999, 0, "", 0.0, [])]
    preds.write(tmp_path / "other.json", other, ckpt, cats)
    assert eval_main(["--pred", str(tmp_path / "other.json"), "--gt", str(data)]) == 1
    assert "nothing to score" in capsys.readouterr().err


def test_trace_records_every_hypothesis_and_eval_reads_it(setup, tmp_path, capsys):
    """c2f infer --trace on the toy dataset: every hypothesis is proposed once, refined, and
    either dropped (with a reason) or final; final events are the predictions; c2f eval
    --trace counts every target once, in exactly one 'lost' stage."""
    from infer import trace as trace_module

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
                      str(tmp_path / "bad.json")]) == 2  # fmt: skip
    assert "bad.json" in capsys.readouterr().err
