"""`c2f demo`: the whole mission on built-in data, on this CPU, with a report.

    c2f demo --out DIR [--minutes 30] [--categories car[,bus,...]] [--tiny] [--closed-loop]

Stages, each a `c2f` subprocess (so the demo keeps the packages' import rules) and each
skipped when a re-run finds it finished (DIR/stages.json):

    1. synth-train   training scenes (configs/synth/demo_train.yaml)
    2. synth-test    held-out test splits test_L0 .. test_L3 (configs/synth/demo_test.yaml):
                     the same scenes (seed) at every level, only the occluders differ
    3. synth-val     validation splits val_L0 .. val_L3 (demo_test.yaml, another seed)
    4. train         configs/train/cpu_diverse.yaml (TRAIN_CONFIG): its optim.max_steps at
                     --minutes 30, scaled with --minutes; validated on the synth-val splits
       calibrate     `c2f calibrate` on them: the estimates' probabilities (infer/calibrate.py)
    5. infer         coarse-to-fine with multi-object reasoning on the test splits, drawing
                     the overlays of the first images of each split
    6. eval          metrics per occlusion level
    7. report        DIR/report.md: the table, the accuracy-vs-occlusion plot, overlays, times

The numbers in the report come from this run. --closed-loop runs the renderer + refinement
closed loop instead (no training).

Several categories (`--categories car,bottle`, distinct PASCAL3D+ names; plan_for): one model
of all of them, and per category what one category gets at the same --minutes (--minutes is
one category's budget): N x the training, test and val scenes and N x the training steps
(the batches are split evenly over the categories, so each sees 1/N of the samples:
docs/method.md, "Several categories"). The scenes keep 1-2 targets, of any of the categories,
within TARGET_SIZE_RATIO of each other's bounding radius (presets written into DIR/presets:
demo_train / demo_test plus `target_size_ratio`); the report adds acc @ pi/6 per category and
level (metrics.json's per_level[L].per_category: one `c2f eval`). The expected cost is printed
at the start (expected_minutes). One category (the default, car) runs exactly as before.

Exit codes (docs/design.md, "Command line"): 0 done; 2 bad input (a bad option, an --out that
is a file, a malformed DIR/stages.json: one line on stderr, nothing written); 1 a failed run
(a stage's command failed: its own message is above, the stage is named on the last line).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from posecore.outputs import check_output_dir
from posecore.pascal3d import PASCAL3D_CATEGORIES

ROOT = Path(__file__).resolve().parents[1]
LEVELS = (0, 1, 2, 3)
#: The demo's training recipe: cpu.yaml with the transfer augmentations and a frozen ImageNet
#: encoder (docs/results.md, "Training levers": the recipe whose gain on unseen renders held on
#: two training seeds and three eval seeds).
TRAIN_CONFIG = "configs/train/cpu_diverse.yaml"
#: Several categories: the largest ratio of bounding radii among one scene's targets (synth
#: `target_size_ratio`). Built-in shapes are at real-world scale and a scene's targets share one
#: camera distance, so the smaller target is at least 1/4 of the larger's apparent size (0.3-0.6
#: of the image width: >= 24 px of 320): a bicycle or motorbike beside a car, a bottle beside a
#: monitor, never beside a bus (configs/synth/outdoor.yaml's ratio).
TARGET_SIZE_RATIO = 4.0
#: The car demo that the expected cost of several categories scales (docs/performance.md,
#: "The demo and the tests": session 11, idle 2-core machine, 23.3 min): its plan at --minutes
#: 30 and its stages' seconds.
REFERENCE_PLAN = {"train_scenes": 160, "test_scenes": 12, "val_scenes": 8, "steps": 1500}
REFERENCE_SECONDS = {"synth-train": 145.0, "synth-test": 63.0, "synth-val": 40.0,
                     "train": 873.0, "calibrate": 90.0, "infer": 141.0, "eval": 1.0}  # fmt: skip
#: How a training step grows with the categories: the loss's share of a car step (forward 66
#: of 536 ms, docs/performance.md "A training step by part"; its backward taken as large) and
#: its growth per further category ((2.6 / 0.65 - 1) / 11: forward + backward of the loss with
#: twelve categories against one, docs/method.md "Several categories").
LOSS_SHARE, LOSS_GROWTH = 0.25, 0.27
#: How an image's inference grows: each further category's coarse stage (0.173 s, the whole
#: grid, docs/performance.md "Inference") over the car demo's 141 s / 48 images; the
#: refinement of the hypotheses kept is taken as unchanged (an image holds 1-2 targets).
COARSE_SECONDS, IMAGE_SECONDS = 0.173, 141.0 / 48


def category_names(text: str) -> list[str]:
    """The names of --categories (comma-separated, blanks around each dropped)."""
    return [c.strip() for c in text.split(",")]


def _c2f(*args: str) -> list[str]:
    return [sys.executable, "-m", "c2f", *args]


class DemoInputError(ValueError):
    """Bad input of `c2f demo`; the message names the option or file."""


class StageError(RuntimeError):
    """A stage's command exited non-zero (it printed its own error)."""

    def __init__(self, stage: str, cmd: list[str]):
        shown = " ".join(cmd[2:]) if cmd[:3] == _c2f() else " ".join(cmd)
        super().__init__(f"stage {stage}: `{shown}` failed (its error is above)")


def read_stages(path: Path) -> dict:
    """DIR/stages.json ({} when absent); DemoInputError naming the file when malformed."""
    if not path.is_file():
        return {}
    try:
        done = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DemoInputError(f"{path}: not a readable stage record ({exc})") from None
    if not isinstance(done, dict) or not all(
        isinstance(v, dict) and isinstance(v.get("seconds"), int | float) for v in done.values()
    ):
        raise DemoInputError(
            f"{path}: expected {{stage: {{seconds, plan}}}}; remove it to run every stage again"
        )
    return done


def check_args(args: argparse.Namespace) -> None:
    """DemoInputError naming the first bad option of `c2f demo`."""
    if not (math.isfinite(args.minutes) and args.minutes > 0):
        raise DemoInputError(f"--minutes: expected a number > 0, got {args.minutes}")
    if args.workers < 1:
        raise DemoInputError(f"--workers: expected an integer >= 1, got {args.workers}")
    names = category_names(args.categories)
    if not all(names):
        raise DemoInputError(
            f"--categories: expected comma-separated names (e.g. car), got {args.categories!r}"
        )
    if len(set(names)) != len(names):
        raise DemoInputError(f"--categories: expected distinct names, got {args.categories!r}")
    unknown = [c for c in names if c not in PASCAL3D_CATEGORIES]
    if unknown:
        raise DemoInputError(
            f"--categories: unknown {unknown} (built-in shapes: {', '.join(PASCAL3D_CATEGORIES)})"
        )
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise DemoInputError(f"--out: expected a folder, got the file {out}")
    try:
        check_output_dir(out, "--out")
    except ValueError as exc:
        raise DemoInputError(str(exc)) from None


class Stages:
    """The record of finished stages (DIR/stages.json): name -> {seconds, ...}."""

    def __init__(self, out: Path):
        self.path = out / "stages.json"
        self.done = read_stages(self.path)

    def run(self, name: str, commands: list[list[str]], plan: dict) -> None:
        if self.done.get(name, {}).get("plan") == plan:
            print(f"[demo] {name}: done before ({self.done[name]['seconds']:.0f} s), reused")
            return
        print(f"[demo] {name}: running", flush=True)
        t0 = time.perf_counter()
        for cmd in commands:
            if subprocess.run(cmd, cwd=ROOT).returncode != 0:
                raise StageError(name, cmd)
        self.record(name, time.perf_counter() - t0, plan)

    def record(self, name: str, seconds: float, plan: dict, **extra) -> None:
        """Mark a stage done (atomically rewriting DIR/stages.json)."""
        self.done[name] = {"seconds": seconds, "plan": plan, **extra}
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.done, indent=2))
        os.replace(tmp, self.path)
        print(f"[demo] {name}: {seconds:.0f} s", flush=True)


def preset_steps(config: str | Path = TRAIN_CONFIG) -> int:
    """`optim.max_steps` of a training preset: the demo's step count at --minutes 30.

    Read by `train.config`, the loader `c2f train` uses (imported lazily, as `c2f` dispatches),
    so a preset without the key gets the same default and a bad value the same check; a
    preset whose steps are cheaper (a frozen encoder) gets more of them in the same time.
    """
    import importlib

    config_module = importlib.import_module("train.config")
    path = ROOT / config
    try:
        cfg = config_module.load_config(path)
        cfg.validate()
    except config_module.ConfigError as exc:
        raise DemoInputError(f"{path}: {exc}") from None
    return cfg.optim.max_steps


def plan_for(minutes: float, tiny: bool, n_categories: int = 1) -> dict:
    """Sizes of every stage for a time budget (measured on 2 CPU cores, see the README).

    n_categories > 1: the scene counts (train, test and val, per level) and the training steps
    of one category times n_categories, so that each category gets one category's data and,
    with the batches split evenly over the categories, one category's samples; and
    `target_size_ratio` (TARGET_SIZE_RATIO) for the presets. One category: the plan as it
    always was, no key more (an earlier run's DIR/stages.json compares equal and is reused).
    """
    plan = _one_category_plan(minutes, tiny)
    if n_categories == 1:
        return plan
    for key in ("train_scenes", "test_scenes", "val_scenes", "steps"):
        plan[key] *= n_categories
    plan["target_size_ratio"] = TARGET_SIZE_RATIO
    return plan


def _one_category_plan(minutes: float, tiny: bool) -> dict:
    if tiny:
        return {"train_scenes": 6, "test_scenes": 2, "val_scenes": 1, "steps": 4,
                "resolution": "160x120",
                "samples": 2, "image_size": [96, 128], "infer_config": "configs/infer/fast.yaml",
                "viz": 1}  # fmt: skip
    scale = max(0.2, minutes / 30.0)
    return {
        "train_scenes": int(160 * scale),
        "test_scenes": int(12 * max(1.0, scale)),
        "val_scenes": int(8 * max(1.0, scale)),
        "steps": max(1, int(preset_steps() * scale)),
        "resolution": "320x240",
        "samples": 8,
        "image_size": None,
        "infer_config": "configs/infer/fast.yaml",
        "viz": 2,
    }


def expected_minutes(plan: dict, n_categories: int) -> dict[str, float]:
    """An estimate of each stage's wall minutes on an idle 2-core machine: the car demo's
    measured stage seconds (REFERENCE_SECONDS) times the plan's counts over its
    (REFERENCE_PLAN), a training step times 1 + LOSS_SHARE * LOSS_GROWTH * (N - 1) and an image
    times 1 + (N - 1) * COARSE_SECONDS / IMAGE_SECONDS. Also "total". Process starts and
    coarse caches (2 s per category, once) are left out: for full-sized plans, not --tiny."""
    n1 = n_categories - 1
    step = 1.0 + LOSS_SHARE * LOSS_GROWTH * n1
    image = 1.0 + n1 * COARSE_SECONDS / IMAGE_SECONDS
    test = plan["test_scenes"] / REFERENCE_PLAN["test_scenes"]
    val = plan["val_scenes"] / REFERENCE_PLAN["val_scenes"]
    factor = {
        "synth-train": plan["train_scenes"] / REFERENCE_PLAN["train_scenes"],
        "synth-test": test,
        "synth-val": val,
        "train": plan["steps"] / REFERENCE_PLAN["steps"] * step,
        "calibrate": val * image,
        "infer": test * image,
        "eval": test,
    }
    out = {k: REFERENCE_SECONDS[k] * f / 60.0 for k, f in factor.items()}
    out["total"] = sum(out.values())
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of `c2f demo`; returns the exit code (0 done, 2 bad input, 1 failed)."""
    ap = argparse.ArgumentParser(prog="c2f demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--minutes", type=float, default=30.0, help="time budget (default 30)")
    ap.add_argument(
        "--categories", default="car",
        help="comma-separated categories (default car); several: one model of all, each with "
        "one category's data and steps",
    )  # fmt: skip
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tiny", action="store_true", help="seconds-sized run (tests)")
    ap.add_argument("--closed-loop", action="store_true", help="renderer closed loop only")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), printed by argparse
        return int(exc.code or 0)
    try:
        check_args(args)
        stages = Stages(Path(args.out).resolve())
    except DemoInputError as exc:
        print(f"c2f demo: error: {exc}", file=sys.stderr)
        return 2
    if args.closed_loop:
        import importlib

        return importlib.import_module("infer.closed_loop").main(["--out", args.out])
    try:
        _run(args, stages)
    except StageError as exc:
        print(f"c2f demo: failed: {exc}", file=sys.stderr)
        return 1
    return 0


def _run(args: argparse.Namespace, stages: Stages) -> None:
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    names = category_names(args.categories)
    plan = plan_for(args.minutes, args.tiny, len(names))
    # One category: the option as given (the plan and commands of every earlier run).
    plan["categories"] = args.categories if len(names) == 1 else ",".join(names)
    if len(names) > 1:
        _print_plan(plan, names, args.tiny)
    t_start = time.perf_counter()
    common = [
        "--categories", plan["categories"], "--resolution", plan["resolution"],
        "--samples", str(plan["samples"]), "--workers", str(args.workers), "--quiet",
    ]  # fmt: skip
    train_preset, test_preset = "configs/synth/demo_train.yaml", "configs/synth/demo_test.yaml"
    if len(names) > 1:
        train_preset, test_preset = (
            str(write_ratio_preset(ROOT / p, out / "presets", plan["target_size_ratio"]))
            for p in (train_preset, test_preset)
        )
    train_data, test_data = out / "data_train", out / "data_test"
    stages.run("synth-train", [_c2f("synth", "--config", train_preset,
               "--out", str(train_data), "--scenes", str(plan["train_scenes"]), "--seed", "1",
               *common)], plan)  # fmt: skip
    stages.run("synth-test", _level_splits(test_data, "test", plan["test_scenes"], 100, common,
               test_preset), plan)  # fmt: skip
    # Validation scenes (the test generator, another seed, every level) before training: the
    # run validates on them (`--val`, the same images for every seed) and calibrates on them.
    val_data = out / "data_val"
    stages.run("synth-val", _level_splits(val_data, "val", plan["val_scenes"], 7, common,
               test_preset), plan)  # fmt: skip
    run_dir = out / "run"
    train_cmd = _c2f(
        "train", "--config", TRAIN_CONFIG, "--data", str(train_data), "--val", str(val_data),
        "--out", str(run_dir), "--max-steps", str(plan["steps"]), "--no-progress",
    )  # fmt: skip
    if plan["image_size"]:
        train_cmd += ["--data.image_size", json.dumps(plan["image_size"])]
    if stages.done.get("train", {}).get("plan") != plan and run_dir.exists():
        shutil.rmtree(run_dir)  # another plan: start the run afresh
    stages.run("train", [train_cmd], plan)
    ckpt = run_dir / "checkpoints" / "last.pt"
    _calibrate(ckpt, val_data, stages, plan)
    pred, viz = out / "predictions.json", out / "overlays"
    # The overlays are drawn by the inference run itself (--viz: every test image, then only
    # the first plan["viz"] of each split kept): one model load instead of one per level.
    if stages.done.get("infer", {}).get("plan") != plan and viz.is_dir():
        shutil.rmtree(viz)  # another plan's overlays
    stages.run("infer", [_c2f("infer", "--checkpoint", str(ckpt), "--input", str(test_data),
               "--out", str(pred), "--config", plan["infer_config"], "--viz", str(viz),
               "--quiet")], plan)  # fmt: skip
    keep_first_overlays(viz, plan["viz"])
    metrics = out / "metrics.json"
    # One evaluation: with several categories its per_level entries hold each category's
    # figures at that level too (per_category), which the report's per-category table shows.
    stages.run("eval", [_c2f("eval", "--pred", str(pred), "--gt", str(test_data),
                             "--out", str(metrics))], plan)  # fmt: skip
    _overlays(ckpt, test_data, viz, plan)
    write_report(out, metrics, stages, viz, time.perf_counter() - t_start, names)
    print(f"[demo] report: {out / 'report.md'}")


def _print_plan(plan: dict, names: list[str], tiny: bool) -> None:
    """The plan of several categories and its expected cost (expected_minutes), before any
    stage runs."""
    n = len(names)
    print(f"[demo] {n} categories ({', '.join(names)}): one model; {plan['train_scenes']} "
          f"training scenes, {plan['test_scenes']} test and {plan['val_scenes']} val scenes "
          f"per level, {plan['steps']} steps ({n} x one category's); targets of a scene "
          f"within {plan['target_size_ratio']:g}x of each other's bounding radius",
          flush=True)  # fmt: skip
    if tiny:
        return
    cost = expected_minutes(plan, n)
    stages = ", ".join(f"{k} {v:.0f}" for k, v in cost.items() if k != "total")
    print(f"[demo] expected cost: about {cost['total']:.0f} min on an idle 2-core machine "
          f"({stages}; scaled from the car demo's measured stages, docs/performance.md)",
          flush=True)  # fmt: skip


def write_ratio_preset(preset: Path, folder: Path, ratio: float) -> Path:
    """FOLDER/<preset's name>: the preset's text with `target_size_ratio: RATIO` appended
    (c2f synth takes no override of it), rewritten only when it differs (a finished dataset
    of the same text resumes); its path."""
    text = preset.read_text()
    if "target_size_ratio" in text:  # a preset that sets its own would have two keys
        raise DemoInputError(f"{preset}: already sets target_size_ratio")
    text += (f"# c2f demo, several categories: one scene's targets within {ratio:g}x of each "
             f"other's bounding radius\ntarget_size_ratio: {ratio!r}\n")  # fmt: skip
    path = folder / preset.name
    if not (path.is_file() and path.read_text() == text):
        folder.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return path


def _level_splits(
    data: Path,
    prefix: str,
    scenes: int,
    seed: int,
    common: list[str],
    preset: str = "configs/synth/demo_test.yaml",
) -> list[list[str]]:
    """The `c2f synth` command of splits PREFIX_L0 .. PREFIX_L3 (`preset`, demo_test.yaml):
    the same scenes (seed) at every level, only the occluders differ. One command renders all
    four with one pool of Blender workers (a worker's start costs more than a tiny scene)."""
    levels = ",".join(str(lv) for lv in LEVELS)
    return [
        _c2f("synth", "--config", preset, "--out", str(data),
             "--scenes", str(scenes), "--seed", str(seed), "--split", f"{prefix}_L{{level}}",
             "--occlusion-level", levels, *common)
    ]  # fmt: skip


def _calibrate(ckpt: Path, val_data: Path, stages: Stages, plan: dict) -> None:
    """The model's probability calibration on the validation scenes (`c2f calibrate`, written
    beside the checkpoint, where `c2f infer` finds it). A model too weak to give both real
    and false estimates there (the tiny run) is left uncalibrated, which the report says."""
    # infer.calibrate.default_path's rule (the demo drives the packages through subprocesses)
    calib = ckpt.with_name(ckpt.stem + ".calibration.json")
    if stages.done.get("calibrate", {}).get("plan") == plan:
        print(
            f"[demo] calibrate: done before ({stages.done['calibrate']['seconds']:.0f} s), reused"
        )
        return
    calib.unlink(missing_ok=True)
    cmd = _c2f("calibrate", "--checkpoint", str(ckpt), "--data", str(val_data),
               "--config", plan["infer_config"], "--quiet")  # fmt: skip
    print("[demo] calibrate: running", flush=True)
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, cwd=ROOT).returncode
    if rc == 2:
        raise StageError("calibrate", cmd)
    note = "" if rc == 0 else "too few real and false estimates to fit: uncalibrated"
    stages.record("calibrate", time.perf_counter() - t0, plan, note=note)


def keep_first_overlays(viz: Path, per_split: int) -> None:
    """Keep the overlays of the first `per_split` images of each split in `viz` and remove the
    rest. Overlays are named SPLIT_SCENE_IM.png (`c2f infer --viz` on a dataset); images are
    ordered by (scene, image) id, as `c2f infer` reads them."""
    by_split: dict[str, list[tuple[int, int, Path]]] = {}
    for png in viz.glob("*.png") if viz.is_dir() else ():
        split, _, ids = png.stem.rpartition("_")
        split, _, scene = split.rpartition("_")
        if not (split and scene.isdigit() and ids.isdigit()):
            continue  # not an overlay of a dataset image: left alone
        by_split.setdefault(split, []).append((int(scene), int(ids), png))
    for pngs in by_split.values():
        for *_, png in sorted(pngs)[per_split:]:
            png.unlink()


def _overlays(ckpt: Path, test_data: Path, viz: Path, plan: dict) -> None:
    """A few overlays per level (infer --viz on the first images of each split), where the
    inference stage left none (it was reused from a run whose overlays were removed)."""
    if viz.is_dir() and any(viz.iterdir()):
        return
    for lv in LEVELS:
        cmd = _c2f("infer", "--checkpoint", str(ckpt), "--input", str(test_data),
                   "--split", f"test_L{lv}", "--out", str(viz / f"L{lv}.json"),
                   "--viz", str(viz), "--max-images", str(plan["viz"]),
                   "--config", plan["infer_config"], "--quiet")  # fmt: skip
        if subprocess.run(cmd, cwd=ROOT).returncode != 0:
            raise StageError("overlays", cmd)


def per_category_table(metrics: dict, names: list[str]) -> list[str]:
    """Markdown lines: a row per category, acc @ pi/6 and the targets' count n at each level
    (metrics.json's per_level[L].per_category) and over all levels (its per_category); "-"
    where the category had no target."""
    by_level = {lv: metrics.get("per_level", {}).get(str(lv), {}) for lv in LEVELS}

    def cell(m: dict) -> str:
        s = m.get("per_category", {}).get(c)
        if not s or not s.get("n"):
            return "-"
        acc = s.get("acc_pi6")
        return f"{'-' if acc is None else f'{acc:.3f}'} ({s['n']})"

    lines = ["| category | " + " | ".join(f"L{lv}" for lv in by_level) + " | all |",
             "| --- " * (len(by_level) + 2) + "|"]  # fmt: skip
    for c in names:
        cells = [cell(by_level[lv]) for lv in by_level] + [cell(metrics)]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return lines


def write_report(
    out: Path,
    metrics_path: Path,
    stages: Stages,
    viz: Path,
    wall: float,
    names: list[str] | None = None,
) -> None:
    """DIR/report.md. names: the categories (several: a per-category table by level)."""
    m = json.loads(metrics_path.read_text())
    table = metrics_path.with_suffix(".md").read_text()
    recipe = Path(TRAIN_CONFIG).name
    shapes = "cars" if not names or len(names) == 1 else "shapes of " + ", ".join(names)
    lines = [
        "# c2f demo report",
        "",
        f"Date: {time.strftime('%Y-%m-%d %H:%M')}, machine: {os.cpu_count()} CPU cores.",
        f"Everything below was measured in this run: built-in procedural {shapes} rendered with",
        f"Blender, a {recipe} model trained on them, coarse-to-fine inference with",
        "multi-object reasoning on held-out scenes at occlusion levels L0-L3.",
        "",
        "## Metrics (rotation accuracy at pi/6 and pi/18, median rotation error, ADD)",
        "",
        table,
    ]
    if names and len(names) > 1:
        lines += ["## Per category: acc @ pi/6 (n targets) per occlusion level", "",
                  *per_category_table(m, names), ""]  # fmt: skip
    if (metrics_path.with_suffix(".png")).is_file():
        lines += ["![accuracy vs occlusion level](metrics.png)", ""]
    l0 = m.get("per_level", {}).get("0", {}).get("acc_pi6")
    if l0 is not None:
        lines += [f"Accuracy at pi/6 on L0: **{100 * l0:.1f}%**.", ""]
    pred = out / "predictions.json"
    targets = m.get("overall", {}).get("n")
    if pred.is_file() and targets:
        objs = [o for im in json.loads(pred.read_text())["images"] for o in im["objects"]]
        n = len(objs)
        sure = sum(1 for o in objs if o.get("probability", 1.0) >= 0.5)
        cal = stages.done.get("calibrate", {})
        how = cal.get("note") or (
            f"{sure / targets:.2f} with a probability of at least 0.5, calibrated on the val splits"
        )
        lines += [f"Estimates per target: {n / targets:.2f} ({n} estimates, {targets} targets; "
                  f"{how}).", ""]  # fmt: skip
    lines += ["## Stage times", "", "| stage | seconds |", "| --- | --- |"]
    for name, rec in stages.done.items():
        lines.append(f"| {name} | {rec['seconds']:.0f} |")
    lines += [f"| total (this invocation) | {wall:.0f} |", "", "## Overlays", "",
              "Top: prediction (left) and ground truth (right); bottom: object evidence per pixel "
              "and the multi-object assignment.", ""]  # fmt: skip
    for png in sorted(viz.glob("*.png")):
        lines.append(f"![{png.stem}]({png.relative_to(out)})")
    (out / "report.md").write_text("\n".join(lines) + "\n")
