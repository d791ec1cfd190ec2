"""Benchmark of training: images per second for configs/train/cpu.yaml, cpu_diverse.yaml (the
demo's recipe) and paper.yaml on this machine, with each step's time by part (data wait,
forward, loss, backward, memory update, optimiser: train.loop's metrics.csv columns), and
(with --data) the vertex-correspondence accuracy reached by cpu.yaml in a given
number of minutes. Prints one JSON line.

    python bench/train_speed.py [--smoke] [--data DIR] [--minutes M] [--out RUN]
                                [--device cpu|cuda] [--skip-paper] [--steps N]

Speed: a toy rendered dataset (testing.toydata, 240 x 320 images) unless --data is given; the
first steps (worker start, texture decoding) are excluded; images/s is the mean of the logged
windows after them. paper.yaml on a CPU is measured with accumulate 1 (the throughput per
image does not depend on it) and random ResNet-50 weights (ImageNet weights are not on disk
here; the speed is the same). Accuracy: cpu.yaml trained on --data (its own max_steps, or
chosen from the measured speed to fill --minutes), validated on the data's val split (or
held-out images) eight times: the curve gives the accuracy against minutes of training.
--smoke: tiny.yaml for a few steps, for CI.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import platform
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

# Before torch loads libgomp: waiting OpenMP threads sleep instead of spinning (see
# train.cli.passive_openmp; spinning makes a shared CPU up to 30x slower).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from testing.toydata import write_toy_dataset  # noqa: E402
from train.config import DataSource, TrainConfig, load_config  # noqa: E402
from train.loop import STEP_PARTS, train  # noqa: E402


def _preset(name: str) -> TrainConfig:
    return load_config(ROOT / "configs" / "train" / f"{name}.yaml")


def measure(cfg: TrainConfig, data: Path, work: Path, steps: int, warmup: int) -> dict:
    """Run `warmup + steps` optimiser steps; images/s over the steps after the warm-up."""
    cfg.data.sources = [DataSource(str(data))]
    cfg.log_every = 1
    cfg.val_every = 0
    cfg.checkpoint_every = 0
    cfg.data.val_max_images = 1
    cfg.optim.max_steps = max(cfg.optim.max_steps, warmup + steps)
    run = work / "speed"
    shutil.rmtree(run, ignore_errors=True)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):  # the loop's log lines: stdout is the JSON
        train(cfg, run, stop_at_step=warmup + steps, progress=False)
    wall = time.perf_counter() - t0
    with open(run / "metrics.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["loss"] and int(r["step"]) > warmup]
    images = cfg.optim.batch_size * cfg.optim.accumulate
    per_step = [images / float(r["images_per_s"]) for r in rows]
    s_per_step = sum(per_step) / len(per_step)
    parts = {k: round(sum(float(r[f"ms_{k}"]) for r in rows) / len(rows), 1) for k in STEP_PARTS}
    return {
        # Five significant figures each, so images_per_s == images / s_per_step holds to
        # 1e-4 however short a step is (three decimals of a 0.18 s step were 0.3% off).
        "images_per_s": float(f"{images / s_per_step:.5g}"),
        "s_per_step": float(f"{s_per_step:.5g}"),
        "batch_size": cfg.optim.batch_size,
        "accumulate": cfg.optim.accumulate,
        "image_size": cfg.data.image_size,
        "backbone": cfg.model.backbone,
        "workers": cfg.data.workers,
        "steps_timed": len(rows),
        "wall_s": round(wall, 1),
        # ms per step by part (train.loop STEP_PARTS; data = waiting for the loader worker)
        "parts_ms": parts,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny.yaml, a few steps (CI)")
    ap.add_argument("--data", help="dataset for the accuracy run (and the speed runs)")
    ap.add_argument(
        "--minutes",
        type=float,
        default=0.0,
        help="fit the accuracy run into this many minutes (max_steps from the measured "
        "speed); default: cpu.yaml's own max_steps",
    )
    ap.add_argument("--out", help="keep the accuracy run's folder here (model for infer)")
    ap.add_argument("--device", default="cpu", help="cpu | cuda")
    ap.add_argument("--skip-paper", action="store_true", help="do not time paper.yaml")
    ap.add_argument("--steps", type=int, default=12, help="timed steps per config")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    result: dict = {
        "bench": "train_speed",
        "machine": {
            "cpu_count": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "device": args.device,
            "gpu": torch.cuda.get_device_name(0) if args.device.startswith("cuda") else None,
            "python": platform.python_version(),
            "torch": str(torch.__version__),
        },
    }
    with tempfile.TemporaryDirectory(prefix="c2f-bench-") as tmp:
        work = Path(tmp)
        if args.smoke:
            data = write_toy_dataset(work / "toy", n_images=8, image_size=(96, 128), seed=1)
            cfg = _preset("tiny")
            cfg.device = args.device
            result["tiny_yaml"] = measure(cfg, data, work, steps=3, warmup=1)
            print(json.dumps(result))
            return 0
        if args.data:
            data = Path(args.data)
        else:
            data = write_toy_dataset(work / "toy", n_images=64, image_size=(240, 320), seed=1)
        cfg = _preset("cpu")
        cfg.device = args.device
        result["cpu_yaml"] = measure(cfg, data, work, steps=args.steps, warmup=8)
        # the demo's recipe (c2f demo trains it): a frozen encoder, the transfer augmentations
        cfg = _preset("cpu_diverse")
        cfg.device = args.device
        result["cpu_diverse_yaml"] = measure(cfg, data, work, steps=args.steps, warmup=8)
        if not args.skip_paper:
            cfg = _preset("paper")
            cfg.device = args.device
            cfg.model.pretrained = "none"
            if args.device == "cpu":
                cfg.optim.accumulate = 1
                cfg.data.workers = min(cfg.data.workers, 2)
            result["paper_yaml"] = measure(cfg, data, work, steps=max(2, args.steps // 4), warmup=1)
        if args.data:
            cfg = _preset("cpu")
            cfg.device = args.device
            cfg.data.sources = [DataSource(str(data))]
            if args.minutes:
                ips = result["cpu_yaml"]["images_per_s"]
                cfg.optim.max_steps = max(10, int(ips * args.minutes * 60 / cfg.optim.batch_size))
            steps = cfg.optim.max_steps
            cfg.val_every = max(1, steps // 8)
            cfg.checkpoint_every = max(1, steps // 4)
            run = Path(args.out) if args.out else work / "accuracy"
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(sys.stderr):
                res = train(cfg, run, progress=False)
            with open(run / "metrics.csv", newline="") as f:
                curve = [
                    {
                        "step": int(r["step"]),
                        "minutes": round(float(r["elapsed_s"]) / 60, 2),
                        "acc": round(float(r["val_acc"]), 4),
                        "acc_near": round(float(r["val_acc_near"]), 4),
                    }
                    for r in csv.DictReader(f)
                    if r["val_acc"]
                ]
            result["cpu_yaml_accuracy"] = {
                "data": str(data),
                "minutes_budget": args.minutes or None,
                "steps": steps,
                "wall_s": round(time.perf_counter() - t0, 1),
                "val_acc": round(res.val.get("acc", float("nan")), 4),
                "val_acc_near": round(res.val.get("acc_near", float("nan")), 4),
                "val_vertices": int(res.val.get("n_vertices", 0)),
                "val_images": int(res.val.get("n_images", 0)),
                "curve": curve,
                "checkpoint": str(res.checkpoint) if args.out else None,
            }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
