"""Every bench script runs in its smoke mode and prints exactly one JSON line with the figures
bench/run_all.py tabulates: each expected key, of its type (figures come from full runs, see
the README). Marked slow: each script takes 10 s to a minute on 2 CPU cores."""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: a JSON number: int or float, finite, not a bool
NUM = "number"
#: positive JSON number
POS = "positive number"
DATE = re.compile(r"\d{4}-\d{2}-\d{2}")


def _run(script: str, *extra: str) -> dict:
    res = subprocess.run([sys.executable, f"bench/{script}", "--smoke", *extra], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [ln for ln in res.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("{"), res.stdout[-2000:]
    out = json.loads(lines[0])
    assert isinstance(out, dict)
    return out


@pytest.fixture(scope="session")
def smoke_model(tmp_path_factory) -> str:
    """A 2-step toy model for the smokes that score a model (transfer, occlusion), which only
    read it: the run's shared tiny model (testing.shared.tiny_model, the infer tests' too),
    of the same preset and steps as the benches' own (testing.benchtools.smoke_checkpoint)."""
    from testing.shared import tiny_model

    return str(tiny_model(tmp_path_factory).checkpoint)


def _sha256(path: str) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check(out: dict, schema: dict, where: str = "") -> None:
    """Each key of `schema` is in `out` with a value of its kind: NUM, POS, int, str, DATE,
    None | str ("str?"), ("ints", n) a list of n ints, a dict (a nested schema), or
    ("map", kind) a mapping of strings to that kind."""
    for key, kind in schema.items():
        name = f"{where}{key}"
        assert key in out, f"{name}: missing in {sorted(out)}"
        v = out[key]
        if kind == NUM:
            assert _is_number(v), (name, v)
        elif kind == POS:
            assert _is_number(v) and v > 0, (name, v)
        elif kind is int:
            assert isinstance(v, int) and not isinstance(v, bool), (name, v)
        elif kind is str:
            assert isinstance(v, str) and v, (name, v)
        elif kind is DATE:
            assert isinstance(v, str) and DATE.fullmatch(v), (name, v)
        elif kind == "str?":
            assert v is None or isinstance(v, str), (name, v)
        elif kind == "num?":  # a ratio that is None when its denominator is 0
            assert v is None or _is_number(v), (name, v)
        elif isinstance(kind, dict):
            assert isinstance(v, dict), (name, v)
            _check(v, kind, f"{name}.")
        elif kind[0] == "ints":
            assert isinstance(v, list) and len(v) == kind[1], (name, v)
            assert all(isinstance(x, int) and not isinstance(x, bool) for x in v), (name, v)
        elif kind[0] == "map":
            assert isinstance(v, dict) and v, (name, v)
            _check(v, dict.fromkeys(v, kind[1]), f"{name}.")
        else:
            raise AssertionError(f"{name}: unknown kind {kind!r}")


def test_check_rejects_what_it_should():
    """The checker itself: a missing key, a string for a number, a bool for an int fail."""
    schema = {"a": POS, "b": int, "c": {"d": str}}
    _check({"a": 1.5, "b": 2, "c": {"d": "x"}}, schema)
    for bad in ({"b": 2, "c": {"d": "x"}}, {"a": "1.5", "b": 2, "c": {"d": "x"}},
                {"a": 1.5, "b": True, "c": {"d": "x"}}, {"a": 1.5, "b": 2, "c": {"d": 3}},
                {"a": 0.0, "b": 2, "c": {"d": "x"}}):  # fmt: skip
        with pytest.raises(AssertionError):
            _check(bad, schema)


def test_made_once_builds_once_and_redoes_a_failed_build(tmp_path_factory):
    """testing.shared.made_once (the smoke model's sharing): the second call gets the first
    call's folder without building; a build that raised leaves nothing and is redone."""
    from testing.shared import made_once

    calls = []

    def build(folder):
        calls.append(folder)
        (folder / "x").write_text(str(len(calls)))

    a = made_once(tmp_path_factory, "t_once", build)
    b = made_once(tmp_path_factory, "t_once", build)
    assert a == b and len(calls) == 1 and (a / "x").read_text() == "1"

    def failing(folder):
        (folder / "half").write_text("")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        made_once(tmp_path_factory, "t_failed", failing)
    c = made_once(tmp_path_factory, "t_failed", build)
    assert sorted(p.name for p in c.iterdir()) == ["x"]  # the half-made folder was redone


@pytest.mark.slow
def test_rasterizer_bench_smoke():
    out = _run("rasterizer.py")
    _check(out, {"bench": str, "device": str, "torch_threads": int, "machine": str,
                 "date": DATE, "vertices": int, "faces": int,
                 "fast_ms_per_pose_b8_40x56": POS, "reference_ms_per_pose_40x56": POS,
                 "speedup_vs_reference": POS, "fast_ms_per_pose_b1_40x56": POS,
                 "fast_ms_per_pose_b8_80x112": POS})  # fmt: skip
    assert out["bench"] == "rasterizer" and out["vertices"] > 0 and out["faces"] > 0
    ratio = out["reference_ms_per_pose_40x56"] / out["fast_ms_per_pose_b8_40x56"]
    assert out["speedup_vs_reference"] == pytest.approx(ratio)
    assert out["speedup_vs_reference"] > 1  # the fast rasterizer is the point of the module


@pytest.mark.slow(seconds=20)
def test_infer_speed_bench_smoke():
    out = _run("infer_speed.py")
    per_object = {f"fine_{how}_s_per_object_{n}obj": POS
                  for how in ("batched", "one_by_one") for n in (1, 3)}  # fmt: skip
    _check(out, {"bench": str, "machine": str, "cpus": int, "torch_threads": int,
                 "date": DATE, "features_s": POS, "coarse_cache_build_s": POS, "coarse_s": POS,
                 "coarse_grid": ("ints", 6), **per_object, "fine_steps": int,
                 "pipeline_s_per_object_3obj": POS, "estimate_s_3obj": POS,
                 "estimate_s_per_object_3obj": POS, "estimate_s_3obj_no_flip_check": POS,
                 "flip_check_time_ratio": POS})  # fmt: skip
    assert out["bench"] == "infer_speed" and all(g > 0 for g in out["coarse_grid"])
    whole = (out["features_s"] + out["coarse_s"]) / 3 + out["fine_batched_s_per_object_3obj"]
    assert out["pipeline_s_per_object_3obj"] == pytest.approx(whole)
    assert out["estimate_s_per_object_3obj"] == pytest.approx(out["estimate_s_3obj"] / 3)
    ratio = out["estimate_s_3obj"] / out["estimate_s_3obj_no_flip_check"]
    assert out["flip_check_time_ratio"] == pytest.approx(ratio)


@pytest.mark.slow(seconds=10)
def test_infer_speed_images_mode_times_c2f_infer(tmp_path_factory, monkeypatch):
    """`--images`: two `c2f infer` runs (1 and N images) of the run's tiny model on its toy
    set; the per-image figures are their differences, as the docstring says."""
    from testing.shared import tiny_model

    m = tiny_model(tmp_path_factory)
    monkeypatch.setenv("C2F_CACHE", str(m.cache))
    out = _run("infer_speed.py", "--images", str(m.data), "--checkpoint", str(m.checkpoint),
               "--max-images", "3")  # fmt: skip
    _check(out, {"bench": str, "machine": str, "cpus": int, "date": DATE, "images": int,
                 "seconds_1": POS, "seconds_n": POS, "s_per_image": NUM,
                 "cpu_s_per_image": NUM, "s_per_image_with_start": POS})  # fmt: skip
    assert out["bench"] == "infer_speed_images" and out["images"] == 3
    assert out["checkpoint"] == str(m.checkpoint)
    per = (out["seconds_n"] - out["seconds_1"]) / 2
    assert out["s_per_image"] == pytest.approx(per)
    assert out["s_per_image_with_start"] == pytest.approx(out["seconds_n"] / 3)


@pytest.mark.slow
def test_train_speed_bench_smoke():
    out = _run("train_speed.py")
    _check(out, {
        "bench": str,
        "machine": {"cpu_count": int, "torch_threads": int, "device": str, "gpu": "str?",
                    "python": str, "torch": str},
        "tiny_yaml": {"images_per_s": POS, "s_per_step": POS, "batch_size": int,
                      "accumulate": int, "image_size": ("ints", 2), "backbone": str,
                      "workers": int, "steps_timed": int, "wall_s": POS,
                      "parts_ms": {"data": NUM, "forward": POS, "loss": POS, "backward": POS,
                                   "memory": POS, "optimizer": POS}},
    })  # fmt: skip
    assert out["bench"] == "train_speed" and out["machine"]["device"] == "cpu"
    tiny = out["tiny_yaml"]
    assert tiny["steps_timed"] == 3  # --smoke: 3 timed steps after 1 warm-up step
    images = tiny["batch_size"] * tiny["accumulate"]
    assert tiny["images_per_s"] == pytest.approx(images / tiny["s_per_step"], rel=2e-3)
    # the parts are of the step: together no more than it (the rest: logging, the lr)
    assert sum(tiny["parts_ms"].values()) <= 1000 * tiny["s_per_step"] * 1.01


@pytest.mark.slow(seconds=60)
@pytest.mark.bpy
def test_synth_throughput_bench_smoke():
    out = _run("synth_throughput.py")
    _check(out, {"bench": str, "machine": str, "cpus": int, "date": DATE,
                 "resolution": ("ints", 2), "samples": int, "targets": int, "workers": int,
                 "scenes": int, "scenes_per_min": POS, "dropped": int, "full_wall_s": POS,
                 "bare_wall_s": POS, "full_over_bare": POS, "worker_total_over_rgb": POS,
                 "label_s_per_scene": NUM, "label_passes_per_scene": NUM,
                 "stage_s_per_scene": ("map", NUM), "rss_mb_first": POS, "rss_mb_last": POS,
                 "rss_growth": NUM, "memory_scenes": int})  # fmt: skip
    assert out["bench"] == "synth_throughput" and out["resolution"] == [160, 120]
    assert 0 <= out["dropped"] <= out["scenes"]
    assert out["full_over_bare"] == pytest.approx(out["full_wall_s"] / out["bare_wall_s"])
    assert out["worker_total_over_rgb"] >= 1.0  # the RGB stage is a part of the total
    assert {"total", "rgb"} <= set(out["stage_s_per_scene"])
    for layout in ("physical", "stress"):
        assert 0 <= out[f"{layout}_first_try_share"] <= out[f"{layout}_kept_share"] <= 1
    assert out["ladder_over_independent"] == pytest.approx(
        out["physical_ladder_wall_s"] / out["independent_wall_s"]
    )


@pytest.mark.slow(seconds=35)
@pytest.mark.bpy
def test_transfer_bench_smoke(smoke_model):
    before = _sha256(smoke_model)
    out = _run("transfer.py", "--checkpoint", smoke_model)
    assert out["checkpoint"] == smoke_model and _sha256(smoke_model) == before  # only read
    level = {"acc_pi6": NUM, "n": int}
    one_set = {"per_level": {"L0": level}, "acc_pi6": NUM, "images": int,
               "estimates_per_target": NUM, "infer_seconds": POS}  # fmt: skip
    _check(out, {"bench": str, "checkpoint": str, "seed": int, "scenes_per_level": int,
                 "levels": ("ints", 1), "sets": {"in_domain": one_set, "roll": one_set},
                 "in_domain_L0": NUM, "ood_L0_mean": NUM, "ood_over_id_L0": "num?",
                 "all_over_id_L0": "num?",
                 "seconds": POS})  # fmt: skip
    assert out["bench"] == "transfer" and set(out["sets"]) == {"in_domain", "roll"}
    for s in out["sets"].values():
        assert s["images"] >= 1 and s["per_level"]["L0"]["n"] >= 1
    assert out["ood_L0_mean"] == out["sets"]["roll"]["per_level"]["L0"]["acc_pi6"]


@pytest.mark.slow(seconds=35)
@pytest.mark.bpy
def test_occlusion_bench_smoke(smoke_model):
    before = _sha256(smoke_model)
    # the model against itself as the baseline: every paired difference is 0
    out = _run("occlusion.py", "--checkpoint", smoke_model, "--baseline", smoke_model)
    assert out["checkpoint"] == smoke_model and _sha256(smoke_model) == before  # only read
    versus = {"n": int, "diff_acc_pi6": NUM, "run_only_acc_pi6": int,
              "baseline_only_acc_pi6": int, "diff_acc_pi18": NUM}  # fmt: skip
    _check(out["vs_baseline"], {g: versus for g in ("0", "1", "2", "3", "1-3", "all")})
    assert all(v["diff_acc_pi6"] == 0 and v["run_only_acc_pi6"] == 0
               for v in out["vs_baseline"].values())  # fmt: skip
    assert out["baseline"]["levels"] == out["levels"]
    level = {"n": int, "n_ladders": int, "acc_pi6": NUM, "acc_pi18": NUM}
    drop = {"from": int, "to": int, "n_pairs": int, "n_ladders": int, "drop_acc_pi6": NUM}
    _check(out, {"bench": str, "checkpoint": str, "preset": str, "seed": int, "ladders": int,
                 "levels": {"0": level, "1": level, "2": level, "3": level},
                 "ratios": {"1": {"n": int, "acc_pi6": "num?"}}, "interval": str,
                 "acc_pi6": NUM, "map": NUM, "targets": int, "estimates_per_target": NUM,
                 "infer_seconds": POS, "render_seconds": POS, "seconds": POS})  # fmt: skip
    assert out["bench"] == "occlusion" and out["ladders"] == 2
    assert [(d["from"], d["to"]) for d in out["drops"]] == [(0, 1), (1, 2), (2, 3)]
    for d in out["drops"]:
        _check(d, drop)
    # paired: the same targets at every level
    assert len({s["n"] for s in out["levels"].values()}) == 1 and out["levels"]["0"]["n"] >= 1


@pytest.mark.slow(seconds=27)
def test_gpu_bench_quick(tmp_path):
    """bench/gpu.sh --quick: one JSON line with every section (the CPU half where there is no
    CUDA device, saying so) and its Markdown summary; Cycles skipped with a message when bpy
    is absent."""
    import os

    md = tmp_path / "gpu.md"
    res = subprocess.run(["bash", "bench/gpu.sh", "--quick", "--md", str(md)], cwd=ROOT,
                         capture_output=True, text=True, timeout=600,
                         env={**os.environ, "PY": sys.executable})  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    lines = [ln for ln in res.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("{"), res.stdout[-2000:]
    out = json.loads(lines[0])
    device = {"s_per_image": POS, "s_per_object": POS, "estimates": int,
              "median_rot_err_deg": NUM, "acc_5deg": NUM}  # fmt: skip
    _check(out, {"bench": str, "date": DATE, "seconds": POS,
                 "machine": {"cpus": int, "torch": str, "gpu": "str?"},
                 "rasterizer": {"cpu": {"fast_ms_per_pose_b8_40x56": POS}},
                 "inference": {"estimator": {"images": int, "objects": int, "cpu": device},
                               "backbones": {"cpu_yaml": {"cpu": {"s_per_image_b1_none": POS,
                                                                  "s_per_image_b1_bf16": POS}}},
                               "pipeline": {"cpu_yaml_cpu": {"s_per_image": POS,
                                                             "s_per_object": POS}}},
                 "train": {"images_per_s": POS, "steps": int, "val_acc": NUM},
                 "cycles": {"section_s": NUM}})  # fmt: skip
    assert out["bench"] == "gpu" and out["quick"] is True and isinstance(out["cuda"], bool)
    assert out["train"]["checkpoint_loads_on_cpu"] is True
    if not out["cuda"]:
        assert "CPU half" in out["note"] and out["machine"]["gpu"] is None
    if "skipped" not in out["cycles"]:
        assert out["cycles"]["cpu"]["s_per_scene"] > 0, out["cycles"]
    text = md.read_text()
    assert text.startswith("# GPU benchmark") and "## inference" in text


@pytest.mark.slow(seconds=45)
@pytest.mark.bpy
def test_train_quality_bench_smoke():
    """bench/train_quality.py --smoke: training scenes, the speed probe turning the budget into
    steps, the run with its final validation, and a held-out set scored."""
    out = _run("train_quality.py")
    level = {"acc_pi6": NUM, "n": int}
    _check(out, {"bench": str, "label": str, "train_config": str, "synth_config": str,
                 "budget_minutes": POS, "steps": int, "seconds": POS, "seconds_per_step": POS,
                 "val_acc": NUM, "val_acc_near": NUM, "eval_seed": int,
                 "sets": {"in_domain": {"per_level": {"L0": level}, "acc_pi6": NUM,
                                        "estimates_per_target": NUM}},
                 "in_domain_L0": NUM, "seconds_total": POS})  # fmt: skip
    assert out["bench"] == "train_quality" and out["label"] == "default"
    # the budget bought at least the probe's steps, and no more than it allows
    from_probe = int(out["budget_minutes"] * 60 / out["seconds_per_step"])
    assert out["steps"] == max(24, from_probe)
    assert 0 <= out["val_acc"] <= out["val_acc_near"] <= 1


def test_occlusion_over_models_known_values():
    """bench/occlusion.py's statistics over several models: mean, min, max per level and
    ratio, a model without a figure left out."""
    sys.path.insert(0, str(ROOT / "bench"))
    from occlusion import over_models

    def run(l0, l1, ratio1, m, e):
        levels = {"0": {"acc_pi6": l0}, "1": {"acc_pi6": l1}}
        return {"levels": levels, "ratios": {"1": {"acc_pi6": ratio1}}, "map": m,
                "estimates_per_target": e}  # fmt: skip

    out = over_models([run(1.0, 0.5, 0.5, 0.6, 1.0), run(0.8, 0.7, 0.875, 0.4, 1.2),
                       run(0.9, 0.6, None, 0.5, 1.1)])  # fmt: skip
    assert out["acc_pi6"]["0"] == pytest.approx(
        {"mean": 0.9, "min": 0.8, "max": 1.0, "n_models": 3}
    )
    assert out["acc_pi6"]["1"] == pytest.approx(
        {"mean": 0.6, "min": 0.5, "max": 0.7, "n_models": 3}
    )
    assert out["ratio"]["1"] == pytest.approx({"mean": 0.6875, "min": 0.5, "max": 0.875,
                                               "n_models": 2})  # fmt: skip
    assert out["map"]["mean"] == pytest.approx(0.5) and out["estimates_per_target"]["max"] == 1.2
