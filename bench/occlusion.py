"""Occlusion benchmark: a checkpoint's paired occlusion curve on N held-out occlusion ladders.

A ladder (`c2f synth --occlusion-level ladder`) is one scene rendered at every level L0-L3:
the same targets, poses, lights and background, only the occluders differ. Scoring the same
targets at every level removes the scene-to-scene variance that independent per-level splits
carry, so the drop from one level to the next is measured with far more power (docs/results.md,
"How figures are measured").

The bench renders `--ladders` ladders with the synth preset `--preset` (default
configs/synth/demo_test.yaml, the demo's held-out generator) and the seed `--seed` (pass one
you did not tune on), trains nothing, and scores the checkpoint with `c2f infer` + `c2f eval`.
Rendering is resumable: a re-run with the same arguments reuses the finished ladders.

Prints one JSON line (`bench: occlusion`): `levels` (the paired accuracy per level with its 95%
interval, over the targets present at every level), `ratios` (accuracy at L over L0, with the
interval, the paper's robustness figure: 0.82 / 0.59 / 0.34 for L1 / L2 / L3), `drops` (the
paired drops L -> L+1 with their intervals), `map` and `estimates_per_target`. Intervals are
`c2f eval`'s: 95% percentile bootstrap over ladders (infer/evaluate.py). With `--baseline B`,
B is scored on the same ladders (`baseline`) and each model gets `vs_baseline`: per level, over
L1-L3 and over all, its difference from B paired target by target, with the 95% interval over
ladders and the targets only it / only B gets right (`c2f compare`, infer/compare.py): a gain
counts where that interval is above 0. Writes OUT/occlusion.json and OUT/metrics.md.

    python bench/occlusion.py --checkpoint RUN/checkpoints/last.pt --out OUT --seed 500
        [--ladders 40] [--preset configs/synth/demo_test.yaml] [--resolution 320x240]
        [--samples 8] [--workers 2] [--infer-config configs/infer/fast.yaml]
    python bench/occlusion.py --checkpoint S0.pt S1.pt S2.pt --out OUT --seed 930
        # several models (training seeds of one recipe) on the same ladders: one line with
        # each model's figures under "runs" and their mean, min and max under "over_models"
    python bench/occlusion.py --checkpoint S1.pt S2.pt --baseline OLD.pt --out OUT --seed 934
        # each model against a baseline on the same ladders, paired target by target
        # (`c2f compare`): "vs_baseline" per run, and the differences' mean, min and max
    python bench/occlusion.py --smoke    # CI: a 2-step toy model on 2 tiny ladders
    python bench/occlusion.py --smoke --checkpoint C   # the same with the model C
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from infer.evaluate import evaluate_to  # noqa: E402
from testing.benchtools import (  # noqa: E402
    check_checkpoint_and_out,
    run_c2f,
    smoke_checkpoint,
)

SPLIT = "ladder"
#: the level groups of the comparison with a baseline that the bench line keeps
COMPARED = ("0", "1", "2", "3", "1-3", "all")


def render(out: Path, args) -> Path:
    """The ladders' dataset (split `ladder`, one scene per ladder, im_id = level), rendered or
    resumed."""
    data = out / "ladders"
    run_c2f("synth", "--config", str(args.preset), "--out", str(data),
            "--scenes", str(args.ladders),
            "--seed", str(args.seed), "--split", SPLIT, "--occlusion-level", "ladder",
            "--resolution", args.resolution, "--samples", str(args.samples),
            "--workers", str(args.workers), "--quiet")  # fmt: skip
    return data


def figures(metrics: dict, predictions: dict) -> dict:
    """The bench's figures from `c2f eval`'s metrics and `c2f infer`'s predictions."""
    ladder = metrics.get("ladder")
    if ladder is None:
        raise SystemExit("no ladder target was predicted: nothing to score")
    estimates = sum(len(im["objects"]) for im in predictions["images"])
    targets = metrics["overall"]["n"]
    return {
        "levels": ladder["levels"],
        "ratios": ladder.get("ratios", {}),
        "drops": ladder["pairs"],
        "interval": ladder["interval"],
        "acc_pi6": metrics["overall"].get("acc_pi6"),
        "map": metrics["overall"].get("map"),
        "map_per_level": {lv: s.get("map") for lv, s in metrics["per_level"].items()},
        "targets": targets,
        "estimates_per_target": estimates / targets if targets else None,
    }


def score(data: Path, out: Path, checkpoint: str, args) -> dict:
    """`c2f infer` + `c2f eval` of `checkpoint` on the ladders (files in `out`); the figures
    and the inference time."""
    out.mkdir(parents=True, exist_ok=True)
    pred, metrics = out / "predictions.json", out / "metrics.json"
    t0 = time.perf_counter()
    run_c2f("infer", "--checkpoint", checkpoint, "--input", str(data), "--out", str(pred),
            "--config", str(args.infer_config), "--quiet")  # fmt: skip
    seconds = time.perf_counter() - t0
    result = figures(evaluate_to(pred, data, metrics), json.loads(pred.read_text()))
    result["infer_seconds"] = seconds
    result["predictions"] = str(pred)
    return result


def versus(data: Path, baseline: dict, run: dict) -> dict:
    """`c2f compare` of a scored run against the scored baseline on the same ladders: per
    level group (COMPARED), the difference run - baseline in acc @ pi/6 and pi/18 with its
    95% interval over ladders, and the targets only the run / only the baseline gets right."""
    from infer.compare import compare

    levels = compare([(str(data), baseline["predictions"], run["predictions"])])["levels"]
    keys = ("n", "diff_acc_pi6", "ci95_diff_acc_pi6", "b_only_acc_pi6", "a_only_acc_pi6",
            "diff_acc_pi18", "ci95_diff_acc_pi18")  # fmt: skip
    names = {"b_only_acc_pi6": "run_only_acc_pi6", "a_only_acc_pi6": "baseline_only_acc_pi6"}
    return {g: {names.get(k, k): levels[g][k] for k in keys} for g in COMPARED if g in levels}


def over_models(runs: list[dict]) -> dict:
    """Mean, min and max over models (e.g. training seeds) of each per-level accuracy at pi/6,
    each ratio to L0, mAP and estimates per target: {"acc_pi6": {level: {"mean", "min",
    "max", "n_models"}}, "ratio": {...}, "map": {...}, "estimates_per_target": {...}}.
    Models without a figure (None) are left out of its statistics."""

    def stats(values: list) -> dict:
        v = [x for x in values if x is not None]
        if not v:
            return {"mean": None, "min": None, "max": None, "n_models": 0}
        return {"mean": sum(v) / len(v), "min": min(v), "max": max(v), "n_models": len(v)}

    levels = sorted({lv for r in runs for lv in r["levels"]}, key=int)
    ratios = sorted({lv for r in runs for lv in r["ratios"]}, key=int)
    return {
        "acc_pi6": {lv: stats([r["levels"].get(lv, {}).get("acc_pi6") for r in runs])
                    for lv in levels},
        "ratio": {lv: stats([r["ratios"].get(lv, {}).get("acc_pi6") for r in runs])
                  for lv in ratios},
        "map": stats([r["map"] for r in runs]),
        "estimates_per_target": stats([r["estimates_per_target"] for r in runs]),
        **({"diff_vs_baseline_acc_pi6": {
            g: stats([r["vs_baseline"].get(g, {}).get("diff_acc_pi6") for r in runs])
            for g in COMPARED}} if all("vs_baseline" in r for r in runs) else {}),
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--checkpoint", nargs="+", help="the model, or several on the same ladders (or --smoke)"
    )
    ap.add_argument("--baseline", help="a model to compare each --checkpoint with, paired by "
                    "target on the same ladders (c2f compare)")  # fmt: skip
    ap.add_argument("--out", help="folder for the rendered ladders and the results")
    ap.add_argument("--smoke", action="store_true", help="tiny plumbing run for CI")
    ap.add_argument("--ladders", type=int, default=40, help="ladders (scenes) to render")
    ap.add_argument("--seed", type=int, default=500, help="base seed of the ladders")
    ap.add_argument("--preset", default=str(ROOT / "configs" / "synth" / "demo_test.yaml"))
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--infer-config", default=str(ROOT / "configs" / "infer" / "fast.yaml"))
    args = ap.parse_args(argv)
    tmp = None
    if args.smoke:
        tmp = Path(tempfile.mkdtemp(prefix="c2f-occlusion-smoke-"))
        args.out = args.out or str(tmp / "out")
        # a given --checkpoint is scored instead of the 2-step toy model (the tests share one)
        args.checkpoint = args.checkpoint or [smoke_checkpoint(tmp)]
        args.ladders, args.resolution, args.samples, args.workers = 2, "96x72", 1, 1
    for checkpoint in (args.checkpoint or [None]) + ([args.baseline] if args.baseline else []):
        problem = check_checkpoint_and_out(checkpoint, args.out)
        if problem:
            print(problem, file=sys.stderr)
            return 2
    if args.ladders < 1:
        print(f"--ladders: expected an integer >= 1, got {args.ladders}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    print(f"[occlusion] rendering {args.ladders} ladders (seed {args.seed})", file=sys.stderr)
    data = render(out, args)
    render_seconds = time.perf_counter() - t0
    print("[occlusion] infer + eval", file=sys.stderr)
    head = {"bench": "occlusion", "preset": Path(args.preset).name, "seed": args.seed,
            "ladders": args.ladders}  # fmt: skip
    base = None
    if args.baseline:
        base = {"checkpoint": args.baseline, **score(data, out / "baseline", args.baseline, args)}
    if len(args.checkpoint) == 1:
        line = {**head, "checkpoint": args.checkpoint[0],
                **score(data, out, args.checkpoint[0], args)}  # fmt: skip
        if base is not None:
            line.update(baseline=base, vs_baseline=versus(data, base, line))
    else:
        runs = [
            {"checkpoint": c, **score(data, out / f"model{i}", c, args)}
            for i, c in enumerate(args.checkpoint)
        ]
        if base is not None:
            for r in runs:
                r["vs_baseline"] = versus(data, base, r)
        line = {**head, "checkpoints": args.checkpoint, "runs": runs,
                **({"baseline": base} if base is not None else {}),
                "over_models": over_models(runs)}  # fmt: skip
    line.update(render_seconds=render_seconds, seconds=time.perf_counter() - t0)
    (out / "occlusion.json").write_text(json.dumps(line, indent=1))
    print(json.dumps(line))
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
