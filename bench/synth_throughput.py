"""Benchmark of `c2f synth`: scenes per minute with exact labels and occlusion control against
bare Cycles renders of the same scenes, measured in the same run; and resident memory of one
Blender worker over many scenes; with --ladders N, occlusion ladders against independent
single-level scenes of the same seeds (wall time), and the share of ladders kept at their
first layout attempt in the physical and stress layouts; with --views N, scenes of N camera
views (views_per_scene) against single-view scenes, CPU seconds per image of the worker
processes. Prints one JSON line.

    python bench/synth_throughput.py [--scenes 10] [--memory-scenes 200] [--ladders N]
                                     [--ladder-resolution WxH] [--views N [--view-scenes 4]
                                     [--views-resolution WxH] [--views-samples S]
                                     [--views-only]] [--smoke]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import tempfile
import time
from pathlib import Path

from synth.config import load_config
from synth.pipeline import run, run_splits, silence_stdout


def _bare_worker(args):
    silence_stdout()  # Blender's render log would precede the JSON line
    cfg, base_seed, scene_ids, out, threads = args
    from posecore.textures import TextureSource
    from synth.blender import scene as bscene
    from synth.blender.worker import render_bare
    from synth.pool import build_pool
    from synth.sampler import bundled_hdris, sample_scene
    from synth.templates import load_template

    pool, tmpl, hdris = build_pool(cfg, base_seed), load_template(cfg.template), bundled_hdris()
    tex = TextureSource.builtin()
    total = 0.0
    for sid in scene_ids:
        spec = sample_scene(cfg, pool, tmpl, hdris, base_seed, sid, 0)
        total += render_bare(spec, os.path.join(out, f"{sid:06d}.png"), tex, "png", threads)
        bscene.purge_orphans()
    return total


def _memory_worker(args):
    silence_stdout()  # Blender's render log would precede the JSON line
    cfg, base_seed, n, out = args
    import resource

    from posecore.textures import TextureSource
    from synth.blender import scene as bscene
    from synth.blender.worker import render_scene
    from synth.pool import build_pool
    from synth.sampler import bundled_hdris, sample_scene
    from synth.templates import load_template

    pool, tmpl, hdris = build_pool(cfg, base_seed), load_template(cfg.template), bundled_hdris()
    tex = TextureSource.builtin()
    rss = []
    for sid in range(n):
        spec = sample_scene(cfg, pool, tmpl, hdris, base_seed, sid, 0)
        render_scene(spec, Path(out) / f"{sid:06d}", tex, "png", 1)
        bscene.purge_orphans()
        with open("/proc/self/statm") as f:
            rss.append(int(f.read().split()[1]) * resource.getpagesize() / 2**20)
    return rss


def _join(pool) -> None:
    """Let the workers exit normally: Pool.__exit__ terminates them, and a terminated Blender
    leaves its temporary folder (/tmp/blender_*) behind."""
    pool.close()
    pool.join()


def ladder_phase(base: dict, n: int, workers: int, tmp: Path) -> dict:
    """Ladders of levels 0-3 (physical and stress layouts) and, for the physical one, the same
    scenes rendered as four independent single-level splits: wall times and first-try shares."""
    out: dict = {"ladders": n}
    for layout in ("physical", "stress"):
        cfg = load_config(None, {**base, "layout": layout, "occlusion.level": "ladder"})
        t0 = time.perf_counter()
        s = run(cfg, tmp / f"ladder_{layout}", n, 0, workers, split="ladder", progress=False)
        out[f"{layout}_ladder_wall_s"] = time.perf_counter() - t0
        out[f"{layout}_kept_share"] = s.rendered / n
        out[f"{layout}_first_try_share"] = s.first_attempt / n
        out[f"{layout}_dropped_at_level"] = s.dropped_at_level
    # The four single-level splits as `c2f synth --occlusion-level 0,1,2,3 --split l{level}`
    # renders them: one call, one pool of workers (the files of four calls, one per level;
    # before session 17 the bench made four calls, each paying the workers' start)
    t0 = time.perf_counter()
    jobs = [(f"l{level}", load_config(None, {**base, "layout": "physical",
                                             "occlusion.level": level}))
            for level in ("0", "1", "2", "3")]  # fmt: skip
    singles = run_splits(jobs, tmp / "singles", n, 0, workers, progress=False)
    out["independent_wall_s"] = time.perf_counter() - t0
    out["independent_scenes"] = sum(s.rendered for s in singles.values())
    out["ladder_over_independent"] = out["physical_ladder_wall_s"] / out["independent_wall_s"]
    return out


def views_phase(views: int, scenes: int, workers: int, resolution, samples: int, tmp: Path):
    """`views_per_scene` N against single-view scenes of the same config and seeds (the
    default preset: physical layout, mixed levels, 1-3 targets): CPU seconds per image, of
    the worker processes (getrusage(RUSAGE_CHILDREN) around each run: the workers' whole
    lives, Blender's start included) and of the scenes alone (the workers' own process time
    per scene, SceneResult.seconds["cpu"])."""
    import resource

    out: dict = {"views": views, "view_scenes": scenes, "views_resolution": list(resolution),
                 "views_samples": samples}  # fmt: skip
    for name, n in (("single", 1), ("multi", views)):
        cfg = load_config(None, {"resolution": resolution, "samples": samples,
                                 "views_per_scene": n})  # fmt: skip
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        s = run(cfg, tmp / f"views_{name}", scenes, 0, workers, progress=False)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        images = max(1, s.images)
        stages = s.stage_seconds_per_scene
        out[f"{name}_images"] = s.images
        out[f"{name}_dropped"] = s.dropped
        out[f"{name}_wall_s"] = wall
        out[f"{name}_children_cpu_s_per_image"] = cpu / images
        out[f"{name}_scene_cpu_s_per_image"] = stages.get("cpu", 0.0) * s.rendered / images
        out[f"{name}_stage_s_per_scene"] = stages
    for key in ("children_cpu_s_per_image", "scene_cpu_s_per_image"):
        single = out[f"single_{key}"]
        out[f"multi_over_single_{key}"] = out[f"multi_{key}"] / single if single else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--memory-scenes", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ladders", type=int, default=0, help="ladder phase: N ladders (0: skip)")
    ap.add_argument("--ladder-resolution", default="640x480", help="WxH of the ladder phase")
    ap.add_argument(
        "--views",
        type=int,
        default=0,
        help="views phase: views_per_scene N against single-view scenes (0: skip)",
    )
    ap.add_argument("--view-scenes", type=int, default=4, help="scenes of each views run")
    ap.add_argument("--views-resolution", default="320x240", help="WxH of the views phase")
    ap.add_argument("--views-samples", type=int, default=16, help="spp of the views phase")
    ap.add_argument(
        "--views-only",
        action="store_true",
        help="only the views phase (skip the full, bare and memory phases)",
    )
    ap.add_argument("--smoke", action="store_true", help="160x120, 4 spp, few scenes, 1 worker")
    args = ap.parse_args()
    w, h = (int(v) for v in args.ladder_resolution.lower().split("x"))
    ladder_base = {"targets_per_scene": (1, 3), "resolution": (w, h), "samples": 16}
    if args.smoke:
        ladder_base.update(resolution=(160, 120), samples=4)
        args.ladders = max(args.ladders, 1)
    # The stress layout, as the figures of before: the physical one's cost is measured by
    # the ladder phase (about 2x the time per kept scene at 3 targets, mixed levels, 2026-12-16)
    overrides = {"targets_per_scene": (3, 3), "occlusion.level": "mixed", "layout": "stress"}
    if args.smoke:  # the plumbing only: one worker (each Blender start costs CPU), few scenes
        overrides.update(resolution=(160, 120), samples=4)
        args.scenes, args.memory_scenes, args.workers = 1, 3, 1
    else:
        overrides.update(resolution=(640, 480), samples=16)
    cfg = load_config(None, overrides)
    out: dict = {"bench": "synth_throughput", "machine": platform.machine(),
                 "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
                 "resolution": list(cfg.resolution), "samples": cfg.samples,
                 "targets": 3, "workers": args.workers, "scenes": args.scenes}  # fmt: skip
    if args.views_only:  # the base phases' settings would describe nothing measured
        for key in ("resolution", "samples", "targets", "scenes"):
            out.pop(key)
        vw, vh = (int(v) for v in args.views_resolution.lower().split("x"))
        with tempfile.TemporaryDirectory() as tmp:
            out.update(views_phase(max(2, args.views), args.view_scenes, args.workers,
                                   (vw, vh), args.views_samples, Path(tmp)))  # fmt: skip
        print(json.dumps(out))
        return
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run(cfg, Path(tmp) / "full", args.scenes, 0, args.workers, progress=False)
        full_wall = time.perf_counter() - t0
        ids = list(range(args.scenes))
        chunks = [ids[i :: args.workers] for i in range(args.workers)]
        threads = max(1, (os.cpu_count() or 1) // args.workers)
        os.makedirs(Path(tmp) / "bare")
        ctx = mp.get_context("spawn")
        t0 = time.perf_counter()
        with ctx.Pool(args.workers) as pool:
            pool.map(_bare_worker, [(cfg, 0, c, str(Path(tmp) / "bare"), threads) for c in chunks])
            _join(pool)
        bare_wall = time.perf_counter() - t0
        if args.views:
            vw, vh = (int(v) for v in args.views_resolution.lower().split("x"))
            out.update(views_phase(args.views, args.view_scenes, args.workers, (vw, vh),
                                   args.views_samples, Path(tmp)))  # fmt: skip
        if args.ladders:
            out.update(ladder_phase(ladder_base, args.ladders, args.workers, Path(tmp)))
            out["ladder_resolution"] = list(ladder_base["resolution"])
        mem_cfg = load_config(None, {"resolution": (160, 120), "samples": 1,
                                     "targets_per_scene": (2, 2)})  # fmt: skip
        with ctx.Pool(1) as pool:
            rss = pool.map(
                _memory_worker, [(mem_cfg, 1, args.memory_scenes, str(Path(tmp) / "mem"))]
            )[0]
            _join(pool)
    stages = summary.stage_seconds_per_scene
    labels = stages.get("silhouettes", 0) + stages.get("occlusion_search", 0)
    out.update(
        scenes_per_min=60 * summary.rendered / full_wall,
        dropped=summary.dropped,
        full_wall_s=full_wall,
        bare_wall_s=bare_wall,
        full_over_bare=full_wall / bare_wall,
        # the same ratio inside the workers (all stages / the RGB stage of the same scenes):
        # immune to the machine's speed drifting between the two phases, minutes apart
        worker_total_over_rgb=stages.get("total", 0.0) / max(stages.get("rgb", 0.0), 1e-9),
        label_s_per_scene=labels,
        label_passes_per_scene=summary.label_passes_per_scene,
        stage_s_per_scene=stages,
        rss_mb_first=rss[min(9, len(rss) - 1)],
        rss_mb_last=rss[-1],
        rss_growth=(rss[-1] - rss[min(9, len(rss) - 1)]) / rss[min(9, len(rss) - 1)],
        memory_scenes=len(rss),
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
