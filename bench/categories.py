"""Categories benchmark: one multi-category model scored per category and occlusion level, in the
shape of the paper's Table 1 (issue #28 item 6).

Stages (each reused when a re-run with the same arguments finds it done):

1. the training scenes (`c2f synth --config configs/synth/categories.yaml --categories LIST
   --occlusion-level mixed`): `--train-scenes` x the number of categories scenes, one target
   per scene (the preset's comments say why) of a category drawn at random, so about
   `--train-scenes` per category; unless `--checkpoint` is given;
2. one model of every category (`c2f train`, `--train-config`, default configs/train/cpu.yaml:
   one shared backbone, one neural mesh per category, each batch split evenly over the
   categories, train/), for `--minutes` (default 90): as bench/train_quality.py, a
   PROBE_STEPS-step probe turns the minutes into a step count so that the learning-rate
   schedule ends within the budget (`--steps N` trains N steps instead);
   or `--checkpoint C` scores the model C and trains nothing;
3. the held-out ladders of every category (`--categories`, default all 12 of PASCAL3D+):
   `--ladders` single-category scenes per category, each rendered at L0-L3 (`--occlusion-level
   ladder`: the same target at every level), with `--seed` (not the training seed);
4. per category, `c2f infer` (`--infer-config`, every category's mesh proposed in every
   image) and `c2f eval`; the bottle's ladders are scored twice, with its dataset.json
   symmetry (`zinf`) and with `none` (a copy of the dataset's folder whose dataset.json says
   none, the scenes linked, not rendered again).

Prints ONE JSON line (`bench: categories`): per category and level acc @ pi/6, acc @ pi/18,
median rotation error (degrees), ADD < 0.1 diameter (share) and median ADD (metres), and n;
their mean over the categories; the L2 / L0 ratio of the mean acc @ pi/6 (the paper's 0.59);
the confusions summed over the categories' images (c2f eval: an estimate of category A matched
to a target of B by B's 3D gate or its pixels); the bottle's levels both ways; the training
budget, steps and seconds. Writes OUT/categories.json, OUT/table1.md (Table 1's shape: a row per
figure and level, a column per category and the mean) and OUT/table1.png (acc @ pi/6 per
category and level). Accuracies count a missed target as a failure (c2f eval's matching). A
category the model does not know is listed with null figures and not scored.

    python bench/categories.py --out OUT [--categories aeroplane,...] [--minutes 90]
        [--steps N] [--train-scenes 40] [--train-seed 1] [--train-config configs/train/cpu.yaml]
        [--ladders 10] [--seed 600] [--resolution 320x240] [--samples 8] [--workers 2]
        [--infer-config configs/infer/fast.yaml]
    python bench/categories.py --out OUT --checkpoint C [...]   # score an existing model
    python bench/categories.py --smoke    # CI: car and bottle, tiny renders, a 2-step model
    python bench/categories.py --smoke --checkpoint C   # the same with the model C
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import train_quality  # noqa: E402  (bench/train_quality.py: the budget's probe)

from infer.evaluate import evaluate_to  # noqa: E402
from posecore import records  # noqa: E402
from posecore.pascal3d import PASCAL3D_CATEGORIES  # noqa: E402
from testing.benchtools import run_c2f  # noqa: E402

PRESET = ROOT / "configs" / "synth" / "categories.yaml"
LEVELS = (0, 1, 2, 3)
SPLIT = "ladder"
#: the figures of a level (c2f eval's per_level keys) -> their row names in table1.md
FIGURES = {
    "acc_pi6": "acc @ pi/6",
    "acc_pi18": "acc @ pi/18",
    "median_rot_err_deg": "median rotation error (deg)",
    "add_01d": "ADD < 0.1 d",
    "median_add": "median ADD (m)",
}


def render_train(out: Path, args) -> Path:
    """The training scenes of every category (rendered, or resumed by `c2f synth`)."""
    data = out / f"train_{args.train_seed}"
    run_c2f("synth", "--config", str(PRESET), "--out", str(data), "--categories",
            ",".join(args.categories), "--scenes", str(args.train_scenes * len(args.categories)),
            "--seed", str(args.train_seed), "--occlusion-level", "mixed",
            "--resolution", args.resolution, "--samples", str(args.samples),
            "--workers", str(args.workers), "--quiet")  # fmt: skip
    return data


def train_model(args, data: Path, folder: Path) -> dict:
    """The model of every category for the budget, by bench/train_quality.py's `train` (a
    probe's seconds per step turn --minutes into steps, --steps N instead; a finished run is
    reused, an interrupted one resumed)."""
    return train_quality.train(args, data, folder)


def render_ladders(category: str, out: Path, args) -> Path:
    """One category's held-out ladders (split `ladder`, im_id = level), rendered or resumed."""
    data = out / f"eval_{args.seed}" / category
    run_c2f("synth", "--config", str(PRESET), "--out", str(data), "--categories", category,
            "--scenes", str(args.ladders), "--seed", str(args.seed), "--split", SPLIT,
            "--occlusion-level", "ladder", "--resolution", args.resolution,
            "--samples", str(args.samples), "--workers", str(args.workers),
            "--quiet")  # fmt: skip
    return data


def with_symmetry(data: Path, category: str, symmetry: str, folder: Path) -> Path:
    """A copy of dataset `data` whose dataset.json gives `category` this symmetry: its own
    dataset.json, the models and split folders linked (nothing rendered again)."""
    info = records.read_dataset_info(data)
    cats = dict(info.categories)
    cats[category] = dataclasses.replace(cats[category], symmetry=symmetry)
    folder.mkdir(parents=True, exist_ok=True)
    records.write_dataset_info(folder, dataclasses.replace(info, categories=cats))
    for child in data.iterdir():
        link = folder / child.name
        if child.is_dir() and not link.exists():
            os.symlink(child.resolve(), link, target_is_directory=True)
    return folder


def _stamp(checkpoint: str) -> dict:
    st = Path(checkpoint).stat()
    return {"checkpoint": str(checkpoint), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def predict(data: Path, folder: Path, args) -> tuple[Path, float]:
    """`c2f infer` on one category's ladders, reused when the same checkpoint file (path, size,
    mtime) and infer config made them; the predictions' path and the inference seconds (wall,
    of the call that made them)."""
    pred, stamp = folder / "predictions.json", folder / "predictions.stamp.json"
    made_by = _stamp(args.checkpoint) | {"infer_config": str(args.infer_config)}
    if pred.is_file() and stamp.is_file():
        done = json.loads(stamp.read_text())
        if {k: done.get(k) for k in made_by} == made_by:
            return pred, float(done["infer_seconds"])
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run_c2f("infer", "--checkpoint", args.checkpoint, "--input", str(data), "--out", str(pred),
            "--config", str(args.infer_config), "--quiet")  # fmt: skip
    seconds = time.perf_counter() - t0
    stamp.write_text(json.dumps(made_by | {"infer_seconds": seconds}))
    return pred, seconds


def levels_of(metrics: dict, category: str) -> dict:
    """{L<level>: {figure: value, n}} of one category from c2f eval's per_level (every
    target of the dataset is of that category), None figures at a level without targets."""
    out = {}
    for lv in LEVELS:
        s = metrics["per_level"].get(str(lv), {})
        out[f"L{lv}"] = {**{k: s.get(k) for k in FIGURES}, "n": int(s.get("n") or 0)}
    return out


def score_category(category: str, out: Path, args) -> dict:
    """Render, infer and evaluate one category: its levels, overall figures, confusions (and
    for the bottle its levels under `none`)."""
    data = render_ladders(category, out, args)
    folder = out / "scores" / category
    pred, seconds = predict(data, folder, args)
    model_categories = json.loads(pred.read_text()).get("categories")
    if model_categories is not None and category not in model_categories:
        return {"known": False, "levels": None, "overall": None, "confusions": None,
                "infer_seconds": seconds}  # fmt: skip
    m = evaluate_to(pred, data, folder / "metrics.json")
    result = {
        "known": True,
        "levels": levels_of(m, category),
        "overall": {k: m["overall"].get(k) for k in (*FIGURES, "n", "map")},
        "confusions": m["confusions"],
        "symmetry": records.read_dataset_info(data).categories[category].symmetry,
        "infer_seconds": seconds,
    }
    if category == "bottle":
        other = "none" if result["symmetry"] != "none" else "zinf"
        copy = with_symmetry(data, category, other, out / f"eval_{args.seed}" / f"bottle_{other}")
        m_other = evaluate_to(pred, copy, folder / f"metrics_{other}.json")
        result["levels_" + other] = levels_of(m_other, category)
    return result


def summarise(per: dict) -> dict:
    """The mean over the scored categories per level and figure, the L2 / L0 ratio of the mean
    acc @ pi/6, the confusions summed over the categories and the bottle both ways."""
    scored = {c: r for c, r in per.items() if r["known"]}
    mean: dict = {}
    for lv in LEVELS:
        row: dict = {}
        for k in FIGURES:
            vals = [r["levels"][f"L{lv}"][k] for r in scored.values()]
            vals = [v for v in vals if v is not None and math.isfinite(v)]
            row[k] = sum(vals) / len(vals) if vals else None
        row["categories"] = sum(r["levels"][f"L{lv}"]["n"] > 0 for r in scored.values())
        mean[f"L{lv}"] = row
    l0, l2 = mean["L0"]["acc_pi6"], mean["L2"]["acc_pi6"]
    pairs: dict[str, int] = {}
    matched = 0
    for r in scored.values():
        matched += r["confusions"]["matched"]
        for k, v in r["confusions"]["pairs"].items():
            pairs[k] = pairs.get(k, 0) + v
    confused = sum(pairs.values())
    bottle = None
    if "bottle" in scored:
        b = scored["bottle"]
        other = "none" if b["symmetry"] != "none" else "zinf"
        bottle = {b["symmetry"]: b["levels"], other: b[f"levels_{other}"]}
    return {
        "mean": mean,
        "l2_over_l0": l2 / l0 if l0 and l2 is not None else None,
        "confusions": {"pairs": dict(sorted(pairs.items())), "confused": confused,
                       "matched": matched, "share": confused / matched if matched else None},
        "bottle": bottle,
    }  # fmt: skip


def _f(v, digits: int = 3) -> str:
    return (
        "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"
    )


def table(line: dict) -> str:
    """OUT/table1.md: Table 1's shape (a row per figure and level, a column per category and
    the mean), the confusions and the bottle both ways."""
    cats = line["categories"]
    per, mean = line["per_category"], line["mean"]
    tr = line["trained"]
    if tr is None:
        budget = f"`--checkpoint {line['checkpoint']}`"
    else:
        asked = "" if line["budget_minutes"] is None else f"{line['budget_minutes']:g} min budget, "
        budget = (f"{tr['steps']} steps of {Path(line['train_config']).name} ({asked}"
                  f"{tr['seconds'] / 60:.1f} min taken), {line['train_scenes']} training scenes "
                  "per category")  # fmt: skip
    lines = [
        "# Categories (bench/categories.py)",
        "",
        f"Model: {budget}. Held-out: {line['ladders']} ladders per category (seed "
        f"{line['seed']}, {Path(line['preset']).name}, {line['resolution']}), each target at "
        "L0-L3; a missed target counts as a failure. Mean: over the categories scored.",
        "",
        "| figure | level | " + " | ".join(cats) + " | mean |",
        "| --- | --- |" + " --- |" * (len(cats) + 1),
    ]
    for k, name in [("n", "targets"), *FIGURES.items()]:
        digits = 1 if k == "median_rot_err_deg" else 2 if k == "median_add" else 3
        for lv in LEVELS:
            key = f"L{lv}"
            cells = []
            for c in cats:
                lev = per[c]["levels"]
                v = None if lev is None else lev[key][k]
                cells.append(str(v) if k == "n" and v is not None else _f(v, digits))
            m = mean[key]["categories"] if k == "n" else mean[key][k]
            cells.append(f"{m} categories" if k == "n" else _f(m, digits))
            lines.append(f"| {name} | L{lv} | " + " | ".join(cells) + " |")
    con = line["confusions"]
    share = "-" if con["share"] is None else f"{100 * con['share']:.1f}%"
    pairs = ", ".join(f"{k} {v}" for k, v in con["pairs"].items()) or "none"
    lines += ["", f"L2 / L0 of the mean acc @ pi/6: {_f(line['l2_over_l0'])} (paper: 0.59).", "",
              f"Confusions (an estimate of A matched to a target of B, by B's matching gate or "
              f"on B's pixels): {con['confused']} of {con['matched']} matched estimates "
              f"({share}): {pairs}."]  # fmt: skip
    if line["bottle"]:
        lines += ["", "Bottle scored with each symmetry (acc @ pi/6, acc @ pi/18, median "
                  "rotation error):", "", "| symmetry | " + " | ".join(f"L{lv}" for lv in LEVELS)
                  + " |", "| --- |" + " --- |" * len(LEVELS)]  # fmt: skip
        for sym, lev in line["bottle"].items():
            cells = [f"{_f(lev[f'L{lv}']['acc_pi6'])} / {_f(lev[f'L{lv}']['acc_pi18'])} / "
                     f"{_f(lev[f'L{lv}']['median_rot_err_deg'], 1)}" for lv in LEVELS]  # fmt: skip
            lines.append(f"| {sym} | " + " | ".join(cells) + " |")
    unknown = [c for c in cats if not per[c]["known"]]
    if unknown:
        lines += ["", f"Not scored (the model has no mesh of them): {', '.join(unknown)}."]
    return "\n".join(lines) + "\n"


def figure(line: dict, path: Path) -> None:
    """OUT/table1.png: acc @ pi/6 per category (and the mean), a bar per level."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [*line["categories"], "mean"]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.75 * len(names) + 1.5), 3.4))
    width = 0.8 / len(LEVELS)
    for i, lv in enumerate(LEVELS):
        ys = []
        for c in line["categories"]:
            lev = line["per_category"][c]["levels"]
            ys.append(None if lev is None else lev[f"L{lv}"]["acc_pi6"])
        ys.append(line["mean"][f"L{lv}"]["acc_pi6"])
        x = np.arange(len(names)) + (i - (len(LEVELS) - 1) / 2) * width
        ax.bar(x, [np.nan if y is None else y for y in ys], width, label=f"L{lv}")
    ax.set_xticks(np.arange(len(names)))
    ax.set_xticklabels(names, rotation=35, ha="right")
    ax.set_ylabel("acc @ pi/6")
    ax.set_ylim(0, 1)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(ncol=len(LEVELS), fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_categories(text: str) -> list[str]:
    """The --categories list; ValueError naming the argument, the unknown names and the known."""
    cats = [c.strip() for c in text.split(",") if c.strip()]
    unknown = [c for c in cats if c not in PASCAL3D_CATEGORIES]
    if not cats or unknown or len(set(cats)) != len(cats):
        raise ValueError(
            f"--categories: expected distinct names of {list(PASCAL3D_CATEGORIES)}, got {text!r}"
            + (f" (unknown: {unknown})" if unknown else "")
        )
    return cats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="folder of the scenes, the model, the scores and the table")
    ap.add_argument("--checkpoint", help="score this model instead of training one")
    ap.add_argument("--categories", default=",".join(PASCAL3D_CATEGORIES))
    ap.add_argument("--minutes", type=float, default=90.0, help="training budget (default 90)")
    ap.add_argument("--steps", type=int, help="train this many steps instead of the budget's")
    ap.add_argument("--train-scenes", type=int, default=40, help="training scenes per category")
    ap.add_argument("--train-seed", type=int, default=1, help="seed of the training scenes")
    ap.add_argument("--train-config", default=str(ROOT / "configs" / "train" / "cpu.yaml"))
    ap.add_argument("--ladders", type=int, default=10, help="held-out ladders per category")
    ap.add_argument("--seed", type=int, default=600, help="seed of the held-out ladders")
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--infer-config", default=str(ROOT / "configs" / "infer" / "fast.yaml"))
    ap.add_argument("--smoke", action="store_true", help="tiny plumbing run for CI")
    args = ap.parse_args(argv)
    tmp = None
    if args.smoke:
        from testing.presets import TINY_TRAIN

        tmp = Path(tempfile.mkdtemp(prefix="c2f-categories-smoke-"))
        args.out = args.out or str(tmp / "out")
        args.categories, args.train_config, args.steps = "car,bottle", str(TINY_TRAIN), 2
        args.train_scenes, args.ladders = 4, 1
        args.resolution, args.samples, args.workers = "96x72", 1, 1
    try:
        args.categories = parse_categories(args.categories)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.out is None:
        print("--out: required (or --smoke)", file=sys.stderr)
        return 2
    if args.checkpoint is not None and not Path(args.checkpoint).is_file():
        print(f"--checkpoint: {args.checkpoint} not found", file=sys.stderr)
        return 2
    for name in ("ladders", "train_scenes"):
        if getattr(args, name) < 1:
            print(f"--{name.replace('_', '-')}: expected an integer >= 1, got "
                  f"{getattr(args, name)}", file=sys.stderr)  # fmt: skip
            return 2
    if args.steps is not None and args.steps < 1:
        print(f"--steps: expected an integer >= 1, got {args.steps}", file=sys.stderr)
        return 2
    if not args.minutes > 0:
        print(f"--minutes: expected a number > 0, got {args.minutes}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    trained = None
    if args.checkpoint is None:
        print(f"[categories] training scenes of {len(args.categories)} categories",
              file=sys.stderr)  # fmt: skip
        data = render_train(out, args)
        print(f"[categories] training ({args.steps or args.minutes} "
              f"{'steps' if args.steps else 'min'})", file=sys.stderr)  # fmt: skip
        trained = train_model(args, data, out / "model")
        args.checkpoint = str(out / "model" / "run" / "checkpoints" / "last.pt")
    train_seconds = time.perf_counter() - t0
    per = {}
    for i, c in enumerate(args.categories):
        print(f"[categories] {i + 1}/{len(args.categories)} {c}: ladders, infer, eval",
              file=sys.stderr)  # fmt: skip
        per[c] = score_category(c, out, args)
    line = {
        "bench": "categories",
        "checkpoint": args.checkpoint,
        "categories": args.categories,
        "train_config": args.train_config if trained else None,
        "budget_minutes": args.minutes if trained and args.steps is None else None,
        "train_scenes": args.train_scenes if trained else None,
        "trained": trained,
        "preset": str(PRESET.relative_to(ROOT)),
        "seed": args.seed,
        "ladders": args.ladders,
        "resolution": args.resolution,
        "per_category": per,
        **summarise(per),
        "train_stage_seconds": train_seconds,
        "seconds": time.perf_counter() - t0,
    }
    (out / "categories.json").write_text(json.dumps(line, indent=1))
    (out / "table1.md").write_text(table(line))
    figure(line, out / "table1.png")
    print(json.dumps(line))
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)  # the smoke's folder (never a given checkpoint's)
    return 0


if __name__ == "__main__":
    sys.exit(main())
