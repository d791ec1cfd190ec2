"""`c2f demo --tiny` runs the whole pipeline end to end and writes a report whose numbers are
this run's (Blender, training, inference, evaluation: marked bpy, run in CI), with two
categories (one run: the single-category demo's commands and plan are checked without
rendering, against the values they always had); bad options exit 2 and a failed stage exits
1 (fast, no bpy)."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import pytest
import yaml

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
    # Two categories, so that the one run covers what several add (the presets with
    # target_size_ratio, the scaled plan, a model of both, the per-category table); the
    # single-category path differs only in its commands, checked below without rendering.
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "c2f", "demo", "--out", str(out), "--tiny",
           "--categories", "car,bottle"]  # fmt: skip
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    plan = demo.plan_for(30.0, tiny=True, n_categories=2)
    head = f"[demo] 2 categories (car, bottle): one model; {plan['train_scenes']} training scenes"
    assert res.stdout.startswith(head), res.stdout[:300]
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
    assert len(images) == 4 * plan["test_scenes"] == 4 * 4 and all(targets.values()), targets
    answered = {(im["split"], im["scene_id"], im["im_id"]) for im in predictions["images"]}
    assert answered == images
    assert set(metrics["per_level"]) == {str(lv) for lv in demo.LEVELS}
    for lv, n in targets.items():
        m = metrics["per_level"][str(lv)]
        assert m["n"] == n, (lv, m)
        assert 0.0 <= m["acc_pi18"] <= m["acc_pi6"] <= 1.0, (lv, m)  # pi/18 is stricter
        assert 0.0 <= m["median_rot_err_deg"] <= 180.0, (lv, m)
    assert metrics["overall"]["n"] == sum(targets.values())

    # One model of both categories: the checkpoint holds both meshes with their cuboids.
    import torch

    ckpt = torch.load(out / "run" / "checkpoints" / "last.pt", weights_only=True)
    assert set(ckpt["categories"]) == {"car", "bottle"}
    for c in ("car", "bottle"):
        assert ckpt["memory"][f"meshes.{c}.vertex_features"].shape[0] > 0
    assert set(predictions["categories"]) == {"car", "bottle"}
    # The scenes were rendered from the presets with target_size_ratio.
    for name in ("demo_train.yaml", "demo_test.yaml"):
        preset = yaml.safe_load((out / "presets" / name).read_text())
        assert preset["target_size_ratio"] == demo.TARGET_SIZE_RATIO
    # The per-category table: a row per category, each level's cell the per_category of that
    # level's own evaluation, whose targets add up to the level's.
    section = report.split("## Per category: acc @ pi/6 (n targets) per occlusion level")[1]
    cat_rows = {r.split("|")[1].strip(): [c.strip() for c in r.strip("|").split("|")[1:]]
                for r in section.split("\n\n")[1].splitlines()[2:]}  # fmt: skip
    assert set(cat_rows) == {"car", "bottle"}, section[:600]
    # Each level's per_category is what an evaluation of that level's split alone gives
    # (each test split holds one level; infer.evaluate in-process, as `c2f eval --split`), but
    # for the mAP, which per level follows the per-level rule (infer/evaluate.py's docstring).
    from infer.evaluate import evaluate

    def but_map(per_category: dict) -> dict:
        return {c: {k: v for k, v in s.items() if not k.startswith("map")}
                for c, s in per_category.items()}  # fmt: skip

    for lv in demo.LEVELS:
        m_lv = metrics["per_level"][str(lv)]["per_category"]
        assert sum(s["n"] for s in m_lv.values()) == targets[lv]
        alone = evaluate(out / "predictions.json", out / "data_test", split=f"test_L{lv}")
        assert but_map(m_lv) == but_map(alone["per_category"]), lv
        for c, cells in cat_rows.items():
            s = m_lv.get(c)
            want = "-" if not s else f"{s['acc_pi6']:.3f} ({s['n']})"
            assert cells[lv] == want, (c, lv, cells)
    for c, cells in cat_rows.items():
        s = metrics["per_category"][c]
        assert cells[-1] == f"{s['acc_pi6']:.3f} ({s['n']})"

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
    # share of its training images, for the plan's steps
    run_cfg = yaml.safe_load((out / "run" / "config.yaml").read_text())
    assert [s["path"] for s in run_cfg["data"]["val_sources"]] == [str(out / "data_val")]
    assert ckpt["step"] == plan["steps"] == 8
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


#: The plans of one category as they were before several categories had a meaning (an earlier
#: run's DIR/stages.json holds these and must compare equal to be reused).
ONE_CATEGORY_30 = {"train_scenes": 160, "test_scenes": 12, "val_scenes": 8, "steps": 1500,
                   "resolution": "320x240", "samples": 8, "image_size": None,
                   "infer_config": "configs/infer/fast.yaml", "viz": 2}  # fmt: skip
ONE_CATEGORY_TINY = {"train_scenes": 6, "test_scenes": 2, "val_scenes": 1, "steps": 4,
                     "resolution": "160x120", "samples": 2, "image_size": [96, 128],
                     "infer_config": "configs/infer/fast.yaml", "viz": 1}  # fmt: skip


def test_the_plan_of_one_category_is_unchanged_and_of_n_scales_data_and_steps_by_n():
    assert demo.plan_for(30.0, tiny=False) == ONE_CATEGORY_30
    assert demo.plan_for(30.0, tiny=False, n_categories=1) == ONE_CATEGORY_30
    assert demo.plan_for(30.0, tiny=True) == ONE_CATEGORY_TINY
    assert demo.plan_for(15.0, tiny=False)["train_scenes"] == 80
    twelve = demo.plan_for(30.0, tiny=False, n_categories=12)
    assert twelve == {**ONE_CATEGORY_30, "train_scenes": 1920, "test_scenes": 144,
                      "val_scenes": 96, "steps": 18000, "target_size_ratio": 4.0}  # fmt: skip
    # --minutes scales one category's plan; N multiplies it (15 min: 80 scenes, 750 steps;
    # the test and val counts keep their floor of 12 and 8)
    assert demo.plan_for(15.0, tiny=False, n_categories=3) == {
        **ONE_CATEGORY_30, "train_scenes": 240, "test_scenes": 36, "val_scenes": 24,
        "steps": 2250, "target_size_ratio": 4.0}  # fmt: skip
    assert demo.plan_for(30.0, tiny=True, n_categories=2) == {
        **ONE_CATEGORY_TINY, "train_scenes": 12, "test_scenes": 4, "val_scenes": 2,
        "steps": 8, "target_size_ratio": 4.0}  # fmt: skip


def test_the_expected_cost_scales_the_car_demos_measured_stages():
    one = demo.expected_minutes(demo.plan_for(30.0, tiny=False), 1)
    # the car demo's own stages (session 11: 23.3 min with overlays and report)
    assert one["total"] == pytest.approx((145 + 63 + 40 + 873 + 90 + 141 + 1) / 60)
    twelve = demo.expected_minutes(demo.plan_for(30.0, tiny=False, n_categories=12), 12)
    step = 1 + 0.25 * 0.27 * 11  # the loss's share of a step, its growth per category
    image = 1 + 11 * 0.173 / (141 / 48)  # a coarse stage per further category
    assert twelve["synth-train"] == pytest.approx(145 * 12 / 60)  # 29.0 min
    assert twelve["train"] == pytest.approx(873 * 12 * step / 60)  # 304.2 min
    assert twelve["infer"] == pytest.approx(141 * 12 * image / 60)  # 46.5 min
    assert twelve["calibrate"] == pytest.approx(90 * 12 * image / 60)
    assert twelve["total"] == pytest.approx(430.17, abs=0.01)  # about 7.2 h


def _recorded_commands(tmp_path, monkeypatch, argv) -> tuple[list[list[str]], dict]:
    """Every command `c2f demo ARGV` runs (none is run: each 'succeeds') and its stage plans."""
    ran: list[list[str]] = []

    def fake_run(cmd, cwd=None):
        ran.append(cmd[3:] if cmd[:3] == demo._c2f() else cmd)
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(demo.subprocess, "run", fake_run)
    monkeypatch.setattr(demo, "write_report", lambda *a, **k: None)
    out = tmp_path / "d"
    assert demo.main(["--out", str(out), *argv]) == 0
    stages = json.loads((out / "stages.json").read_text())
    return [[a.replace(str(out), "D") for a in c] for c in ran], stages


def test_one_category_runs_the_commands_it_always_ran(tmp_path, monkeypatch):
    cmds, stages = _recorded_commands(tmp_path, monkeypatch, ["--tiny"])
    common = ["--categories", "car", "--resolution", "160x120", "--samples", "2", "--workers",
              "2", "--quiet"]  # fmt: skip
    ck, fast = "D/run/checkpoints/last.pt", "configs/infer/fast.yaml"
    want = [
        ["synth", "--config", "configs/synth/demo_train.yaml", "--out", "D/data_train",
         "--scenes", "6", "--seed", "1", *common],
        ["synth", "--config", "configs/synth/demo_test.yaml", "--out", "D/data_test",
         "--scenes", "2", "--seed", "100", "--split", "test_L{level}", "--occlusion-level",
         "0,1,2,3", *common],
        ["synth", "--config", "configs/synth/demo_test.yaml", "--out", "D/data_val",
         "--scenes", "1", "--seed", "7", "--split", "val_L{level}", "--occlusion-level",
         "0,1,2,3", *common],
        ["train", "--config", "configs/train/cpu_diverse.yaml", "--data", "D/data_train",
         "--val", "D/data_val", "--out", "D/run", "--max-steps", "4", "--no-progress",
         "--data.image_size", "[96, 128]"],
        ["calibrate", "--checkpoint", ck, "--data", "D/data_val", "--config", fast, "--quiet"],
        ["infer", "--checkpoint", ck, "--input", "D/data_test", "--out", "D/predictions.json",
         "--config", fast, "--viz", "D/overlays", "--quiet"],
        ["eval", "--pred", "D/predictions.json", "--gt", "D/data_test", "--out",
         "D/metrics.json"],
    ] + [["infer", "--checkpoint", ck, "--input", "D/data_test", "--split", f"test_L{lv}",
          "--out", f"D/overlays/L{lv}.json", "--viz", "D/overlays", "--max-images", "1",
          "--config", fast, "--quiet"] for lv in demo.LEVELS]  # fmt: skip
    assert cmds == want
    for rec in stages.values():
        assert rec["plan"] == {**ONE_CATEGORY_TINY, "categories": "car"}  # no key more
    assert not (tmp_path / "d" / "presets").exists()


def test_several_categories_render_from_ratio_presets_and_evaluate_each_level(
    tmp_path, monkeypatch, capsys
):
    cmds, stages = _recorded_commands(tmp_path, monkeypatch, ["--categories", "car, bus"])
    printed = capsys.readouterr().out
    assert "[demo] 2 categories (car, bus): one model; 320 training scenes, 24 test and 16 val" \
        in printed  # fmt: skip
    cost = demo.expected_minutes(stages["train"]["plan"], 2)
    assert f"[demo] expected cost: about {cost['total']:.0f} min" in printed
    synth = [c for c in cmds if c[0] == "synth"]
    assert [c[2] for c in synth] == ["D/presets/demo_train.yaml", "D/presets/demo_test.yaml",
                                     "D/presets/demo_test.yaml"]  # fmt: skip
    assert all(c[c.index("--categories") + 1] == "car,bus" for c in synth)
    assert [c[c.index("--scenes") + 1] for c in synth] == ["320", "24", "16"]
    train = next(c for c in cmds if c[0] == "train")
    assert train[train.index("--max-steps") + 1] == "3000"
    # one evaluation: its per_level entries carry each category's figures (no --split runs)
    evals = [c for c in cmds if c[0] == "eval"]
    assert evals == [["eval", "--pred", "D/predictions.json", "--gt", "D/data_test", "--out",
                      "D/metrics.json"]]  # fmt: skip
    # each preset is the demo's with the ratio appended: the same config otherwise
    for name in ("demo_train.yaml", "demo_test.yaml"):
        got = yaml.safe_load((tmp_path / "d" / "presets" / name).read_text())
        base = yaml.safe_load((ROOT / "configs" / "synth" / name).read_text())
        assert got == {**base, "target_size_ratio": 4.0}
    assert stages["train"]["plan"]["categories"] == "car,bus"


@pytest.mark.parametrize(
    ("categories", "message"),
    [("car,car", "--categories: expected distinct names, got 'car,car'"),
     ("car,unicorn", "--categories: unknown ['unicorn'] (built-in shapes: aeroplane, ")],
)  # fmt: skip
def test_repeated_or_unknown_categories_exit_2(categories, message, tmp_path, capsys):
    out = tmp_path / "demo"
    assert demo.main(["--out", str(out), "--categories", categories]) == 2
    assert capsys.readouterr().err.startswith(f"c2f demo: error: {message}")
    assert not out.exists()


def test_the_per_category_table_gives_each_levels_figure_and_dashes_where_none():
    def m(**cats):
        return {"per_category": {c: {"acc_pi6": a, "n": n} for c, (a, n) in cats.items()}}

    levels = {"0": m(car=(0.5, 2), bottle=(1.0, 1)), "1": m(car=(0.25, 4)), "2": m()}  # no L3
    metrics = {**m(car=(0.375, 8), bottle=(1.0, 1)), "per_level": levels}
    lines = demo.per_category_table(metrics, ["car", "bottle"])
    assert lines == [
        "| category | L0 | L1 | L2 | L3 | all |",
        "| --- | --- | --- | --- | --- | --- |",
        "| car | 0.500 (2) | 0.250 (4) | - | - | 0.375 (8) |",
        "| bottle | 1.000 (1) | - | - | - | 1.000 (1) |",
    ]
