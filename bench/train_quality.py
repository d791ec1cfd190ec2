"""Training quality at a fixed wall-clock budget: a change to the data, the augmentation or the
model, trained for the same minutes as the default and scored on the same held-out sets.

    python bench/train_quality.py --out OUT [--label NAME] [--train-config configs/train/cpu.yaml]
        [--synth-config configs/synth/demo_train.yaml] [--minutes 15] [--train-scenes 160]
        [--seed 1] [--sets in_domain,all] [--levels 0,2] [--eval-scenes 10] [--eval-seed 300]
        [--infer-config configs/infer/fast.yaml] [--train-arg --augment.X=Y ...] [--steps N]
    python bench/train_quality.py --smoke    # CI: seconds-sized plumbing run

Stages (each reused when a re-run finds it done, so variants share what they can):

1. the training scenes of --synth-config (`c2f synth`, OUT/train_<config>_<seed>);
2. a speed probe: `c2f train` for PROBE_STEPS steps; its seconds per step (after the first
   PROBE_WARMUP, which include the loader's start) turn --minutes into a step count, so that
   the learning-rate schedule runs to its end within the budget (a run cut off mid-schedule
   would be scored at a high learning rate); `--steps N` skips the probe and trains N steps
   (the count another label's budget bought: a fair side-by-side on a busy machine);
3. the run: `c2f train --max-steps N` (OUT/<label>/run); its wall time is reported beside
   the budget, as is the final validation vertex-correspondence accuracy (metrics.csv);
4. the held-out sets of bench/transfer.py (rendered once under OUT/eval_<seed>, shared by
   every label), scored with `c2f infer` + `c2f eval`.

Prints one JSON line (label, steps, seconds, val_acc, val_acc_near, per set and level acc @
pi/6, mAP, estimates per target, and transfer.py's ratios), writes OUT/<label>/quality.json,
and adds its row to OUT/quality.md, the side-by-side table of every label run into OUT.
Timings depend on what else runs: compare labels run one after another on an idle machine,
and confirm a gain with another --eval-seed (and --seed) before claiming it.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import transfer  # noqa: E402  (bench/transfer.py: the held-out sets and their scoring)

from testing.benchtools import run_c2f  # noqa: E402  (transfer put the repository on the path)

PROBE_STEPS = 24
PROBE_WARMUP = 8


def _metrics_rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def seconds_per_step(run: Path) -> float:
    """Seconds per optimiser step of a run, from metrics.csv's elapsed_s after the warm-up."""
    rows = [r for r in _metrics_rows(run) if r.get("loss")]
    late = [(int(r["step"]), float(r["elapsed_s"])) for r in rows]
    late = [x for x in late if x[0] >= PROBE_WARMUP] or late
    if len(late) < 2:
        raise SystemExit(f"{run}/metrics.csv: too few logged steps to time ({len(late)})")
    (s0, t0), (s1, t1) = late[0], late[-1]
    return (t1 - t0) / (s1 - s0)


def final_validation(run: Path) -> dict[str, float | None]:
    """The last validation row of a run's metrics.csv: val_acc, val_acc_near."""
    rows = [r for r in _metrics_rows(run) if r.get("val_acc")]
    if not rows:
        return {"val_acc": None, "val_acc_near": None}
    return {"val_acc": float(rows[-1]["val_acc"]), "val_acc_near": float(rows[-1]["val_acc_near"])}


def train_data(args, out: Path) -> Path:
    """The training scenes (rendered, or resumed by `c2f synth`)."""
    data = out / f"train_{Path(args.synth_config).stem}_{args.seed}"
    run_c2f("synth", "--config", args.synth_config, "--out", str(data), "--scenes",
         str(args.train_scenes), "--seed", str(args.seed), "--resolution", args.resolution,
         "--samples", str(args.samples), "--workers", str(args.workers), "--quiet")  # fmt: skip
    return data


def train(args, data: Path, folder: Path) -> dict:
    """Probe the speed, then train for the budget: a 24-step probe's seconds per step turn
    args.minutes into steps (args.steps N instead); the finished run of a previous call with
    the same steps is reused, and a run a kill interrupted is continued from its last
    checkpoint (`c2f train --resume`). args: train_config, steps, minutes and optionally
    train_arg (extra `c2f train` arguments). {steps, seconds (of this call's training),
    resumed, seconds_per_step, val_acc, val_acc_near}."""
    common = ["--config", args.train_config, "--data", str(data), "--no-progress",
              "--log_every", "4", *getattr(args, "train_arg", [])]  # fmt: skip
    sps = None
    if args.steps is not None:
        steps = args.steps
    else:
        probe = folder / "probe"
        if not (probe / "metrics.csv").is_file():
            shutil.rmtree(probe, ignore_errors=True)  # a probe a kill interrupted
            run_c2f("train", *common, "--out", str(probe), "--max-steps", str(PROBE_STEPS),
                    "--val_every", "0")  # fmt: skip
        sps = seconds_per_step(probe)
        steps = max(PROBE_STEPS, int(args.minutes * 60 / sps))
    run, record = folder / "run", folder / "train.json"
    if record.is_file() and json.loads(record.read_text()).get("steps") == steps:
        return json.loads(record.read_text()) | final_validation(run)
    resume = (run / "checkpoints" / "last.pt").is_file()
    t0 = time.perf_counter()
    run_c2f("train", *common, "--out", str(run), "--max-steps", str(steps),
            *(["--resume"] if resume else []))  # fmt: skip
    done = {"steps": steps, "seconds": time.perf_counter() - t0, "resumed": resume,
            "seconds_per_step": sps}  # fmt: skip
    record.write_text(json.dumps(done))
    return done | final_validation(run)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="folder of the data, the runs and the table")
    ap.add_argument("--label", default="default", help="the variant's name (its folder, its row)")
    ap.add_argument("--train-config", default=str(ROOT / "configs" / "train" / "cpu.yaml"))
    ap.add_argument("--synth-config", default=str(ROOT / "configs" / "synth" / "demo_train.yaml"))
    ap.add_argument(
        "--train-arg",
        action="append",
        default=[],
        help="extra `c2f train` argument, e.g. --train-arg=--augment.erase_p=0.4",
    )
    ap.add_argument("--minutes", type=float, default=15.0, help="training budget (default 15)")
    ap.add_argument(
        "--steps",
        type=int,
        help="train this many steps instead of probing the speed (a side-by-side "
        "at the steps another label's budget bought, when the machine is busy)",
    )
    ap.add_argument("--train-scenes", type=int, default=160)
    ap.add_argument("--seed", type=int, default=1, help="seed of the training scenes")
    ap.add_argument("--sets", default="in_domain,all", help="held-out sets of bench/transfer.py")
    ap.add_argument("--levels", default="0,2")
    ap.add_argument("--eval-scenes", type=int, default=10, help="scenes per set and level")
    ap.add_argument("--eval-seed", type=int, default=300)
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--infer-config", default=str(ROOT / "configs" / "infer" / "fast.yaml"))
    ap.add_argument("--smoke", action="store_true", help="tiny plumbing run for CI")
    args = ap.parse_args(argv)
    if args.smoke:
        import tempfile

        sys.path.insert(0, str(ROOT))
        from testing.presets import TINY_TRAIN

        args.out = args.out or tempfile.mkdtemp(prefix="c2f-train-quality-smoke-")
        args.train_config, args.synth_config = (
            str(TINY_TRAIN),
            str(ROOT / "configs" / "synth" / "tiny.yaml"),
        )
        args.minutes, args.train_scenes, args.eval_scenes = 0.05, 2, 1
        args.sets, args.levels, args.resolution, args.samples, args.workers = (
            "in_domain", "0", "64x48", 1, 1)  # fmt: skip
    if args.out is None:
        print("--out: required (or --smoke)", file=sys.stderr)
        return 2
    if args.steps is not None and args.steps < 1:
        print(f"--steps: expected an integer >= 1, got {args.steps}", file=sys.stderr)
        return 2
    if not (args.minutes > 0):
        print(f"--minutes: expected a number > 0, got {args.minutes}", file=sys.stderr)
        return 2
    names = [s for s in args.sets.split(",") if s]
    unknown = [s for s in names if s not in transfer.SETS]
    if unknown:
        print(f"--sets: unknown {unknown}; known: {list(transfer.SETS)}", file=sys.stderr)
        return 2
    try:
        levels = [int(x) for x in args.levels.split(",")]
    except ValueError:
        print(f"--levels: expected comma-separated integers, got {args.levels!r}", file=sys.stderr)
        return 2
    out = Path(args.out)
    folder = out / args.label
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print(f"[train_quality] {args.label}: training scenes", file=sys.stderr)
    data = train_data(args, out)
    print(f"[train_quality] {args.label}: training for {args.minutes} min", file=sys.stderr)
    trained = train(args, data, folder)
    ckpt = folder / "run" / "checkpoints" / "last.pt"
    ev = SimpleNamespace(levels=levels, scenes=args.eval_scenes, seed=args.eval_seed,
                         resolution=args.resolution, samples=args.samples, workers=args.workers,
                         checkpoint=str(ckpt), infer_config=args.infer_config)  # fmt: skip
    eval_root = out / f"eval_{args.eval_seed}"
    results = {}
    for name in names:
        print(f"[train_quality] {args.label}: held-out set {name}", file=sys.stderr)
        results[name] = transfer.score(name, transfer.render(name, eval_root, ev), folder, ev)
    line = {
        "bench": "train_quality",
        "label": args.label,
        "train_config": args.train_config,
        "synth_config": args.synth_config,
        "train_args": args.train_arg,
        "budget_minutes": args.minutes,
        **trained,
        "eval_seed": args.eval_seed,
        "sets": results,
        **transfer.summary(results),
        "seconds_total": time.perf_counter() - t0,
    }
    (folder / "quality.json").write_text(json.dumps(line, indent=1))
    (out / "quality.md").write_text(quality_table(out, names, levels) + "\n")
    print(json.dumps(line))
    if args.smoke:
        import shutil

        shutil.rmtree(out, ignore_errors=True)
    return 0


def quality_table(out: Path, names: list[str], levels: list[int]) -> str:
    """Markdown: one row per label run into `out` (its quality.json), side by side."""
    head = ["label", "steps", "train s", "val acc (near)"]
    head += [f"{n} L{lv}" for n in names for lv in levels] + [f"{n} mAP" for n in names]
    head += ["estimates / target (in domain)"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]

    def f(x):
        return "-" if x is None else f"{x:.3f}"

    for path in sorted(out.glob("*/quality.json")):
        q = json.loads(path.read_text())
        sets = q["sets"]
        cells = [q["label"], str(q["steps"]), f"{q['seconds']:.0f}",
                 f"{f(q['val_acc'])} ({f(q['val_acc_near'])})"]  # fmt: skip
        for n in names:
            for lv in levels:
                level = sets.get(n, {}).get("per_level", {}).get(f"L{lv}", {})
                cells.append(f(level.get("acc_pi6")))
        cells += [f(sets.get(n, {}).get("map")) for n in names]
        first = sets.get("in_domain") or next(iter(sets.values()), {})
        cells.append(f(first.get("estimates_per_target")))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
