"""`c2f demo --tiny` runs the whole pipeline end to end and writes a report whose numbers are
this run's (Blender, training, inference, evaluation: marked bpy, run in CI); bad options
exit 2 and a failed stage exits 1 (fast, no bpy)."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from c2f import demo
from posecore import records

ROOT = Path(__file__).resolve().parents[1]


def _targets_per_level(test_data: Path) -> tuple[set, dict[int, int]]:
    """Every test image (split, scene_id, im_id) and the labelled targets of each level."""
    images, targets = set(), {lv: 0 for lv in demo.LEVELS}
    for lv in demo.LEVELS:
        for scene in records.list_scenes(test_data, f"test_L{lv}"):
            for frame in records.read_scene_labels(scene):
                images.add((f"test_L{lv}", int(scene.name), frame.im_id))
                for obj in frame.objects:
                    c = obj.c2f
                    if c is not None and c.role == "target" and obj.cam_from_obj is not None:
                        assert c.level == lv  # each test split holds one occlusion level
                        targets[lv] += 1
    return images, targets


@pytest.mark.slow(seconds=120)  # the schedule's cost (tests/conftest.py)
@pytest.mark.bpy
def test_tiny_demo_end_to_end(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "c2f", "demo", "--out", str(out), "--tiny"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    report = (out / "report.md").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    predictions = json.loads((out / "predictions.json").read_text())

    # No accuracy floor: measured on 2 CPU cores (2026-12), the tiny run's 4 training steps
    # give a model under which inference keeps no object at all in any of the 8 test images
    # ("8 images, 0 objects"), so acc_pi6 = acc_pi18 = 0.0 and the median rotation error is
    # 180 deg at every level: any floor above chance would fail. What holds on every run:
    # inference answered for every test image, and evaluation scored every labelled target
    # of every level (a missed object counts as an error, not as absent).
    images, targets = _targets_per_level(out / "data_test")
    assert len(images) == 4 * 2 and all(n > 0 for n in targets.values()), targets
    answered = {(im["split"], im["scene_id"], im["im_id"]) for im in predictions["images"]}
    assert answered == images
    assert set(metrics["per_level"]) == {str(lv) for lv in demo.LEVELS}
    for lv, n in targets.items():
        m = metrics["per_level"][str(lv)]
        assert m["n"] == n, (lv, m)
        assert 0.0 <= m["acc_pi18"] <= m["acc_pi6"] <= 1.0, (lv, m)  # pi/18 is stricter
        assert 0.0 <= m["median_rot_err_deg"] <= 180.0, (lv, m)
    assert metrics["overall"]["n"] == sum(targets.values())

    # The report's table is this run's metrics.json, row by row.
    rows = {r.split("|")[1].strip(): r for r in report.splitlines() if r.startswith("| L")}
    assert set(rows) == {f"L{lv}" for lv in demo.LEVELS}
    for lv in demo.LEVELS:
        cells = [c.strip() for c in rows[f"L{lv}"].strip("|").split("|")[1:]]
        assert all(c == "-" or re.fullmatch(r"-?\d+(\.\d+)?", c) for c in cells), rows[f"L{lv}"]
        m = metrics["per_level"][str(lv)]
        assert int(cells[0]) == m["n"]
        assert math.isclose(float(cells[1]), m["acc_pi6"], abs_tol=5e-4)
    # One overlay per level, of the first image of its split, each shown in the report.
    first = {f"test_L{lv}": min((s, i) for sp, s, i in images if sp == f"test_L{lv}")
             for lv in demo.LEVELS}  # fmt: skip
    want = {f"{sp}_{s}_{i}.png" for sp, (s, i) in first.items()}
    assert {p.name for p in (out / "overlays").iterdir()} == want
    assert {ln for ln in report.splitlines() if ln.startswith("![test_L")} == {
        f"![{name[:-4]}](overlays/{name})" for name in want
    }
    for name in want:
        assert cv2.imread(str(out / "overlays" / name)) is not None, name
    stages = json.loads((out / "stages.json").read_text())
    assert set(stages) >= {"synth-train", "synth-test", "synth-val", "train", "infer", "eval"}
    # the run validated on the demo's validation scenes (the same for every seed), not on a
    # share of its training images
    import yaml

    run_cfg = yaml.safe_load((out / "run" / "config.yaml").read_text())
    assert [s["path"] for s in run_cfg["data"]["val_sources"]] == [str(out / "data_val")]
    # a re-run reuses every stage
    res2 = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res2.returncode == 0 and res2.stdout.count("reused") >= 5


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--minutes", "0"], "--minutes: expected a number > 0, got 0.0"),
        (["--minutes", "nan"], "--minutes: expected a number > 0, got nan"),
        (["--workers", "0"], "--workers: expected an integer >= 1, got 0"),
        (["--categories", "car,"], "--categories: expected comma-separated names"),
    ],
)
def test_bad_options_exit_2_with_one_line(argv, message, tmp_path, capsys):
    out = tmp_path / "demo"
    assert demo.main(["--out", str(out), *argv]) == 2
    cap = capsys.readouterr()
    assert cap.err.startswith(f"c2f demo: error: {message}") and cap.err.count("\n") == 1
    assert not out.exists()


def test_bad_out_and_stage_record_exit_2(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    assert demo.main(["--out", str(tmp_path / "file"), "--tiny"]) == 2
    assert "--out: expected a folder, got the file" in capsys.readouterr().err
    out = tmp_path / "demo"
    out.mkdir()
    (out / "stages.json").write_text("{not json")
    assert demo.main(["--out", str(out), "--tiny"]) == 2
    err = capsys.readouterr().err
    assert f"{out / 'stages.json'}: not a readable stage record" in err
    (out / "stages.json").write_text('{"train": 3}')
    assert demo.main(["--out", str(out), "--tiny"]) == 2
    assert "expected {stage: {seconds, plan}}" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["stages.json"]  # nothing else written
    assert demo.main(["--minutes", "x"]) == 2  # argparse's usage error
    assert "argument --minutes: invalid float value: 'x'" in capsys.readouterr().err


def test_a_failed_stage_exits_1_naming_it(tmp_path, monkeypatch, capsys):
    def failing(*args):
        return [sys.executable, "-c", "import sys; sys.exit(3)", *args]

    monkeypatch.setattr(demo, "_c2f", failing)
    out = tmp_path / "demo"
    assert demo.main(["--out", str(out), "--tiny"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("c2f demo: failed: stage synth-train: ")
    assert not (out / "stages.json").exists()  # the failed stage is not recorded as done


def test_the_demo_trains_its_presets_steps_at_30_minutes_scaled_with_the_budget(tmp_path):
    import yaml

    preset = yaml.safe_load((ROOT / demo.TRAIN_CONFIG).read_text())
    steps = preset["optim"]["max_steps"]
    assert steps == 1500  # the value written in the preset, read without train.config
    assert demo.preset_steps() == steps
    assert demo.plan_for(30.0, tiny=False)["steps"] == steps
    assert demo.plan_for(15.0, tiny=False)["steps"] == steps // 2
    assert demo.plan_for(1.0, tiny=False)["steps"] == int(steps * 0.2)  # the 0.2 floor
    assert demo.plan_for(30.0, tiny=True)["steps"] == 4


@pytest.mark.parametrize(
    "optim, expected",
    [("{max_steps: 0}", "expected >= 1, got 0"), ("{max_steps: -3}", "expected >= 1, got -3"),
     ("{max_steps: many}", "expected an integer, got 'many'"),
     ("{max_steps: 1.5}", "expected an integer, got 1.5")],
)  # fmt: skip
def test_a_preset_without_positive_integer_steps_is_named(optim, expected, tmp_path):
    bad = tmp_path / "preset.yaml"
    bad.write_text(f"optim: {optim}\n")
    with pytest.raises(demo.DemoInputError, match=r"preset\.yaml: .*optim\.max_steps: ") as err:
        demo.preset_steps(bad)
    assert expected in str(err.value)


def test_a_preset_without_max_steps_gets_the_default_c2f_train_would_use(tmp_path):
    from train.config import TrainConfig

    preset = tmp_path / "preset.yaml"
    preset.write_text("optim: {}\n")
    assert demo.preset_steps(preset) == TrainConfig().optim.max_steps


def test_keep_first_overlays_keeps_the_first_images_of_each_split(tmp_path):
    names = ["test_L0_0_0", "test_L0_0_1", "test_L0_1_0", "test_L0_10_0", "test_L1_2_0",
             "test_L1_10_3", "val_L2_3_1"]  # fmt: skip
    for name in names:
        (tmp_path / f"{name}.png").write_bytes(b"png")
    (tmp_path / "photo.png").write_bytes(b"png")  # not an overlay of a dataset image
    demo.keep_first_overlays(tmp_path, 2)
    kept = sorted(p.stem for p in tmp_path.iterdir())
    # by (scene, image) as numbers: scene 10 comes after scene 2 (not as text)
    assert kept == ["photo", "test_L0_0_0", "test_L0_0_1", "test_L1_10_3", "test_L1_2_0",
                    "val_L2_3_1"]  # fmt: skip
    demo.keep_first_overlays(tmp_path, 1)
    assert sorted(p.stem for p in tmp_path.iterdir()) == [
        "photo",
        "test_L0_0_0",
        "test_L1_2_0",
        "val_L2_3_1",
    ]
    demo.keep_first_overlays(tmp_path / "absent", 1)  # no folder: nothing to do
