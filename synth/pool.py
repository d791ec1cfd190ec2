"""The model pool of a synthetic dataset: every mesh a scene may use, with its BOP obj_id.

The pool is a pure function of the config and the base seed, so every worker process and every
shard of a job array agrees on it: built-in categories get `instances_per_category` procedural
instances each (seeds derived from the base seed), user meshes one entry per file (a category
without a folder under `meshes` gets its built-in instances, the same as without `meshes`), and
generic occluder shapes a fixed set. Category cuboids (dataset.json) come from the instances used.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from synth.config import SynthConfig
from synth.generic_shapes import GENERIC_SHAPES, make_generic
from synth.objects import Instance
from synth.spec import MeshSource

GENERIC_CATEGORY = "generic"
GENERIC_SEEDS_PER_SHAPE = 2
#: instances of each occluder-only category
OCCLUDER_INSTANCES = 2


@dataclass(frozen=True)
class PoolEntry:
    """One model: its id, category, instance name, source and size (metres)."""

    obj_id: int
    category: str
    instance: str
    source: MeshSource
    extents: tuple[float, float, float]
    radius: float  # bounding sphere about the bounding-box centre


@dataclass(frozen=True)
class BuiltMesh:
    """Geometry ready for Blender: the Instance (synth.objects) with its parts and their
    material hints; vertices (V, 3) metres in the object frame, faces (F, 3)."""

    instance: Instance

    @property
    def vertices(self) -> np.ndarray:
        return np.asarray(self.instance.mesh.vertices, float)

    @property
    def faces(self) -> np.ndarray:
        return np.asarray(self.instance.mesh.faces)

    @property
    def part_ids(self) -> np.ndarray:
        return np.asarray(self.instance.part_ids, dtype=np.int64)

    @property
    def n_parts(self) -> int:
        return len(self.instance.part_names)


def build_mesh(source: MeshSource) -> BuiltMesh:
    """Rebuild an object's geometry from its source (cached per process)."""
    return _build_mesh_cached(
        source.kind, source.category, source.seed, source.path, source.shape, source.settings
    )


@lru_cache(maxsize=4096)  # a whole pool of 200 instances per category stays cached
def _build_mesh_cached(
    kind: str, category: str, seed: int, path: str, shape: str, settings: str
) -> BuiltMesh:
    if kind == "builtin":
        from synth.shapes import make_instance

        if shape:  # a requested sub-type (car_variants)
            if category == "car":
                from synth.shapes.car import make_car

                return BuiltMesh(make_car(seed, shape))
            return BuiltMesh(make_instance(category, seed, shape))
        return BuiltMesh(make_instance(category, seed))
    if kind == "generic":
        mesh = make_generic(shape, seed)
        parts = np.zeros(len(mesh.faces), np.int64)
        grey = np.array([[0.5, 0.5, 0.5]])
        inst = Instance(GENERIC_CATEGORY, f"{shape}_{seed}", mesh, parts, ("body",), ("generic",),
                        grey, shape)  # fmt: skip
        return BuiltMesh(inst)
    if kind == "user":
        from synth.objects import MeshSettings, load_user_instance

        ms = MeshSettings(**json.loads(settings)) if settings else None
        return BuiltMesh(load_user_instance(path, category, ms))
    raise ValueError(f"source.kind: expected builtin, generic or user, got {kind!r}")


class ModelPool:
    """All models of a dataset, keyed by obj_id; `skipped` lists unreadable user meshes,
    `fallback` {category: the folder looked for} the target categories that had no folder
    under `meshes` and so got their built-in shapes."""

    def __init__(self, entries: list[PoolEntry], skipped: tuple = (), fallback: dict | None = None):
        self.skipped = tuple(skipped)
        self.fallback: dict[str, Path] = dict(fallback or {})
        self.entries = {e.obj_id: e for e in entries}
        self.by_category: dict[str, list[PoolEntry]] = {}
        for e in entries:
            self.by_category.setdefault(e.category, []).append(e)

    def __getitem__(self, obj_id: int) -> PoolEntry:
        return self.entries[obj_id]

    def categories(self) -> list[str]:
        return sorted(self.by_category)


def _entry(obj_id: int, category: str, instance: str, source: MeshSource) -> PoolEntry:
    m = build_mesh(source)
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(m.vertices - centre, axis=1).max())
    return PoolEntry(obj_id, category, instance, source, tuple(float(x) for x in hi - lo), radius)


def builtin_source(cfg: SynthConfig, category: str, seed: int) -> MeshSource:
    """The source of a built-in instance. Cars draw their sub-type from `cfg.car_variants`:
    today's five (synth.shapes.VARIANTS["car"], in any order) are left to the shape's own
    draw, so pools made before the option are unchanged; any other list is drawn here, from
    a stream of the instance's seed."""
    from synth.shapes import VARIANTS

    variants = list(cfg.car_variants)
    if category != "car" or sorted(variants) == sorted(VARIANTS["car"]):
        return MeshSource("builtin", category, seed=seed)
    rng = np.random.default_rng([seed, 0xCA7])
    variant = variants[int(rng.integers(len(variants)))]
    return MeshSource("builtin", category, seed=seed, shape=variant)


def build_pool(cfg: SynthConfig, base_seed: int) -> ModelPool:
    """The model pool of `cfg` (deterministic for the base seed).

    Large pools are the way to show many instances (each obj_id needs its PLY in models/, so
    instances are not drawn fresh per scene) and stay cheap: 200 cars (222 entries with the
    occluders and generic shapes) build in about 4 s on the 2-core machine (20 ms a car), and
    models/ plus dataset.json take 0.5 s more (3.4 MB). Every worker builds the pool again
    when it starts, once per `restart_every` scenes."""
    entries: list[PoolEntry] = []
    skipped: tuple = ()
    user: dict[str, list[Instance]] = {}
    fallback: dict[str, Path] = {}
    if cfg.meshes is not None:
        # Reads every file once (corrupt ones are skipped with a warning and counted) and
        # fails early on a folder without a readable mesh. A category without a folder falls
        # back to its built-in shapes (the caller prints the notice: workers build the pool
        # too); one without built-in shapes cannot.
        from synth.objects import CATEGORIES, MeshSettings, load_user_meshes

        settings = {c: MeshSettings(**d) for c, d in cfg.mesh_settings.items()}
        read = load_user_meshes(
            cfg.meshes,
            settings or None,
            categories=list(cfg.categories),
            allow_unknown=True,
            missing_ok=True,
        )
        skipped, user, fallback = read.skipped, dict(read), read.missing
        for category, folder in fallback.items():
            if category not in CATEGORIES:
                raise ValueError(
                    f"category: no folder for {category!r}: missing {folder}, and {category!r} "
                    f"has no built-in shapes to fall back to (built-in: {list(CATEGORIES)})"
                )
    obj_id = 1
    for ci, category in enumerate(cfg.categories):
        if category in user:
            as_json = json.dumps(cfg.mesh_settings.get(category, {}), sort_keys=True)
            for inst in user[category]:
                path = Path(cfg.meshes or "") / category / inst.name
                src = MeshSource("user", category, path=str(path), settings=as_json)
                entries.append(_entry(obj_id, category, inst.name, src))
                obj_id += 1
            continue
        # Built-in shapes, seeded as without `meshes`: a fallback category gets the very
        # instances a built-in-only dataset of the same seed has.
        for k in range(cfg.instances_per_category):
            seed = int(np.random.SeedSequence([base_seed, 7919, ci, k]).generate_state(1)[0])
            src = builtin_source(cfg, category, seed)
            entries.append(_entry(obj_id, category, f"{category}_{k:03d}", src))
            obj_id += 1
    for ci, category in enumerate(cfg.occluder_categories):
        if category in cfg.categories and category not in user:
            continue  # already in the pool as a built-in target category
        for k in range(OCCLUDER_INSTANCES):
            seed = int(np.random.SeedSequence([base_seed, 104729, ci, k]).generate_state(1)[0])
            src = builtin_source(cfg, category, seed)
            entries.append(_entry(obj_id, category, f"{category}_occ{k:02d}", src))
            obj_id += 1
    for shape in GENERIC_SHAPES:
        for k in range(GENERIC_SEEDS_PER_SHAPE):
            src = MeshSource("generic", GENERIC_CATEGORY, seed=base_seed * 31 + k, shape=shape)
            entries.append(_entry(obj_id, GENERIC_CATEGORY, f"{shape}_{k}", src))
            obj_id += 1
    return ModelPool(entries, skipped, fallback)
