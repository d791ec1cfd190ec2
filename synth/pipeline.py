"""`c2f synth` orchestration: dataset header, model pool, worker processes, resume, shards,
progress and summary. bpy is imported only inside the worker processes.

Scenes are independent: scene i of base seed S is made by attempts (i, 0), (i, 1), ... (each a
fresh layout from `synth.sampler`) until one meets the requested occlusion levels, at most
`MAX_LAYOUTS` times, else it is dropped and counted. An occlusion ladder (occlusion.level
ladder) is one scene of several images, kept only when every image meets its level, retried
and dropped as a whole. A finished scene is a complete folder
(written by posecore.records.scene_transaction), so re-running the same command skips it and
redoes only unfinished ones; `--shard I/N` renders scenes with i % N == I. One run may fill
several splits whose configs differ in their occlusion settings only (run_splits: `c2f synth
--occlusion-level 0,1,2,3 --split test_L{level}`) with one pool of workers, whose start costs
more than a tiny scene; its files are those of one run per split, in the same order.

Interruption: workers die with the parent however it ends (die_with_parent: SIGKILL too); an
exception or signal in the parent kills them at once. A kill leaves hidden half-written scene
folders and, in the system temp folder, `c2f-synth-<pid>` (the workers' temporary files,
Blender's included); the next run removes both. A kill while a new dataset's header is written
leaves HEADER_MARKER, so the next run writes the header again instead of refusing the folder.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path

from posecore import records
from posecore.cuboid import cuboid_bounds
from posecore.outputs import check_output_dir
from posecore.records import CategoryInfo, DatasetInfo, ModelInfo
from synth.assets import check_user_assets
from synth.config import SynthConfig, category_symmetry, recorded_config, to_plain
from synth.obj_ids import SCALED_OBJ_ID_BASE
from synth.objects import instance_surface_points
from synth.pool import ModelPool, build_mesh, build_pool
from synth.spec import SceneResult

MAX_LAYOUTS = 3
#: layouts tried for an occlusion ladder, which must meet four levels at once; a failed layout
#: costs label passes only (the RGB images are rendered once every level is met)
MAX_LADDER_LAYOUTS = 8
GENERATOR_NAME = "c2f synth"
#: version of the scene sampling (synth.sampler): 2 draws every occluder set from a stream of
#: its own (occlusion ladders); a dataset of another version is never resumed or extended,
#: since the same config and seed now give other scenes
LAYOUT_VERSION = 2
#: allowed split names: a plain folder name beside models/ (no path, no dot)
SPLIT_NAME = records.SPLIT_NAME
#: hidden file in --out while a new dataset's header (models/, dataset.json) is being written:
#: a folder holding it and no dataset.json is one of ours left by a killed run, not the user's
HEADER_MARKER = ".c2f-synth-header.incomplete"
#: per-run folder of the workers' temporary files (Blender's blender_* session folders, label
#: EXRs): <system tmp>/c2f-synth-<parent pid>/<worker pid>/, removed at the end of the run,
#: and by a later run once its parent process is gone (a killed run)
TMP_PREFIX = "c2f-synth-"


@dataclass
class Summary:
    """Counts and timings of one `c2f synth` run (this shard)."""

    requested: int = 0
    skipped_existing: int = 0
    rendered: int = 0
    #: images written (a ladder scene holds one per level)
    images: int = 0
    dropped: int = 0
    #: dropped ladders by the level of the image whose occlusion was not met (last attempt)
    dropped_at_level: dict[str, int] = field(default_factory=dict)
    #: scenes kept at their first layout attempt
    first_attempt: int = 0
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
    Writes hold the dataset's lock (records.dataset_lock): workers of this and other shards
    add their scaled instances to models/ and dataset.json (records.register_models).
    """
    plain = to_plain(cfg)
    occlusion = plain.pop("occlusion")
    path = out / "dataset.json"
    if not path.exists() and _write_new_header(out, cfg, pool, base_seed, split, plain, occlusion):
        return
    # an existing dataset (or one another shard has just written): check it, add the split
    info = records.read_dataset_info(out)
    old = recorded_config(dict(info.generator.get("config", {}))) or {}
    old.pop("occlusion", None)
    layout = info.generator.get("layout_version", 1)
    if layout != LAYOUT_VERSION:
        raise ValueError(
            f"--out: {out} was made by an older c2f synth (layout version {layout}, now "
            f"{LAYOUT_VERSION}: the same config and seed give other scenes); use a new folder"
        )
    if old != plain or info.generator.get("base_seed") != base_seed:
        diff = sorted(k for k in set(plain) | set(old) if old.get(k) != plain.get(k))
        raise ValueError(
            f"--out: {out} holds a dataset made with another config or seed "
            f"(differs in {diff or ['base_seed']}); use a new folder or the same arguments"
        )
    splits = info.generator.setdefault("splits", {})
    if splits.get(split, {}).get("occlusion", occlusion) != occlusion:
        raise ValueError(f"--split {split}: exists with other occlusion settings in {out}")
    if split in splits:
        return
    with records.dataset_lock(out):  # read again: others may have added models or splits
        info = records.read_dataset_info(out)
        splits = info.generator.setdefault("splits", {})
        if splits.get(split, {}).get("occlusion", occlusion) != occlusion:
            raise ValueError(f"--split {split}: exists with other occlusion settings in {out}")
        if split not in splits:
            splits[split] = {"occlusion": occlusion}
            records.write_dataset_info(out, info)


def _write_new_header(
    out: Path, cfg: SynthConfig, pool: ModelPool, base_seed: int, split: str, plain: dict,
    occlusion: dict,
) -> bool:  # fmt: skip
    """write_header of a new dataset, under the dataset's lock; False (nothing written) when
    dataset.json exists by the time the lock is held (another shard wrote it meanwhile). The
    HEADER_MARKER is there while it writes; found under the lock, it was left by a kill. A
    failure removes what it wrote and the lock file, so the folder holds nothing new of ours."""
    if pool.entries and max(pool.entries) >= SCALED_OBJ_ID_BASE:
        raise ValueError(f"model pool: obj_ids must stay below {SCALED_OBJ_ID_BASE}")
    marker = out / HEADER_MARKER
    try:
        with records.dataset_lock(out):
            if (out / "dataset.json").exists():
                return False
            if marker.is_file():
                # A header that a kill interrupted (a live writer would hold the lock): all of
                # it is ours, write it again. Checked only under the lock, so a shard starting
                # beside one that is writing it never removes that one's models.
                shutil.rmtree(out / "models", ignore_errors=True)
            marker.touch()
            _write_pool_header(out, cfg, pool, base_seed, split, plain, occlusion)
            marker.unlink()  # dataset.json, written last, is there
    except BaseException:
        if not (out / "dataset.json").exists():
            # a failure leaves nothing new of ours (a kill leaves the marker for the next run)
            shutil.rmtree(out / "models", ignore_errors=True)
            marker.unlink(missing_ok=True)
            (out / records.DATASET_LOCK).unlink(missing_ok=True)
        raise
    return True


def _write_pool_header(
    out: Path, cfg: SynthConfig, pool: ModelPool, base_seed: int, split: str, plain: dict,
    occlusion: dict,
) -> None:  # fmt: skip
    categories = {}
    for category, entries in pool.by_category.items():
        # Area-weighted surface samples: the procedural meshes are tessellated unevenly, so
        # their vertices alone would weight finely meshed parts (wheels) over large ones.
        points = instance_surface_points([build_mesh(e.source).instance for e in entries], 2000)
        lower, upper = cuboid_bounds(points)
        # Its symmetry about z: the config's `symmetry`, else the one table (bottle zinf).
        sym = category_symmetry(cfg, category)
        categories[category] = CategoryInfo(lower.tolist(), upper.tolist(), symmetry=sym)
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
        "layout_version": LAYOUT_VERSION,
        "splits": {split: {"occlusion": occlusion}},
    }
    # Every scene's transaction holds the rgb, the depth EXR and both masks of every object
    # (synth.blender.worker), and the label maps the config asks for, so c2f check reports a
    # missing one as a defect.
    files = records.IMAGE_FILES + tuple(cfg.label_maps)
    info = DatasetInfo(cfg.name, "m", categories, models, generator, files=files)
    records.write_dataset_info(out, info)


# ------------------------------------------------------------------------- worker process

_WORKER: dict = {}


def silence_stdout() -> None:
    """Point this process's fd 1 at /dev/null. Blender prints a line per render to stdout
    (from C, so sys.stdout cannot catch it); worker processes call this so that the parent's
    progress bar or JSON line stays readable. Errors still reach stderr."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _watch_parent(parent_pid: int, period: float = 1.0) -> None:
    while True:
        time.sleep(period)
        if os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGKILL)


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process die when its parent process `parent_pid` does, however the
    parent ends (SIGKILL included): on Linux the kernel sends SIGKILL at the parent's death
    (prctl PR_SET_PDEATHSIG); a parent that died before that was set is caught by the check
    right after it (this process was reparented already); a daemon thread also polls the
    parent id every second (the only guard where prctl does not exist)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no libc prctl: the thread below still guards
            pass
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGKILL)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def _use_tmpdir(path: Path) -> None:
    """Point this process's temporary files (Python's tempfile and Blender's blender_*
    session folder, which bpy makes under $TMPDIR when it is imported) at `path`."""
    path.mkdir(parents=True, exist_ok=True)
    for var in ("TMPDIR", "TEMP", "TMP"):
        os.environ[var] = str(path)
    tempfile.tempdir = str(path)


def _in_compiled_bpy(entry: str) -> bool:
    """Whether sys.path `entry` lies inside the folder of the compiled bpy module (a folder
    named bpy holding bpy's extension module, __init__.so or .pyd)."""
    for parent in Path(entry).parents:
        if parent.name == "bpy" and any(
            f.suffix in (".so", ".pyd") for f in parent.glob("__init__*")
        ):
            return True
    return False


def drop_blender_script_paths(path: list[str] | None = None) -> list[str]:
    """Take Blender's script folders off `path` (sys.path, in place); returns those removed.

    A process that has imported bpy has them on sys.path (bpy/<version>/scripts/startup,
    modules, addons_core, ...: inside the bpy module's own folder); a worker that the
    multiprocessing `spawn` start method makes from it gets the parent's sys.path, where
    scripts/modules/bpy, a pure-Python package of that name, shadows the compiled bpy module:
    its `import bpy` then failed with "No module named '_bpy'" (a parent that imported bpy
    in-process, such as a pytest run of the Bullet tests, lost every Blender worker). bpy puts
    them back when it is imported. Other entries stay, in their order."""
    path = sys.path if path is None else path
    removed = [p for p in path if _in_compiled_bpy(p)]
    path[:] = [p for p in path if p not in removed]
    return removed


def _init_worker(
    cfgs: dict[str, SynthConfig],
    base_seed: int,
    out: str,
    threads: int,
    parent_pid: int | None = None,
    tmp_root: str | None = None,
    device: str = "cpu",
) -> None:
    """A Blender worker's state for the splits of one run: `cfgs` maps each split to its
    config (the same but for the occlusion settings, so one pool and template serve all)."""
    # The parent alone handles Ctrl-C (the terminal sends SIGINT to the whole process group)
    # and stops its workers itself; a worker must not die with a traceback of its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        die_with_parent(parent_pid)
    if tmp_root is not None:
        _use_tmpdir(Path(tmp_root) / str(os.getpid()))
    silence_stdout()
    drop_blender_script_paths()  # before bpy's import: a parent's may shadow it (see there)
    from posecore.textures import TextureSource
    from synth.assets import bundled_hdris
    from synth.blender import passes  # (imports bpy: worker processes only)
    from synth.templates import load_template

    try:
        render_device = passes.resolve_device(device)
    except ValueError as exc:  # reported by the first scene (an initializer error breaks the pool)
        render_device = DeviceUnavailable(str(exc))
    cfg = next(iter(cfgs.values()))
    _WORKER.update(
        device=render_device,
        cfgs=cfgs,
        base_seed=base_seed,
        out=Path(out),
        threads=threads,
        pool=build_pool(cfg, base_seed),
        template=load_template(cfg.template),
        hdris=bundled_hdris(),
        textures=TextureSource.from_path(cfg.textures) if cfg.textures else TextureSource.builtin(),
    )
    del passes
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # in case importing bpy set a handler


def _render_one(split: str, scene_id: int):
    from synth.blender import scene as bscene
    from synth.blender.worker import render_scene
    from synth.sampler import sample_scene

    w = _WORKER
    if isinstance(w["device"], Exception):
        raise w["device"]
    cfg = w["cfgs"][split]
    t0, c0 = time.perf_counter(), time.process_time()
    result = SceneResult(scene_id, False, reason="no layout met the occlusion levels")
    layouts = MAX_LAYOUTS if cfg.occlusion.level != "ladder" else MAX_LADDER_LAYOUTS
    for attempt in range(layouts):
        spec = sample_scene(
            cfg, w["pool"], w["template"], w["hdris"], w["base_seed"], scene_id, attempt
        )
        out_dir = records.scene_dir(w["out"], split, scene_id)
        result = render_scene(
            spec, out_dir, w["textures"], cfg.image_format, w["threads"], w["device"],
            tuple(cfg.label_maps),
        )  # fmt: skip
        bscene.purge_orphans()
        if result.ok:
            break
    result.seconds["total"] = time.perf_counter() - t0
    # CPU seconds of this worker process (Cycles' render threads included) for the scene: on
    # a shared machine the figure to compare costs by (bench/synth_throughput.py --views)
    result.seconds["cpu"] = time.process_time() - c0
    return result


# ------------------------------------------------------------------------- parent process


class DeviceUnavailable(Exception):
    """--device gpu where Cycles sees no GPU: raised by a worker's first scene, bad input."""


def probe_device(preference: str) -> str:
    """ "cpu" or "gpu" for --device auto|cpu|gpu, asked of Cycles in a child process (this one
    never imports bpy) before anything is written; ValueError for gpu without a GPU."""
    if preference == "cpu":
        return "cpu"
    import subprocess

    code = "from synth.blender.passes import resolve_device as r; print(r('auto'))"
    run_ = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    found = run_.stdout.strip().splitlines()[-1:] == ["GPU"]
    if preference == "gpu" and not found:
        raise ValueError("--device gpu: Cycles sees no OptiX or CUDA device; use cpu or auto")
    return "gpu" if found else "cpu"


class WorkerDied(RuntimeError):
    """A Blender worker process died (a crash, or killed from outside): the run stops."""


def check_split(split: str) -> None:
    """Refuse a split name that is not a plain folder name beside models/ (ValueError; the
    rule of every command, posecore.records.check_split_name)."""
    records.check_split_name(split)


def _hidden_scene_id(name: str) -> int | None:
    """The scene id of a hidden folder left by posecore.records.scene_transaction (a
    half-written `.<scene>.<random>.tmp`, or a replaced `.<scene>.old-<pid>`), else None."""
    m = re.fullmatch(r"\.(\d+)\.(?:.+\.tmp|old-\d+)", name)
    return int(m.group(1)) if m else None


def _clean_stale(split_dir: Path, shard: tuple[int, int] = (0, 1)) -> None:
    """Remove half-written scene folders of a killed run (hidden temp folders) of this shard's
    scenes; other shards may be writing theirs into the same split folder right now."""
    if not split_dir.is_dir():
        return
    index, count = shard
    for p in split_dir.iterdir():
        sid = _hidden_scene_id(p.name)
        if sid is not None and sid % count == index:
            shutil.rmtree(p, ignore_errors=True)


def _remove_tmp_files(folder: Path, pattern: str, min_age_s: float = 0.0) -> None:
    """Remove hidden temporaries of posecore.records.atomic_write_bytes left by a kill."""
    if not folder.is_dir():
        return
    now = time.time()
    for p in folder.glob(pattern):
        try:
            if p.is_file() and now - p.stat().st_mtime >= min_age_s:
                p.unlink()
        except OSError:
            pass


def _pid_alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie, dead but not yet reaped, counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[:1] != ["Z"]


def clean_stale_tmp(base: str | Path | None = None) -> list[Path]:
    """Remove this user's `c2f-synth-<pid>` worker temp folders (see TMP_PREFIX) under the
    system temp folder (or `base`) whose run is gone, e.g. killed; returns them."""
    base = Path(base if base is not None else tempfile.gettempdir())
    removed: list[Path] = []
    try:
        entries = list(base.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = re.fullmatch(re.escape(TMP_PREFIX) + r"(\d+)", p.name)
        if m is None or int(m.group(1)) == os.getpid():
            continue
        try:
            st = p.lstat()
        except OSError:
            continue
        if not p.is_dir() or p.is_symlink() or st.st_uid != os.getuid():
            continue
        if not _pid_alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _worker_tmp_root() -> Path:
    """This run's fresh worker temp folder."""
    root = Path(tempfile.gettempdir()) / f"{TMP_PREFIX}{os.getpid()}"
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(mode=0o700)
    return root


def _check_synth_dataset(out: Path) -> None:
    """Refuse a dataset.json that is unreadable or was not written by `c2f synth`."""
    try:
        info = records.read_dataset_info(out)
    except records.RecordError as exc:
        raise ValueError(f"--out: {exc}") from None
    name = info.generator.get("name") if isinstance(info.generator, dict) else None
    if name != GENERATOR_NAME:
        raise ValueError(
            f"--out: {out} holds a dataset not made by {GENERATOR_NAME} (generator name "
            f"{name!r} in dataset.json); use a new folder"
        )


def prepare_out(out: Path, cfg: SynthConfig, pool: ModelPool, base_seed: int, split: str) -> None:
    """Check --out, then write (new dataset) or check and extend (resume, new split) its header.

    Refused, with a ValueError naming --out and nothing written: a file; a dataset.json that is
    unreadable or not made by `c2f synth`; one made with another config or seed
    (write_header); a non-empty folder without dataset.json (the user's files, which models/
    would overwrite), unless it is the header of a new dataset that a kill interrupted (it
    holds HEADER_MARKER), which is then written again.
    """
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} is a file, expected a dataset folder")
    check_output_dir(out, "--out")
    if (out / "dataset.json").is_file():
        _check_synth_dataset(out)
        write_header(out, cfg, pool, base_seed, split)
        (out / HEADER_MARKER).unlink(missing_ok=True)  # killed after dataset.json (written last)
        return
    # The marker or the lock file: a header being written by another shard now, or one a kill
    # interrupted; both are ours (write_header sorts them out under the lock).
    ours = (out / HEADER_MARKER).is_file() or (out / records.DATASET_LOCK).is_file()
    if out.is_dir() and not ours and any(out.iterdir()):
        raise ValueError(
            f"--out: {out} is not empty and holds no {GENERATOR_NAME} dataset (no dataset.json); "
            "use a new or empty folder"
        )
    try:
        out.mkdir(parents=True)  # exclusive: of shards starting together, one creates it
        created = True
    except FileExistsError:
        created = False
    except OSError as exc:
        raise ValueError(f"--out: cannot create {out} ({exc.strerror or exc})") from None
    try:
        write_header(out, cfg, pool, base_seed, split)
    except BaseException:
        if created and not (out / "dataset.json").exists():
            shutil.rmtree(out, ignore_errors=True)  # a failed new header leaves nothing
        raise


def _stop_workers(executor: ProcessPoolExecutor | None) -> None:
    """Kill an executor's worker processes now (not after their running scenes finish)."""
    if executor is None:
        return
    try:
        procs = list((getattr(executor, "_processes", None) or {}).values())
    except RuntimeError:  # changed size while copied: try once more
        procs = list((getattr(executor, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError, AttributeError):
            pass
    executor.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.join(5)
        except (OSError, ValueError, AssertionError):
            pass


def run(
    cfg: SynthConfig,
    out: str | Path,
    scenes: int,
    base_seed: int,
    workers: int = 1,
    split: str = "train",
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    device: str = "cpu",
) -> Summary:
    """Render scenes [0, scenes) of this shard into `out`; returns the summary.

    Bad input (see check_split, prepare_out) raises ValueError before anything is written.
    Any exception while rendering, KeyboardInterrupt included, kills the workers at once and
    removes their half-written scenes; finished scenes stay, so the same call resumes. Workers
    also die with this process however it ends (die_with_parent).
    """
    summaries = run_splits([(split, cfg)], out, scenes, base_seed, workers, shard, progress, device)
    return summaries[split]


def check_split_configs(jobs: list[tuple[str, SynthConfig]]) -> None:
    """Refuse (ValueError) the splits of one run unless they have distinct names and configs
    that differ in their occlusion settings only (one dataset, one model pool: write_header)."""
    if not jobs:
        raise ValueError("--split: expected at least one split")
    names = [name for name, _ in jobs]
    for name in names:
        check_split(name)
    if len(set(names)) != len(names):
        raise ValueError(f"--split: expected distinct split names, got {names}")
    plains = [to_plain(cfg) for _, cfg in jobs]
    for plain in plains:
        plain.pop("occlusion")
    for name, plain in zip(names[1:], plains[1:], strict=True):
        if plain != plains[0]:
            diff = sorted(
                k for k in set(plain) | set(plains[0]) if plain.get(k) != plains[0].get(k)
            )
            raise ValueError(
                f"--split {name}: the splits of one run may differ in their occlusion settings "
                f"only, this one differs from {names[0]} in {diff}"
            )


def _check_existing_splits(out: Path, jobs: list[tuple[str, SynthConfig]]) -> None:
    """Before anything is written: a split of `jobs` that `out`'s dataset.json holds with other
    occlusion settings is refused (ValueError), so no other split's header is added first."""
    if not (out / "dataset.json").is_file():
        return
    try:
        info = records.read_dataset_info(out)
    except records.RecordError:
        return  # prepare_out names the defect
    splits = info.generator.get("splits", {}) if isinstance(info.generator, dict) else {}
    for name, cfg in jobs:
        occlusion = to_plain(cfg)["occlusion"]
        if (
            isinstance(splits, dict)
            and splits.get(name, {}).get("occlusion", occlusion) != occlusion
        ):
            raise ValueError(f"--split {name}: exists with other occlusion settings in {out}")


class _Tally:
    """One split's counts while its scenes come back (finished into a Summary)."""

    def __init__(self, summary: Summary):
        self.summary = summary
        self.levels: Counter = Counter()
        self.dropped_at: Counter = Counter()
        self.cats: Counter = Counter()
        self.stage: Counter = Counter()
        self.passes = 0

    def add(self, res: SceneResult) -> None:
        s = self.summary
        if res.ok:
            s.rendered += 1
            s.images += res.images
            s.first_attempt += res.attempt == 0
            self.levels.update(str(v) for v in res.levels)
            self.cats.update(res.categories.values())
            self.stage.update(res.seconds)
            self.passes += res.label_passes
        else:
            s.dropped += 1
            if res.failed_level is not None:
                self.dropped_at[str(res.failed_level)] += 1

    def finish(self, wall_seconds: float) -> Summary:
        s = self.summary
        s.targets_per_level = dict(sorted(self.levels.items()))
        s.dropped_at_level = dict(sorted(self.dropped_at.items()))
        s.targets_per_category = dict(sorted(self.cats.items()))
        n = max(1, s.rendered)
        s.stage_seconds_per_scene = {k: v / n for k, v in sorted(self.stage.items())}
        s.seconds_per_scene = self.stage.get("total", 0.0) / n
        s.label_passes_per_scene = self.passes / n
        s.wall_seconds = wall_seconds
        return s


def run_splits(
    jobs: list[tuple[str, SynthConfig]],
    out: str | Path,
    scenes: int,
    base_seed: int,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    device: str = "cpu",
) -> dict[str, Summary]:
    """Render scenes [0, scenes) of this shard into each split of `jobs` ([(split, config)],
    configs differing in their occlusion settings only: check_split_configs) with one pool
    of workers; returns {split: Summary}, each written to its synth_summary file as `run`
    writes it (wall_seconds: the whole call's).

    The files are those of one `run` per split in the order of `jobs` (the splits' headers
    are added in that order, which fixes their scaled obj_ids): byte for byte, but for the
    summaries' timings. Errors and resume as `run`; bad input raises before anything is written.
    """
    from tqdm import tqdm

    t_start = time.perf_counter()
    out = Path(out)
    check_split_configs(jobs)
    cfg = jobs[0][1]
    check_user_assets(cfg.hdris, cfg.backdrops, cfg.textures, cfg.meshes, cfg.categories,
                      cfg.mesh_settings)  # fmt: skip
    device = probe_device(device)
    pool = build_pool(cfg, base_seed)
    _check_existing_splits(out, jobs)
    for split, split_cfg in jobs:
        prepare_out(out, split_cfg, pool, base_seed, split)
    for category, folder in pool.fallback.items():  # once, here: the workers rebuild the pool
        print(
            f"c2f synth: no mesh folder {folder} for {category!r}: using its built-in shapes",
            file=sys.stderr,
        )
    index, count = shard
    mine = [s for s in range(scenes) if s % count == index]
    tallies: dict[str, _Tally] = {}
    todo: list[tuple[str, int]] = []
    for split, _ in jobs:
        _clean_stale(out / split, shard)
        _remove_tmp_files(out, f".{_summary_name(split, shard)}.*.tmp")
        left = [
            s
            for s in mine
            if not (records.scene_dir(out, split, s) / "scene_gt_c2f.json").is_file()
        ]
        todo += [(split, s) for s in left]
        tallies[split] = _Tally(
            Summary(
                requested=len(mine),
                skipped_existing=len(mine) - len(left),
                skipped_meshes=len(pool.skipped),
            )
        )
    _remove_tmp_files(out, ".dataset.json.*.tmp", min_age_s=60.0)
    clean_stale_tmp()  # worker temp folders of killed runs, this one's or others'
    threads = max(1, (os.cpu_count() or 1) // max(1, workers))
    cfgs = dict(jobs)
    dropped = 0
    bar = tqdm(total=len(todo), desc="scenes", unit="scene", disable=not progress)
    # Workers are replaced every `restart_every` scenes (flat memory) by running the scenes in
    # chunks, each with a fresh executor: ProcessPoolExecutor's own max_tasks_per_child can
    # stop replacing workers on Python 3.11 and hang. A worker that dies (a Blender crash)
    # breaks its executor instead of hanging it; finished scenes are on disk, so re-running
    # the same command resumes. One pool serves every split: a worker's start (bpy, the
    # model pool) costs seconds, a tiny scene about one.
    chunk = max(1, workers) * cfg.restart_every
    tmp_root: Path | None = None
    try:
        tmp_root = _worker_tmp_root() if todo else None
        for c0 in range(0, len(todo), chunk):
            executor = None
            try:
                executor = ProcessPoolExecutor(
                    max_workers=max(1, workers),
                    mp_context=mp.get_context("spawn"),
                    initializer=_init_worker,
                    initargs=(
                        cfgs,
                        base_seed,
                        str(out),
                        threads,
                        os.getpid(),
                        str(tmp_root),
                        device,
                    ),  # fmt: skip
                )
                futures = {
                    executor.submit(_render_one, split, sid): (split, sid)
                    for split, sid in todo[c0 : c0 + chunk]
                }
                for fut in as_completed(futures):
                    split, sid = futures[fut]
                    where = f"scene {sid}" if len(jobs) == 1 else f"scene {sid} of {split}"
                    try:
                        res = fut.result()
                    except BrokenProcessPool:
                        raise WorkerDied(
                            f"a Blender worker died while rendering {where}; "
                            "finished scenes are kept: re-run the same command to resume"
                        ) from None
                    except DeviceUnavailable as exc:  # bad input: --device (exit 2)
                        raise ValueError(str(exc)) from None
                    except Exception as exc:  # a failed run (exit 1), never "bad input"
                        raise RuntimeError(f"{where} failed: {exc!r}") from exc
                    tallies[split].add(res)
                    dropped += not res.ok
                    bar.update(1)
                    elapsed = bar.format_dict["elapsed"] or 1e-9
                    bar.set_postfix(scenes_per_min=f"{60 * bar.n / elapsed:.1f}",
                                    dropped=dropped)  # fmt: skip
                executor.shutdown(wait=True)
            except BaseException:
                _stop_workers(executor)
                for split, _ in jobs:  # the killed workers' half-written scenes
                    _clean_stale(out / split, shard)
                raise
    finally:
        bar.close()
        if tmp_root is not None:
            shutil.rmtree(tmp_root, ignore_errors=True)
    wall = time.perf_counter() - t_start
    summaries = {split: tally.finish(wall) for split, tally in tallies.items()}
    for split, summary in summaries.items():
        records.atomic_write_json(out / _summary_name(split, shard), asdict(summary))
    return summaries


def _summary_name(split: str, shard: tuple[int, int]) -> str:
    """The file name of a split's (shard's) summary in the dataset folder."""
    return f"synth_summary_{split}_shard{shard[0]}of{shard[1]}.json"


__all__ = ["Summary", "WorkerDied", "check_split", "check_split_configs", "clean_stale_tmp",
           "drop_blender_script_paths", "prepare_out", "run", "run_splits",
           "write_header"]  # fmt: skip
