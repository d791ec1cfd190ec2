"""Ablations of inference on a labelled test set (the paper's Tables 4-6 trends): generative
proposals vs 2D-box initialisation (an oracle detector: the ground truth's visible boxes) per
occlusion level, with vs without multi-object reasoning, and pose-grid sizes. Each variant is
a `c2f infer` + `c2f eval` run; prints one JSON line with the per-level figures.

    python bench/ablation.py --checkpoint RUN/checkpoints/last.pt --data TEST_DATASET
        [--variants generative,boxes,no_multi,...] [--max-images N]

Variants (VARIANTS): generative, boxes, no_multi, paper_confidence (the reference's confidence
rule), margin_objective (the coarse grid ranked by the mean margin alone), training_canvas
(images fitted into the training canvas instead of image_scale),
grid_6x2x2 / grid_12x3x3 / grid_18x6x6 (rotations), loc_3x3x3 / loc_9x9x9 / loc_12x12x12
(locations x distances), each over the base config (default configs/infer/fast.yaml).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

#: variant -> (extra `c2f infer` flags, overrides of the base config's sections)
VARIANTS: dict[str, tuple[list[str], dict]] = {
    "generative": ([], {}),
    "boxes": (["--init", "boxes"], {}),
    "no_multi": (["--no-multi-object"], {}),
    "paper_confidence": ([], {"estimate": {"confidence": "paper"}}),
    "margin_objective": ([], {"coarse": {"objective": "margin"}}),
    "training_canvas": ([], {"image_scale": None}),
    "grid_6x2x2": ([], {"grid": {"azimuths": 6, "elevations": 2, "thetas": 2}}),
    "grid_12x3x3": ([], {"grid": {"azimuths": 12, "elevations": 3, "thetas": 3}}),
    "grid_18x6x6": ([], {"grid": {"azimuths": 18, "elevations": 6, "thetas": 6}}),
    "loc_3x3x3": ([], {"grid": {"locations": [3, 3], "distances": 3}}),
    "loc_9x9x9": ([], {"grid": {"locations": [9, 9], "distances": 9}}),
    "loc_12x12x12": ([], {"grid": {"locations": [12, 12], "distances": 12}}),
}


def run_variant(name: str, args, tmp: Path) -> dict:
    if name not in VARIANTS:
        raise SystemExit(f"--variants: unknown {name!r}; known: {sorted(VARIANTS)}")
    flags, overrides = VARIANTS[name]
    pred, metrics = tmp / f"{name}.json", tmp / f"{name}_metrics.json"
    cmd = [sys.executable, "-m", "c2f", "infer", "--checkpoint", args.checkpoint,
           "--input", args.data, "--out", str(pred), "--quiet", *flags]  # fmt: skip
    if args.max_images:
        cmd += ["--max-images", str(args.max_images)]
    base = yaml.safe_load(Path(args.base_config).read_text()) if args.base_config else {}
    for key, value in overrides.items():
        if isinstance(value, dict):
            base.setdefault(key, {}).update(value)
        else:
            base[key] = value
    cfg = tmp / f"{name}.yaml"
    cfg.write_text(yaml.safe_dump(base))
    cmd += ["--config", str(cfg)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)  # one JSON line out
    seconds = time.perf_counter() - t0
    subprocess.run([sys.executable, "-m", "c2f", "eval", "--pred", str(pred), "--gt", args.data,
                    "--out", str(metrics)], check=True, cwd=ROOT, capture_output=True)  # fmt: skip
    m = json.loads(metrics.read_text())
    keep = ("acc_pi6", "acc_pi18", "median_rot_err_deg", "n")
    return {
        "seconds": seconds,
        "overall": {k: m["overall"].get(k) for k in keep + ("map",)},
        "per_level": {lv: {k: s.get(k) for k in keep} for lv, s in m["per_level"].items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="default: all")
    ap.add_argument("--base-config", default="configs/infer/fast.yaml")
    ap.add_argument("--max-images", type=int)
    args = ap.parse_args()
    out = {"bench": "ablation", "date": time.strftime("%Y-%m-%d"), "data": args.data,
           "base_config": args.base_config, "variants": {}}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.variants.split(","):
            out["variants"][name] = run_variant(name, args, Path(tmp))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
