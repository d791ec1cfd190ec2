"""GPU figures in one run (bench/gpu.sh calls this): the rasterizer, inference CPU vs GPU on the
same images, a short paper.yaml training run, and Cycles GPU vs CPU. Prints one JSON line on
stdout (progress goes to stderr) and writes a Markdown summary.

    python bench/gpu_bench.py [--quick] [--md bench/gpu_results.md] [--train-seconds 120]
                              [--skip-train] [--skip-cycles] [--cycles-scenes 3]

Sections (each a key of the JSON line; a section that fails is reported there, the others
still run):

- rasterizer: bench/rasterizer.py on the CPU and, when present, on CUDA (forward + backward
  per pose; batch 8 and 1 at 40 x 56, batch 8 at 80 x 112).
- inference: configs/infer/default.yaml (the paper's grid, 300 + 100 refinement steps) on the
  same synthetic scenes (1 to 3 objects, feature maps of a 320 x 448 image at stride 8 from
  testing.features, known poses) on each device: seconds per image and per object of the
  estimator, its rotation errors, the CPU/GPU agreement; the backbones of cpu.yaml
  (EfficientNet-Lite0) and paper.yaml (ResNet-50) on 320 x 448 images at batch 1 (and batch 8
  on a GPU), float32 and bf16 autocast; and the whole pipeline per image and per object.
- train: paper.yaml (random init: ImageNet weights are not on a bare machine) on a rendered
  toy set for --train-seconds: images/s after the first steps, vertex-correspondence
  accuracy on held-out images at the end, and whether the checkpoint loads on the CPU.
- cycles: seconds per scene of Cycles at 640 x 480, 64 samples, no denoising, on the CPU and
  the GPU (OptiX, else CUDA), a studio template with a few objects, in a child process;
  skipped with a message when bpy does not import.

Without a CUDA device only the CPU half runs, at small sizes, and the JSON says so
(`cuda: false`, `note`). --quick (or C2F_BENCH_QUICK=1): small sizes everywhere (seconds on
a CPU; the test suite's smoke run). Under 8 minutes on one H100 in full.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def log(msg: str) -> None:
    print(f"gpu_bench: {msg}", file=sys.stderr, flush=True)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def run_json(cmd: list[str], timeout: float) -> dict:
    """Run a bench script; its last JSON line."""
    res = subprocess.run([sys.executable, *cmd], cwd=ROOT, capture_output=True, text=True,
                         timeout=timeout)  # fmt: skip
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        raise RuntimeError(f"{' '.join(cmd)} failed ({res.returncode}): {res.stderr[-1500:]}")
    return json.loads(lines[-1])


# --------------------------------------------------------------------------- rasterizer


def bench_rasterizer(devices: list[torch.device], quick: bool) -> dict:
    out = {}
    for dev in devices:
        args = ["bench/rasterizer.py", "--device", dev.type]
        if quick:
            args.append("--smoke")
        else:
            args += ["--repeats", "20" if dev.type == "cuda" else "5"]
        log(f"rasterizer on {dev.type}")
        r = run_json(args, timeout=300)
        out[dev.type] = {k: r[k] for k in r if k.endswith(("40x56", "80x112", "reference"))}
    if "cuda" in out:
        cpu, gpu = out["cpu"], out["cuda"]
        out["cuda_speedup_b8_40x56"] = (
            cpu["fast_ms_per_pose_b8_40x56"] / gpu["fast_ms_per_pose_b8_40x56"]
        )
    return out


# --------------------------------------------------------------------------- inference


def synthetic_scenes(n_images: int, seed: int = 0):
    """(feature map (C, H, W), clutter (C,), K (3, 3), ground-truth poses) per image: 1, 2, 3,
    1, 2, 3 ... objects side by side on a 40 x 56 map (a 320 x 448 image at stride 8), one
    mesh; plus (mesh, vertex features)."""
    from posecore import pascal3d
    from posecore.cuboid import make_cuboid
    from posecore.pascal3d import Viewpoint
    from testing.features import smooth_vertex_features, synthetic_feature_map

    H, W = 40, 56
    f = 3000.0 / 8
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]])
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 1100)
    vf = smooth_vertex_features(mesh.vertices, 128, seed)
    rng = np.random.default_rng(seed)
    scenes = []
    for i in range(n_images):
        n = i % 3 + 1
        vps = []
        for k in range(n):
            px = (k + 0.5) * W / n + rng.uniform(-2, 2)
            d = rng.uniform(24, 34) * (1.3 if n > 2 else 1.0)
            vps.append(Viewpoint(rng.uniform(0, 2 * math.pi), rng.uniform(0.05, 0.5),
                                 rng.uniform(-0.15, 0.15), d, px,
                                 (H - 1) / 2 + rng.uniform(-3, 3), f))  # fmt: skip
        gts = [pascal3d.to_cam_from_obj(vp, K) for vp in vps]
        fmap, clutter, _, _ = synthetic_feature_map(mesh, vf, gts, K, (H, W), rng, 0.06, 0.0)
        scenes.append((fmap, clutter, K, gts))
    return scenes, mesh, vf


def _rotation_errors_deg(ests, gts) -> list[float]:
    """Per ground truth: the rotation error of the nearest estimate (by translation), or 180."""
    from posecore import metrics

    errs = []
    for g in gts:
        if not ests:
            errs.append(180.0)
            continue
        b = min(ests, key=lambda e: float(np.linalg.norm(e.cam_from_obj[:3, 3] - g[:3, 3])))
        errs.append(math.degrees(float(metrics.rotation_error(b.cam_from_obj[:3, :3], g[:3, :3]))))
    return errs


def bench_estimator(devices: list[torch.device], quick: bool, cache_dir: Path) -> dict:
    from infer.config import load_infer_config
    from infer.estimate import CategoryModel, estimate

    cfg = load_infer_config(ROOT / "configs" / "infer" / "default.yaml")
    cfg = replace(cfg, cache_dir=str(cache_dir))
    if quick:  # the paper's grid, a short refinement
        cfg = replace(cfg, refine=replace(cfg.refine, steps=20, milestones=(10,)),
                      estimate=replace(cfg.estimate, second_round_steps=5))  # fmt: skip
    scenes, mesh, vf = synthetic_scenes(2 if quick else 6)
    n_objects = sum(len(s[3]) for s in scenes)
    out: dict = {"config": "configs/infer/default.yaml" + (" (quick: 20 + 5 steps)" * quick),
                 "images": len(scenes), "objects": n_objects, "map": [40, 56]}  # fmt: skip
    results = {}
    for dev in devices:
        log(f"estimator on {dev.type}: {len(scenes)} images, {n_objects} objects")
        per_image, errs, found, poses = [], [], 0, []
        for i, (fmap, clutter, K, gts) in enumerate(scenes):
            model = CategoryModel("car", mesh, vf.to(dev), clutter.to(dev), cache_dir)
            fm = fmap.to(dev)
            if i == 0:  # warm-up: the cache (from disk after the first device), kernels
                t0 = time.perf_counter()
                estimate(fm, K, [model], cfg)
                sync(dev)
                warm = time.perf_counter() - t0
            t0 = time.perf_counter()
            ests = estimate(fm, K, [model], cfg)
            sync(dev)
            per_image.append(time.perf_counter() - t0)
            errs += _rotation_errors_deg(ests, gts)
            found += len(ests)
            poses.append([e.cam_from_obj for e in ests])
        results[dev.type] = poses
        out[dev.type] = {
            "first_image_s": round(warm, 3),
            "s_per_image": round(sum(per_image) / len(per_image), 4),
            "s_per_object": round(sum(per_image) / n_objects, 4),
            "estimates": found,
            "median_rot_err_deg": round(statistics.median(errs), 3),
            "acc_5deg": round(sum(e < 5 for e in errs) / len(errs), 3),
        }
    if "cuda" in results:
        diffs = []
        for a_img, b_img in zip(results["cpu"], results["cuda"], strict=True):
            for a in a_img:
                if not b_img:
                    continue
                b = min(b_img, key=lambda p: float(np.linalg.norm(p[:3, 3] - a[:3, 3])))
                c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
                diffs.append(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
        out["cpu_vs_cuda_max_rot_diff_deg"] = round(max(diffs), 4) if diffs else None
        out["cuda_speedup_per_image"] = round(
            out["cpu"]["s_per_image"] / out["cuda"]["s_per_image"], 2
        )
    return out


def bench_backbones(devices: list[torch.device], quick: bool) -> dict:
    from train.backbones import build_feature_net

    nets = {"cpu_yaml": ("efficientnet_lite0", 128, 128)}
    if not quick:
        nets["paper_yaml"] = ("resnet50", 128, 256)
    size = (320, 448)
    out: dict = {"image_size": list(size)}
    for name, (backbone, dim, dec) in nets.items():
        net0 = build_feature_net(backbone, dim, dec, None).eval()
        out[name] = {"backbone": backbone}
        for dev in devices:
            net = net0.to(dev)
            reps = 2 if quick else (20 if dev.type == "cuda" else 5)
            batches = [1, 8] if dev.type == "cuda" else [1]
            res = {}
            for bs in batches:
                x = torch.rand(bs, 3, *size, device=dev)
                for amp in ("none", "bf16"):
                    ctx = (torch.autocast(dev.type, dtype=torch.bfloat16) if amp == "bf16"
                           else contextlib.nullcontext())  # fmt: skip
                    with torch.no_grad(), ctx:
                        net(net.normalize(x))  # warm-up
                        sync(dev)
                        times = []
                        for _ in range(reps):
                            t0 = time.perf_counter()
                            net(net.normalize(x)).float()
                            sync(dev)
                            times.append(time.perf_counter() - t0)
                    res[f"s_per_image_b{bs}_{amp}"] = round(statistics.median(times) / bs, 5)
            out[name][dev.type] = res
            log(f"backbone {backbone} on {dev.type}: {res}")
    return out


def bench_inference(devices: list[torch.device], quick: bool, work: Path) -> dict:
    est = bench_estimator(devices, quick, work / "coarse_cache")
    nets = bench_backbones(devices, quick)
    whole = {}
    per_img_objects = est["objects"] / est["images"]
    for name in (k for k in nets if k.endswith("_yaml")):
        for dev in devices:
            bs = "b8" if dev.type == "cuda" else "b1"
            net_s = nets[name][dev.type][f"s_per_image_{bs}_none"]
            img = net_s + est[dev.type]["s_per_image"]
            whole[f"{name}_{dev.type}"] = {
                "s_per_image": round(img, 4),
                "s_per_object": round(img / per_img_objects, 4),
                "backbone_batch": int(bs[1:]),
            }
    return {"estimator": est, "backbones": nets, "pipeline": whole}


# --------------------------------------------------------------------------- training


def bench_train(device: torch.device, seconds: float, quick: bool, work: Path) -> dict:
    from testing.toydata import write_toy_dataset
    from train.checkpoint import load_model
    from train.config import DataSource, load_config
    from train.loop import train

    def rows_after(run: Path, warmup: int) -> list[dict]:
        with open(run / "metrics.csv", newline="") as f:
            return [r for r in csv.DictReader(f) if r["loss"] and int(r["step"]) > warmup]

    if quick:
        data = write_toy_dataset(work / "toy", n_images=8, image_size=(96, 128), seed=1)
        cfg = load_config(ROOT / "configs" / "train" / "tiny.yaml")
        name = "tiny.yaml (quick)"
    else:
        log("rendering the toy training set")
        data = write_toy_dataset(work / "toy", n_images=320, image_size=(240, 320), seed=1)
        cfg = load_config(ROOT / "configs" / "train" / "paper.yaml")
        cfg.model.pretrained = "none"
        cfg.data.workers = min(cfg.data.workers, max(1, (os.cpu_count() or 2) - 2))
        cfg.data.val_max_images = 64
        name = "paper.yaml (random init)"
    cfg.device = str(device)
    cfg.data.sources = [DataSource(str(data))]
    cfg.log_every, cfg.val_every, cfg.checkpoint_every = 1, 0, 0
    images_per_step = cfg.optim.batch_size * cfg.optim.accumulate
    run = work / "train_run"
    shutil.rmtree(run, ignore_errors=True)
    warmup = 2
    cfg.optim.max_steps = 100_000 if not quick else 4  # the schedule's length; runs stop early
    cfg.optim.warmup_steps = min(cfg.optim.warmup_steps, 20)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(sys.stderr):
        # probe: a few steps give the time per step, from which the steps of `seconds` follow
        probe = warmup + (1 if quick else 3)
        train(cfg, run, stop_at_step=probe, progress=False)
        s_step = statistics.median(images_per_step / float(r["images_per_s"])
                                   for r in rows_after(run, warmup))  # fmt: skip
        steps = probe + 1 if quick else max(probe + 2, int(seconds / s_step))
        log(f"train: {name}, {s_step:.2f} s per step of {images_per_step} images; {steps} steps")
        t1 = time.perf_counter()
        res = train(cfg, run, resume=True, stop_at_step=steps, progress=False)
        wall = time.perf_counter() - t1
    rows = rows_after(run, probe)
    s_per_step = sum(images_per_step / float(r["images_per_s"]) for r in rows) / len(rows)
    loads = load_model(run / "checkpoints" / "last.pt", "cpu")
    on_cpu = all(p.device.type == "cpu" for p in loads.model.parameters())
    return {
        "config": name,
        "device": str(device),
        "amp": bool(cfg.optim.amp and device.type == "cuda"),
        "images_per_step": images_per_step,
        "steps": steps,
        "train_wall_s": round(wall, 1),
        "images_per_s": round(images_per_step / s_per_step, 2),
        "val_acc": round(float(res.val.get("acc", float("nan"))), 4),
        "val_acc_near": round(float(res.val.get("acc_near", float("nan"))), 4),
        "checkpoint_loads_on_cpu": bool(on_cpu),
        "total_s": round(time.perf_counter() - t0, 1),
    }


# --------------------------------------------------------------------------- cycles


CYCLES_SCRIPT = r"""
import json, math, sys, time
import bpy
device, scenes, W, H, spp, template, out_dir = sys.argv[1:8]
scenes, W, H, spp = int(scenes), int(W), int(H), int(spp)
result = {"device": device}
prefs = bpy.context.preferences.addons["cycles"].preferences
if device == "GPU":
    backend = None
    for kind in ("OPTIX", "CUDA"):
        try:
            prefs.compute_device_type = kind
        except TypeError:
            continue
        (getattr(prefs, "refresh_devices", None) or prefs.get_devices)()
        devs = [d for d in prefs.devices if d.type == kind]
        if devs:
            for d in prefs.devices:
                d.use = d.type == kind
            backend = kind
            result["gpus"] = [d.name for d in devs]
            break
    if backend is None:
        print(json.dumps({"device": device, "error": "no OptiX or CUDA device in Cycles"}))
        sys.exit(0)
    result["backend"] = backend
times = []
for i in range(scenes):
    bpy.ops.wm.open_mainfile(filepath=template)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = device
    scene.cycles.samples = spp
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.seed = i
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    for k in range(5):
        a = 2 * math.pi * (k + 0.37 * i) / 5
        loc = (1.2 * math.cos(a), 1.2 * math.sin(a), 0.4)
        if k % 2:
            bpy.ops.mesh.primitive_uv_sphere_add(radius=0.4, location=loc, segments=64,
                                                 ring_count=32)
        else:
            bpy.ops.mesh.primitive_cube_add(size=0.7, location=loc, rotation=(0.3, 0.2, a))
        obj = bpy.context.active_object
        mat = bpy.data.materials.new(f"m{k}")
        mat.use_nodes = True
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (0.2 + 0.15 * k, 0.5, 0.9 - 0.15 * k, 1)
            bsdf.inputs["Roughness"].default_value = 0.2 + 0.15 * k
            bsdf.inputs["Metallic"].default_value = 1.0 if k == 3 else 0.0
        obj.data.materials.append(mat)
    bpy.ops.object.camera_add(location=(0.0, -5.5, 2.6), rotation=(math.radians(66), 0, 0))
    scene.camera = bpy.context.active_object
    if not any(o.type == "LIGHT" for o in scene.objects) and scene.world is None:
        bpy.ops.object.light_add(type="SUN", location=(2, -2, 5))
    scene.render.filepath = f"{out_dir}/{device}_{i}.png"
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    times.append(time.perf_counter() - t0)
result["seconds"] = times
print(json.dumps(result))
"""


def bench_cycles(cuda: bool, quick: bool, scenes: int, work: Path) -> dict:
    import importlib.util

    if importlib.util.find_spec("bpy") is None:
        log("cycles: skipped (bpy does not import here: pip install -e '.[synth]')")
        return {"skipped": "bpy is not installed (pip install -e '.[synth]')"}
    W, H, spp = (160, 120, 4) if quick else (640, 480, 64)
    n = 1 if quick else scenes + 1  # the first scene of each device warms up (kernels, BVH)
    script = work / "cycles_bench.py"
    script.write_text(CYCLES_SCRIPT)
    template = ROOT / "blender_scenes" / "studio.blend"
    out: dict = {"resolution": [W, H], "samples": spp, "denoising": False, "template": "studio"}
    for device in ["CPU", "GPU"] if cuda else ["CPU"]:
        log(f"cycles on {device}: {n} scenes at {W} x {H}, {spp} spp")
        res = subprocess.run([sys.executable, str(script), device, str(n), str(W), str(H),
                              str(spp), str(template), str(work / "renders")],
                             capture_output=True, text=True, timeout=600)  # fmt: skip
        lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
        if res.returncode != 0 or not lines:
            out[device.lower()] = {"error": res.stderr[-800:] or f"exit {res.returncode}"}
            continue
        r = json.loads(lines[-1])
        if "seconds" in r:
            timed = r["seconds"][1:] or r["seconds"]
            r["s_per_scene"] = round(statistics.median(timed), 3)
            r["first_scene_s"] = round(r["seconds"][0], 3)
            r["seconds"] = [round(s, 3) for s in r["seconds"]]
        out[device.lower()] = r
    if "s_per_scene" in out.get("gpu", {}) and "s_per_scene" in out.get("cpu", {}):
        out["gpu_speedup"] = round(out["cpu"]["s_per_scene"] / out["gpu"]["s_per_scene"], 2)
    if not cuda:
        out["gpu"] = {"skipped": "no CUDA device"}
    return out


# --------------------------------------------------------------------------- summary


def markdown(result: dict) -> str:
    lines = [f"# GPU benchmark ({result['date']}, {result['machine']['gpu'] or 'no GPU'}, "
             f"{'quick' if result['quick'] else 'full'})", ""]  # fmt: skip
    if result.get("note"):
        lines += [f"**{result['note']}**", ""]

    def flat(prefix: str, v, rows: list):
        if isinstance(v, dict):
            for k, x in v.items():
                flat(f"{prefix}.{k}" if prefix else k, x, rows)
        else:
            rows.append((prefix, json.dumps(v) if isinstance(v, list) else v))

    for section in ("rasterizer", "inference", "train", "cycles"):
        if section not in result:
            continue
        lines += [f"## {section}", "", "| figure | value |", "| --- | --- |"]
        rows: list = []
        flat("", result[section], rows)
        lines += [f"| {k} | {str(v).replace('|', '/')[:300]} |" for k, v in rows]
        lines.append("")
    lines.append(f"Total: {result['seconds']:.0f} s.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", "--smoke", action="store_true",
                    help="small sizes everywhere (also C2F_BENCH_QUICK=1)")  # fmt: skip
    ap.add_argument("--md", default=str(ROOT / "bench" / "gpu_results.md"), help="summary")
    ap.add_argument("--train-seconds", type=float, default=120.0)
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--skip-cycles", action="store_true")
    ap.add_argument("--cycles-scenes", type=int, default=3, help="timed scenes per device")
    args = ap.parse_args(argv)
    quick = args.quick or os.environ.get("C2F_BENCH_QUICK", "") not in ("", "0")
    warnings.simplefilter("ignore")
    cuda = torch.cuda.is_available()
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if cuda else [])
    t_start = time.perf_counter()
    result: dict = {
        "bench": "gpu",
        "date": time.strftime("%Y-%m-%d"),
        "quick": bool(quick),
        "cuda": bool(cuda),
        "machine": {
            "arch": platform.machine(),
            "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": str(torch.__version__),
            "gpu": torch.cuda.get_device_name(0) if cuda else None,
        },
    }
    if not cuda:
        result["note"] = "no CUDA device: only the CPU half ran, at small sizes"
        quick = True
        result["quick"] = True
        log(result["note"])
    with tempfile.TemporaryDirectory(prefix="c2f-gpu-bench-") as tmp:
        work = Path(tmp)
        sections = [
            ("rasterizer", lambda: bench_rasterizer(devices, quick)),
            ("inference", lambda: bench_inference(devices, quick, work)),
        ]
        if not args.skip_train:
            sections.append(
                ("train", lambda: bench_train(devices[-1], args.train_seconds, quick, work))
            )
        if not args.skip_cycles:
            sections.append(("cycles", lambda: bench_cycles(cuda, quick, args.cycles_scenes, work)))
        for name, fn in sections:
            t0 = time.perf_counter()
            try:
                result[name] = fn()
            except Exception as exc:  # one failed section must not lose the others
                log(f"{name} failed:\n{traceback.format_exc()}")
                result[name] = {"error": f"{type(exc).__name__}: {exc}"[:1000]}
            result[name]["section_s"] = round(time.perf_counter() - t0, 1)
            log(f"{name}: {result[name]['section_s']} s")
    result["seconds"] = round(time.perf_counter() - t_start, 1)
    Path(args.md).write_text(markdown(result))
    print(json.dumps(result))
    log(f"summary in {args.md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
