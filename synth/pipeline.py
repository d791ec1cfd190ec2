"""`c2f synth` orchestration: dataset header, model pool, worker processes, resume, shards,
progress and summary. bpy is imported only inside the worker processes.

Scenes are independent: scene i of base seed S is made by attempts (i, 0), (i, 1), ... (each a
fresh layout from `synth.sampler`) until one meets the requested occlusion levels, at most
`MAX_LAYOUTS` times, else it is dropped and counted. A finished scene is a complete folder
(written by posecore.records.scene_transaction), so re-running the same command skips it and
redoes only unfinished ones; `--shard I/N` renders scenes with i % N == I.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

from posecore import records
from posecore.cuboid import cuboid_bounds
from posecore.records import CategoryInfo, DatasetInfo, ModelInfo
from synth.config import SynthConfig, to_plain
from synth.objects import instance_surface_points
from synth.pool import ModelPool, build_mesh, build_pool
from synth.spec import SceneResult

MAX_LAYOUTS = 3
GENERATOR_NAME = "c2f synth"


@dataclass
class Summary:
    """Counts and timings of one `c2f synth` run (this shard)."""

    requested: int = 0
    skipped_existing: int = 0
    rendered: int = 0
    dropped: int = 0
    #: unreadable user meshes skipped (with a warning each)
    skipped_meshes: int = 0
    targets_per_level: dict[str, int] = field(default_factory=dict)
    targets_per_category: dict[str, int] = field(default_factory=dict)
    seconds_per_scene: float = 0.0
    stage_seconds_per_scene: dict[str, float] = field(default_factory=dict)
    label_passes_per_scene: float = 0.0
    wall_seconds: float = 0.0


def write_header(out: Path, cfg: SynthConfig, pool: ModelPool, base_seed: int, split: str) -> None:
    """dataset.json and models/ (BOP PLYs + models_info.json).

    One folder holds one model pool, so a resumed or added split must use the same config and
    seed, except for its occlusion settings (recorded per split in generator.splits): several
    splits of one seed then show the same targets and cameras at different occlusion levels,
    the Occluded PASCAL3D+ protocol. Anything else is refused (datasets are never mixed).
    """
    plain = to_plain(cfg)
    occlusion = plain.pop("occlusion")
    path = out / "dataset.json"
    if path.exists():
        info = records.read_dataset_info(out)
        old = dict(info.generator.get("config", {}))
        old.pop("occlusion", None)
        if old != plain or info.generator.get("base_seed") != base_seed:
            diff = sorted(k for k in set(plain) | set(old) if old.get(k) != plain.get(k))
            raise ValueError(
                f"--out: {out} holds a dataset made with another config or seed "
                f"(differs in {diff or ['base_seed']}); use a new folder or the same arguments"
            )
        splits = info.generator.setdefault("splits", {})
        if splits.get(split, {}).get("occlusion", occlusion) != occlusion:
            raise ValueError(f"--split {split}: exists with other occlusion settings in {out}")
        if split not in splits:
            splits[split] = {"occlusion": occlusion}
            records.write_dataset_info(out, info)
        return
    categories = {}
    for category, entries in pool.by_category.items():
        # Area-weighted surface samples: the procedural meshes are tessellated unevenly, so
        # their vertices alone would weight finely meshed parts (wheels) over large ones.
        points = instance_surface_points([build_mesh(e.source).instance for e in entries], 2000)
        lower, upper = cuboid_bounds(points)
        categories[category] = CategoryInfo(lower.tolist(), upper.tolist())
    models = {e.obj_id: ModelInfo(e.category, e.instance) for e in pool.entries.values()}
    models_info = {}
    for e in pool.entries.values():
        built = build_mesh(e.source)
        records.write_model(out, e.obj_id, built.vertices, built.faces)
        models_info[e.obj_id] = records.model_info_from_vertices(built.vertices)
    records.write_models_info(out, models_info)
    generator = {
        "name": GENERATOR_NAME,
        "config": {**plain, "occlusion": occlusion},
        "base_seed": int(base_seed),
        "splits": {split: {"occlusion": occlusion}},
    }
    records.write_dataset_info(out, DatasetInfo(cfg.name, "m", categories, models, generator))


# ------------------------------------------------------------------------- worker process

_WORKER: dict = {}


def silence_stdout() -> None:
    """Point this process's fd 1 at /dev/null. Blender prints a line per render to stdout
    (from C, so sys.stdout cannot catch it); worker processes call this so that the parent's
    progress bar or JSON line stays readable. Errors still reach stderr."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)


def _init_worker(cfg: SynthConfig, base_seed: int, out: str, split: str, threads: int) -> None:
    silence_stdout()
    from posecore.textures import TextureSource
    from synth.blender import passes  # noqa: F401  (imports bpy: worker processes only)
    from synth.sampler import bundled_hdris
    from synth.templates import load_template

    _WORKER.update(
        cfg=cfg,
        base_seed=base_seed,
        out=Path(out),
        split=split,
        threads=threads,
        pool=build_pool(cfg, base_seed),
        template=load_template(cfg.template),
        hdris=bundled_hdris(),
        textures=TextureSource.from_path(cfg.textures) if cfg.textures else TextureSource.builtin(),
    )
    del passes


def _render_one(scene_id: int):
    from synth.blender import scene as bscene
    from synth.blender.worker import render_scene
    from synth.sampler import sample_scene

    w = _WORKER
    t0 = time.perf_counter()
    result = SceneResult(scene_id, False, reason="no layout met the occlusion levels")
    for attempt in range(MAX_LAYOUTS):
        spec = sample_scene(
            w["cfg"], w["pool"], w["template"], w["hdris"], w["base_seed"], scene_id, attempt
        )
        out_dir = records.scene_dir(w["out"], w["split"], scene_id)
        result = render_scene(spec, out_dir, w["textures"], w["cfg"].image_format, w["threads"])
        bscene.purge_orphans()
        if result.ok:
            break
    result.seconds["total"] = time.perf_counter() - t0
    return result


# ------------------------------------------------------------------------- parent process


def _clean_stale(split_dir: Path) -> None:
    """Remove half-written scene folders of a killed run (hidden temp folders)."""
    if not split_dir.is_dir():
        return
    for p in split_dir.iterdir():
        if p.name.startswith(".") and (p.name.endswith(".tmp") or ".old-" in p.name):
            shutil.rmtree(p, ignore_errors=True)


def run(
    cfg: SynthConfig,
    out: str | Path,
    scenes: int,
    base_seed: int,
    workers: int = 1,
    split: str = "train",
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
) -> Summary:
    """Render scenes [0, scenes) of this shard into `out`; returns the summary."""
    from tqdm import tqdm

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pool = build_pool(cfg, base_seed)
    write_header(out, cfg, pool, base_seed, split)
    split_dir = out / split
    _clean_stale(split_dir)
    index, count = shard
    mine = [s for s in range(scenes) if s % count == index]
    todo = [
        s for s in mine if not (records.scene_dir(out, split, s) / "scene_gt_c2f.json").is_file()
    ]
    summary = Summary(
        requested=len(mine),
        skipped_existing=len(mine) - len(todo),
        skipped_meshes=len(pool.skipped),
    )
    threads = max(1, (os.cpu_count() or 1) // max(1, workers))
    levels: Counter = Counter()
    cats: Counter = Counter()
    stage: Counter = Counter()
    passes_total = 0
    bar = tqdm(total=len(todo), desc="scenes", unit="scene", disable=not progress)
    # Workers are replaced every `restart_every` scenes (flat memory) by running the scenes in
    # chunks, each with a fresh executor: ProcessPoolExecutor's own max_tasks_per_child can
    # stop replacing workers on Python 3.11 and hang. A worker that dies (a Blender crash)
    # breaks its executor instead of hanging it; finished scenes are on disk, so re-running
    # the same command resumes.
    chunk = max(1, workers) * cfg.restart_every
    try:
        for c0 in range(0, len(todo), chunk):
            with ProcessPoolExecutor(
                max_workers=max(1, workers),
                mp_context=mp.get_context("spawn"),
                initializer=_init_worker,
                initargs=(cfg, base_seed, str(out), split, threads),
            ) as executor:
                futures = {executor.submit(_render_one, sid): sid for sid in todo[c0 : c0 + chunk]}
                for fut in as_completed(futures):
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        raise RuntimeError(
                            f"a Blender worker died while rendering scene {futures[fut]}; "
                            "finished scenes are kept: re-run the same command to resume"
                        ) from None
                    if res.ok:
                        summary.rendered += 1
                        levels.update(str(v) for v in res.levels.values())
                        cats.update(res.categories.values())
                        stage.update(res.seconds)
                        passes_total += res.label_passes
                    else:
                        summary.dropped += 1
                    bar.update(1)
                    elapsed = bar.format_dict["elapsed"] or 1e-9
                    bar.set_postfix(scenes_per_min=f"{60 * bar.n / elapsed:.1f}",
                                    dropped=summary.dropped)  # fmt: skip
    finally:
        bar.close()
    summary.targets_per_level = dict(sorted(levels.items()))
    summary.targets_per_category = dict(sorted(cats.items()))
    n = max(1, summary.rendered)
    summary.stage_seconds_per_scene = {k: v / n for k, v in sorted(stage.items())}
    summary.seconds_per_scene = stage.get("total", 0.0) / n
    summary.label_passes_per_scene = passes_total / n
    summary.wall_seconds = time.perf_counter() - t_start
    name = f"synth_summary_{split}_shard{index}of{count}.json"
    records.atomic_write_json(out / name, asdict(summary))
    return summary


__all__ = ["Summary", "run", "write_header"]
