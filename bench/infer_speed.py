"""Benchmark of inference: feature extraction (cpu.yaml's EfficientNet-Lite0 network on a
320 x 448 image), the coarse stage, and the fine stage per object for 1 and 3 objects per image,
with proposals refined one by one vs batched, and the whole estimator (infer.estimate: both
proposal rounds, refinement, flip check, pixel competition, second round) with the default
config on the 3-object map, and without its flip check, measured in the same run. Prints one
JSON line: wall seconds, and CPU seconds (`*_cpu_s*`, time.process_time) of the fine stage and
the estimator, the figures that mean something on a machine shared with other jobs.

The feature maps of the coarse and fine timings are synthetic (rendered vertex features at
known poses, testing.features) so that the figures need no trained checkpoint; the network's
timing does not depend on its weights.

    python bench/infer_speed.py [--repeats 3] [--smoke]

`--images DATASET` times `c2f infer` itself on real images instead (issue #26's per-image
figure): two runs of the same command, with `--max-images 1` and with `--max-images N`, so that
the process start, the model load and the coarse cache count once; prints one JSON line
(`bench: infer_speed_images`): `s_per_image` = (wall N - wall 1) / (N - 1), the same in CPU
seconds (user + sys of the child, RUSAGE_CHILDREN), and `s_per_image_with_start` = wall N / N.

    python bench/infer_speed.py --images DATASET [--checkpoint C] [--max-images 40]
        [--config configs/infer/fast.yaml]      # C: default the shipped model
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from infer.coarse import GridScorer, propose
from infer.config import CoarseConfig, EstimateConfig, GridConfig, InferConfig, RefineConfig
from infer.estimate import CategoryModel, estimate
from infer.grid import build_cache
from infer.refine import ImageScores, refine
from posecore import pascal3d
from posecore.cuboid import make_cuboid
from posecore.pascal3d import Viewpoint
from testing.benchtools import run_c2f
from testing.features import smooth_vertex_features, synthetic_feature_map

#: CPU seconds (time.process_time: all threads of this process) of the last median_time call
LAST_CPU: list[float] = [0.0]


def median_time(fn, repeats: int) -> float:
    """The median wall time of `repeats` calls; their median CPU time goes to LAST_CPU[0] (the
    figure to compare on a machine shared with other jobs)."""
    times, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    LAST_CPU[0] = float(np.median(cpu))
    return float(np.median(times))


def _timed_infer(args, n: int, out: Path) -> tuple[float, float]:
    """(wall s, CPU s of the child) of one `c2f infer` of the first n images of args.images
    (testing.benchtools.run_c2f: run in the repository root, so the paths are made absolute)."""
    cmd = ["infer", "--input", str(Path(args.images).resolve()), "--out", str(out),
           "--config", str(Path(args.config).resolve()), "--max-images", str(n),
           "--quiet"]  # fmt: skip
    if args.checkpoint:
        cmd += ["--checkpoint", str(Path(args.checkpoint).resolve())]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    run_c2f(*cmd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def images_main(args) -> None:
    """The `--images` mode (module docstring)."""
    if args.max_images < 2:
        raise SystemExit(f"--max-images: expected an integer >= 2, got {args.max_images}")
    with tempfile.TemporaryDirectory(prefix="c2f-infer-speed-") as tmp:
        one = _timed_infer(args, 1, Path(tmp) / "one.json")
        many = _timed_infer(args, args.max_images, Path(tmp) / "many.json")
        with open(Path(tmp) / "many.json") as f:
            n = len(json.load(f)["images"])
    if n < 2:
        raise SystemExit(f"--images: expected a dataset of >= 2 images, got {n} from {args.images}")
    out = {"bench": "infer_speed_images", "machine": platform.machine(), "cpus": os.cpu_count(),
           "date": time.strftime("%Y-%m-%d"), "images": n, "input": args.images,
           "checkpoint": args.checkpoint or "shipped", "config": args.config,
           "seconds_1": one[0], "seconds_n": many[0],
           "s_per_image": (many[0] - one[0]) / (n - 1),
           "cpu_s_per_image": (many[1] - one[1]) / (n - 1),
           "s_per_image_with_start": many[0] / n}  # fmt: skip
    print(json.dumps(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--images", help="a dataset: time c2f infer on its images instead")
    ap.add_argument("--checkpoint", help="with --images: the model (default: the shipped one)")
    ap.add_argument("--max-images", type=int, default=40, help="with --images: N (>= 2)")
    ap.add_argument("--config", default=str(Path(__file__).resolve().parents[1] / "configs"
                                            / "infer" / "fast.yaml"))  # fmt: skip
    args = ap.parse_args()
    if args.images:
        images_main(args)
        return
    reps = 1 if args.smoke else args.repeats
    torch.set_num_threads(os.cpu_count() or 1)
    out = {"bench": "infer_speed", "machine": platform.machine(), "cpus": os.cpu_count(),
           "torch_threads": torch.get_num_threads(), "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    from train.backbones import build_feature_net

    net = build_feature_net("efficientnet_lite0", 128, 128, None).eval()
    x = torch.rand(1, 3, 320, 448)
    with torch.no_grad():
        net(net.normalize(x))
        out["features_s"] = median_time(lambda: net(net.normalize(x)), reps)

    H, W = 40, 56
    K = np.array([[375.0, 0, (W - 1) / 2], [0, 375.0, (H - 1) / 2], [0, 0, 1]])
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 1100)
    vf = smooth_vertex_features(mesh.vertices, 128, 0)
    grid, coarse = GridConfig(), CoarseConfig()
    with tempfile.TemporaryDirectory() as cache_dir:
        t0 = time.perf_counter()
        cache = build_cache(mesh, grid, K, W, cache_dir)
        out["coarse_cache_build_s"] = time.perf_counter() - t0
        scorer = GridScorer(cache, (H, W), grid.location_pixels(H, W))
        rng = np.random.default_rng(0)
        vps = [Viewpoint(0.5 + 2.0 * k, 0.3, 0.0, 22.0 + 4 * k, 14.0 + 13 * k, 20.0, 375.0)
               for k in range(3)]  # fmt: skip
        poses = [pascal3d.to_cam_from_obj(vp, K) for vp in vps]
        fmap, clutter, _, _ = synthetic_feature_map(mesh, vf, poses, K, (H, W), rng, 0.06, 0.0)
        out["coarse_s"] = median_time(
            lambda: propose(fmap, vf, clutter, cache, K, coarse, grid, scorer=scorer), reps
        )
        out["coarse_grid"] = [
            grid.azimuths,
            grid.elevations,
            grid.thetas,
            *grid.locations,
            grid.distances,
        ]
        scores = ImageScores.compute(fmap, vf, clutter)
        verts, faces = torch.tensor(mesh.vertices).float(), torch.tensor(mesh.faces)
        Kt = torch.tensor(K).float()
        # A fixed number of steps (no early stop) so that per-object figures compare equal work.
        cfg = RefineConfig(steps=100 if args.smoke else 300, patience=10**6)
        for n in (1, 3):
            inits = []
            for T in poses[:n]:
                P = T.copy()
                c, s = math.cos(0.2), math.sin(0.2)
                P[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ T[:3, :3]
                inits.append(P)
            init = torch.tensor(np.stack(inits)).float()
            batched = median_time(
                lambda init=init: refine(scores, verts, faces, Kt, init, cfg), reps
            )

            def one_by_one(init=init, n=n):
                return [refine(scores, verts, faces, Kt, init[i : i + 1], cfg) for i in range(n)]

            single = median_time(one_by_one, reps)
            out[f"fine_batched_s_per_object_{n}obj"] = batched / n
            out[f"fine_batched_cpu_s_per_object_{n}obj"] = LAST_CPU[0] / n
            out[f"fine_one_by_one_s_per_object_{n}obj"] = single / n
        out["fine_steps"] = cfg.steps
        per_obj3 = out["fine_batched_s_per_object_3obj"]
        out["pipeline_s_per_object_3obj"] = (out["features_s"] + out["coarse_s"]) / 3 + per_obj3
        # the whole estimator as `c2f infer` runs it (early stopping on)
        icfg = InferConfig(cache_dir=cache_dir)
        if args.smoke:
            icfg = InferConfig(
                refine=RefineConfig(steps=30, milestones=(15,)),
                estimate=EstimateConfig(second_round_steps=10),
                cache_dir=cache_dir,
            )
        model = CategoryModel("car", mesh, vf, clutter, cache_dir)
        estimate(fmap, K, [model], icfg)  # warm-up: the cache
        out["estimate_s_3obj"] = median_time(lambda: estimate(fmap, K, [model], icfg), reps)
        out["estimate_cpu_s_3obj"] = LAST_CPU[0]
        out["estimate_s_per_object_3obj"] = out["estimate_s_3obj"] / 3
        # the front/back flip check's share: the same estimator without it, in the same run
        no_flip = dataclasses.replace(
            icfg, estimate=dataclasses.replace(icfg.estimate, flip_steps=0)
        )
        out["estimate_s_3obj_no_flip_check"] = median_time(
            lambda: estimate(fmap, K, [model], no_flip), reps
        )
        out["flip_check_time_ratio"] = out["estimate_s_3obj"] / out["estimate_s_3obj_no_flip_check"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
