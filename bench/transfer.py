"""Transfer benchmark: a checkpoint's accuracy on its own kind of renders (in domain) beside test
sets that each change ONE factor training never sees (out of domain), per occlusion level.

Sets (configs/synth/): `in_domain` = demo_test.yaml (the demo's held-out scenes), and one
`transfer_<factor>.yaml` per factor: shapes (car families not in training), plain
(single-colour bodies, no part colours), texture (textured bodies), backdrop (real photos
behind the scene that no training preset uses), light (strength and colour temperature outside
the training ranges), roll (in-plane camera roll); and `all`, every factor at once. Each set
is rendered with one `c2f synth` call for all its levels (resumable: a re-run reuses finished
scenes) and scored with `c2f infer` + `c2f eval`. Confirm a gain on a fresh `--seed` before
claiming it.

Prints one JSON line: per set and level acc @ pi/6, n and mAP, estimates per target, and
`ood_over_id_L0` (the mean single-factor L0 accuracy over the in-domain L0 accuracy) and
`all_over_id_L0` (the same for `all`); writes OUT/transfer.md (a table) and OUT/transfer.json.

    python bench/transfer.py --checkpoint RUN/checkpoints/last.pt --out OUT
        [--sets in_domain,shapes,...] [--levels 0,2] [--scenes 10] [--seed 300]
        [--resolution 320x240] [--samples 8] [--infer-config configs/infer/fast.yaml]
    python bench/transfer.py --smoke    # CI: a 2-step toy model, two sets, one tiny scene each
    python bench/transfer.py --smoke --checkpoint C   # the same with the model C
"""

from __future__ import annotations

import argparse
import json
import sys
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

#: set name -> synth preset (configs/synth/)
SETS = {
    "in_domain": "demo_test.yaml",
    "shapes": "transfer_shapes.yaml",
    "plain": "transfer_plain.yaml",
    "texture": "transfer_texture.yaml",
    "backdrop": "transfer_backdrop.yaml",
    "light": "transfer_light.yaml",
    "roll": "transfer_roll.yaml",
    "all": "transfer_all.yaml",  # every factor above at once (not counted in ood_L0_mean)
}


def render(name: str, out: Path, args) -> Path:
    """The set's dataset, one split per level (test_L<level>), rendered or resumed.

    One `c2f synth` call renders every level's split (`--occlusion-level 0,2 --split
    test_L{level}`: the same files as one call per level, with one pool of Blender workers
    started once per set instead of once per level and set)."""
    data = out / name
    preset = str(ROOT / "configs" / "synth" / SETS[name])
    run_c2f("synth", "--config", preset, "--out", str(data),
            "--scenes", str(args.scenes), "--seed", str(args.seed), "--split", "test_L{level}",
            "--occlusion-level", ",".join(str(lv) for lv in args.levels),
            "--resolution", args.resolution, "--samples", str(args.samples),
            "--workers", str(args.workers), "--quiet")  # fmt: skip
    return data


def score(name: str, data: Path, out: Path, args) -> dict:
    """`c2f infer` + `c2f eval` on one set: per-level figures and the estimate count."""
    pred, metrics = out / f"{name}_pred.json", out / f"{name}_metrics.json"
    t0 = time.perf_counter()
    run_c2f("infer", "--checkpoint", args.checkpoint, "--input", str(data), "--out", str(pred),
            "--config", args.infer_config, "--quiet")  # fmt: skip
    seconds = time.perf_counter() - t0
    m = evaluate_to(pred, data, metrics)
    images = json.loads(pred.read_text())["images"]
    estimates = sum(len(im["objects"]) for im in images)
    targets = m["overall"]["n"]
    return {
        "per_level": {
            f"L{lv}": {"acc_pi6": s.get("acc_pi6"), "n": s.get("n")}
            for lv, s in sorted(m["per_level"].items())
        },
        "acc_pi6": m["overall"].get("acc_pi6"),
        "map": m["overall"].get("map"),
        "images": len(images),
        "estimates_per_target": estimates / targets if targets else None,
        "infer_seconds": seconds,
    }


def summary(results: dict) -> dict:
    """The headline ratio: mean out-of-domain L0 accuracy over the in-domain L0 accuracy."""

    def l0(r):
        return r["per_level"].get("L0", {}).get("acc_pi6")

    single = [name for name in results if name not in ("in_domain", "all")]
    ood = [l0(results[name]) for name in single if l0(results[name]) is not None]
    id_l0 = l0(results["in_domain"]) if "in_domain" in results else None
    mean_ood = sum(ood) / len(ood) if ood else None
    ratio = mean_ood / id_l0 if mean_ood is not None and id_l0 else None
    all_l0 = l0(results["all"]) if "all" in results else None
    return {"in_domain_L0": id_l0, "ood_L0_mean": mean_ood, "ood_over_id_L0": ratio,
            "all_over_id_L0": all_l0 / id_l0 if all_l0 is not None and id_l0 else None}  # fmt: skip


def table(results: dict, levels: list[int]) -> str:
    """Markdown: one row per set, acc @ pi/6 per level (n), overall, mAP, estimates/target."""
    head = ["set"] + [f"L{lv}" for lv in levels] + ["overall", "mAP", "estimates / target"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]

    def f(x):
        return "-" if x is None else f"{x:.3f}"

    for name, r in results.items():
        cells = [name]
        for lv in levels:
            s = r["per_level"].get(f"L{lv}", {})
            cells.append(f"{f(s.get('acc_pi6'))} ({s.get('n', 0)})")
        cells += [f(r["acc_pi6"]), f(r["map"]), f(r["estimates_per_target"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="the model (required unless --smoke)")
    ap.add_argument("--out", help="folder for the rendered sets and the results")
    ap.add_argument("--smoke", action="store_true", help="tiny plumbing run for CI")
    ap.add_argument("--sets", default=",".join(SETS), help=f"comma-separated of {list(SETS)}")
    ap.add_argument("--levels", default="0,2", help="occlusion levels (default 0,2)")
    ap.add_argument("--scenes", type=int, default=10, help="scenes per set and level")
    ap.add_argument("--seed", type=int, default=300, help="base seed of every set")
    ap.add_argument("--resolution", default="320x240")
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--infer-config", default=str(ROOT / "configs" / "infer" / "fast.yaml"))
    args = ap.parse_args(argv)
    if args.smoke:
        import tempfile

        tmp = Path(tempfile.mkdtemp(prefix="c2f-transfer-smoke-"))
        args.out = args.out or str(tmp / "out")
        # a given --checkpoint is scored instead of the 2-step toy model (the tests share one)
        args.checkpoint = args.checkpoint or smoke_checkpoint(tmp)
        args.sets, args.levels, args.scenes = "in_domain,roll", "0", 1
        args.resolution, args.samples, args.workers = "64x48", 1, 1
    problem = check_checkpoint_and_out(args.checkpoint, args.out)
    if problem:
        print(problem, file=sys.stderr)
        return 2
    names = [s for s in args.sets.split(",") if s]
    unknown = [s for s in names if s not in SETS]
    if unknown:
        print(f"--sets: unknown {unknown}; known: {list(SETS)}", file=sys.stderr)
        return 2
    try:
        args.levels = [int(x) for x in args.levels.split(",")]
    except ValueError:
        print(f"--levels: expected comma-separated integers, got {args.levels!r}", file=sys.stderr)
        return 2
    if len(set(args.levels)) != len(args.levels):  # one c2f synth call takes distinct levels
        print(f"--levels: expected distinct levels, got {args.levels}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    t0 = time.perf_counter()
    for i, name in enumerate(names):
        print(f"[transfer] {i + 1}/{len(names)} {name}: render + infer", file=sys.stderr)
        results[name] = score(name, render(name, out, args), out, args)
    line = {
        "bench": "transfer",
        "checkpoint": args.checkpoint,
        "seed": args.seed,
        "scenes_per_level": args.scenes,
        "levels": args.levels,
        "sets": results,
        **summary(results),
        "seconds": time.perf_counter() - t0,
    }
    (out / "transfer.json").write_text(json.dumps(line, indent=1))
    (out / "transfer.md").write_text(table(results, args.levels) + "\n")
    print(json.dumps(line))
    if args.smoke:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)  # the smoke's folder (never a given checkpoint's)
    return 0


if __name__ == "__main__":
    sys.exit(main())
