"""The training index: which labelled objects of which datasets a run trains and validates on,
and the per-step sample keys drawn over them.

`build_index` scans every source's train (and val) split for usable objects (a pose in front
of the camera, a role in data.roles, a known category, some visible pixels) and fixes one
cuboid per category (the first source's; other sources' translations are scaled onto it).
`StepSampler` draws the `SampleKey`s of each optimiser step from (config seed, step,
micro-batch, rank) alone, so the data order does not depend on where a run was resumed;
`validation_keys` is the fixed validation list.

Validation never depends on the training seed, so that runs of one recipe with other seeds are
scored on the same images (their figures are comparable): the images come from `data.val_sources`
(`c2f train --val DIR`: every split named `data.val_split` or `<val_split>_*`, e.g. the demo's
val_L0 .. val_L3), else from each training source's `val_split`, else from a hold-out of the
training images drawn by a hash of each image's scene and id alone; `validation_keys` picks
among them with a fixed generator (VAL_SEED). The samples themselves are made by
`train.data.ObjectSampleDataset`.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from torch.utils.data import Sampler

from posecore import records
from train.config import DataConfig, DataSource

__all__ = [
    "DataError",
    "ObjectRef",
    "SampleKey",
    "SourceIndex",
    "StepSampler",
    "TrainIndex",
    "build_index",
    "category_of",
    "validation_keys",
]


class DataError(ValueError):
    """The training data cannot be used (no dataset, no labelled object, ...)."""


@dataclass(frozen=True)
class ObjectRef:
    """One labelled object: scene folder, image id, index in scene_gt (gt_id), category."""

    scene: str
    im_id: int
    gt_id: int
    category: str


@dataclass
class SourceIndex:
    """One dataset folder's usable objects.

    Attributes:
        scale: factor from this dataset's length unit to the category cuboid's (the first
            dataset that defines the category); poses' translations are multiplied by it.
    """

    name: str
    path: Path
    weight: float
    info: records.DatasetInfo
    train: list[ObjectRef] = field(default_factory=list)
    val: list[ObjectRef] = field(default_factory=list)
    scale: dict[str, float] = field(default_factory=dict)


@dataclass
class TrainIndex:
    """All sources and the cuboid (lower (3,), upper (3,)) of every trained category."""

    sources: list[SourceIndex]
    cuboids: dict[str, tuple[list[float], list[float]]]
    length_unit: str

    @property
    def categories(self) -> list[str]:
        return sorted(self.cuboids)


@dataclass(frozen=True)
class SampleKey:
    """What a DataLoader asks the dataset for: object `index` of source `source` (of the
    dataset's part, train or val), made with generator seed `seed`."""

    source: int
    index: int
    seed: int


# --------------------------------------------------------------------------- index


def category_of(obj: records.ObjectRecord, info: records.DatasetInfo) -> str:
    """The object's category: its scene_gt_c2f label, else its model's in dataset.json
    (RecordError for a model dataset.json does not know)."""
    if obj.c2f is not None and obj.c2f.category:
        return obj.c2f.category
    return info.category_of(obj.obj_id)


#: The generator seed of the validation list and of its samples: fixed, not the training seed.
VAL_SEED = 0


def _held_out(scene: str, im_id: int, share: float) -> bool:
    """Deterministic per-image hold-out draw (an image is wholly train or wholly val), from the
    image's scene folder name and id alone: the same images for every training seed."""
    # sha256, not crc32: crc32 is linear, so images of one im_id in scenes whose names differ
    # in a digit land close together (a ladder's im_id is its level: whole levels held out).
    digest = hashlib.sha256(f"{Path(scene).name}:{im_id}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64 < share


def _val_splits(path: Path, val_split: str) -> list[str]:
    """The validation splits of a `data.val_sources` dataset: `val_split` itself and every
    `<val_split>_*` split (e.g. val_L0 .. val_L3), sorted."""
    if not val_split:
        return []
    return sorted(
        d.name
        for d in path.iterdir()
        if d.is_dir() and (d.name == val_split or d.name.startswith(val_split + "_"))
    )


def _scan_split(
    src: SourceIndex, split: str, wanted: set[str] | None, roles: list[str]
) -> list[ObjectRef]:
    refs: list[ObjectRef] = []
    try:
        scenes = records.list_scenes(src.path, split)
    except records.RecordError:
        return refs
    for scene in scenes:
        try:
            frames = records.read_scene_labels(scene)
        except records.RecordError as exc:
            warnings.warn(f"skipping scene {scene}: {exc}", stacklevel=3)
            continue
        for fr in frames:
            for gt_id, obj in enumerate(fr.objects):
                if obj.cam_from_obj is None or obj.cam_from_obj[2, 3] <= 0:
                    continue
                role = obj.c2f.role if obj.c2f is not None else "target"
                if role not in roles:
                    continue
                try:
                    cat = category_of(obj, src.info)
                except records.RecordError as exc:
                    warnings.warn(f"skipping {scene} im {fr.im_id} gt {gt_id}: {exc}", stacklevel=3)
                    continue
                if cat not in src.info.categories:
                    warnings.warn(
                        f"skipping {scene} im {fr.im_id} gt {gt_id}: category {cat!r} is not "
                        f"in {src.path / 'dataset.json'}",
                        stacklevel=3,
                    )
                    continue
                if wanted is not None and cat not in wanted:
                    continue
                if obj.info is not None and obj.info.px_count_visib == 0:
                    continue
                refs.append(ObjectRef(str(scene), fr.im_id, gt_id, cat))
    return refs


def _open_source(s: DataSource, flag: str, weight: float) -> SourceIndex:
    """A DataSource's folder and dataset.json; DataError naming the flag and folder."""
    path = Path(s.path)
    if not (path / "dataset.json").is_file():
        raise DataError(f"{flag} {path}: no dataset.json (not a dataset folder)")
    try:
        info = records.read_dataset_info(path)
    except records.RecordError as exc:
        raise DataError(f"{flag} {path}: {exc}") from None
    return SourceIndex(s.name or path.name, path, weight, info)


def build_index(cfg: DataConfig) -> TrainIndex:
    """Scan every source's train (and val) split for usable objects; `data.val_sources`
    come last in `sources`, with weight 0 and no training objects (never drawn by
    StepSampler), and are then the only validation data.

    Raises DataError: no source; a source without dataset.json; a requested category with
    no labelled object in any source; no usable object at all; a val source with no
    validation object of a trained category.
    """
    if not cfg.sources:
        raise DataError("data.sources: no dataset given (use --data DIR)")
    sources = [_open_source(s, "--data", s.weight) for s in cfg.sources]
    wanted = set(cfg.categories) if cfg.categories else None
    if wanted:
        for c in sorted(wanted):
            if not any(c in src.info.categories for src in sources):
                raise DataError(
                    f"data.categories: {c!r} is not a category of any dataset "
                    f"({', '.join(str(s.path) for s in sources)})"
                )
    any_val_split = False
    for src in sources:
        src.train = _scan_split(src, cfg.split, wanted, cfg.roles)
        own_val = cfg.val_split and not cfg.val_sources
        val = _scan_split(src, cfg.val_split, wanted, cfg.roles) if own_val else []
        if val:
            any_val_split = True
        src.val = val
    if not any_val_split and not cfg.val_sources and cfg.val_holdout > 0:
        for src in sources:
            keep = [r for r in src.train if not _held_out(r.scene, r.im_id, cfg.val_holdout)]
            src.val = [r for r in src.train if _held_out(r.scene, r.im_id, cfg.val_holdout)]
            # A tiny dataset keeps at least one training object.
            src.train = keep if keep else src.train
    found: dict[str, int] = {}
    for src in sources:
        for r in src.train:
            found[r.category] = found.get(r.category, 0) + 1
    where = ", ".join(f"{s.path}/{cfg.split}" for s in sources)
    if wanted:
        missing = sorted(c for c in wanted if c not in found)
        if missing:
            raise DataError(
                f"data.categories: no labelled object of {missing} (role in {cfg.roles}) in {where}"
            )
    if not found:
        raise DataError(f"no labelled object (role in {cfg.roles}) to train on in {where}")
    # Canonical cuboid per category: the first source (in --data order) that has objects of it.
    cuboids: dict[str, tuple[list[float], list[float]]] = {}
    unit = ""
    for src in sources:
        cats = {r.category for r in src.train}
        for cat in sorted(cats):
            ci = src.info.categories[cat]
            if cat not in cuboids:
                cuboids[cat] = (list(ci.cuboid_lower), list(ci.cuboid_upper))
                unit = unit or src.info.length_unit
                src.scale[cat] = 1.0
                continue
            ref = np.subtract(cuboids[cat][1], cuboids[cat][0])
            ext = np.subtract(ci.cuboid_upper, ci.cuboid_lower)
            ratio = ref / ext
            scale = float(np.exp(np.log(ratio).mean()))
            if np.abs(ratio / scale - 1).max() > 0.05:
                warnings.warn(
                    f"{src.path}: the {cat!r} cuboid {ext.round(3).tolist()} is not a uniform "
                    f"scaling of the first dataset's {ref.round(3).tolist()}; using scale "
                    f"{scale:.4g}",
                    stacklevel=2,
                )
            src.scale[cat] = scale
    # Held-out images may show a category of this source that trains only elsewhere (scale it
    # onto that cuboid) or nowhere (nothing to validate: drop those objects).
    for src in sources:
        src.val = [r for r in src.val if r.category in cuboids]
        for cat in sorted({r.category for r in src.val} - set(src.scale)):
            src.scale[cat] = _scale_onto(cuboids[cat], src.info.categories[cat])
    # Sources with no object of any trained category get no samples.
    sources = [s for s in sources if s.train]
    for s in cfg.val_sources:
        sources.append(_val_source(s, cfg, cuboids))
    return TrainIndex(sources, cuboids, unit)


def _val_source(s: DataSource, cfg: DataConfig, cuboids: dict) -> SourceIndex:
    """A `data.val_sources` dataset: its validation splits' objects of the trained categories,
    translations scaled onto the trained cuboids (as build_index scales training sources)."""
    src = _open_source(s, "--val", 0.0)
    splits = _val_splits(src.path, cfg.val_split)
    for split in splits:
        src.val += _scan_split(src, split, set(cuboids), cfg.roles)
    if not src.val:
        raise DataError(
            f"--val {src.path}: no labelled object of {sorted(cuboids)} (role in {cfg.roles}) "
            f"in a split named {cfg.val_split!r} or {cfg.val_split + '_*'!r} (found "
            f"{splits or 'none'})"
        )
    for cat in sorted({r.category for r in src.val}):
        src.scale[cat] = _scale_onto(cuboids[cat], src.info.categories[cat])
    return src


def _scale_onto(cuboid: tuple[list[float], list[float]], ci) -> float:
    """The factor taking a dataset's translations of a category (its cuboid info `ci`) onto the
    trained cuboid (lower, upper): the geometric mean of the extents' ratios."""
    ratio = np.subtract(cuboid[1], cuboid[0]) / np.subtract(ci.cuboid_upper, ci.cuboid_lower)
    return float(np.exp(np.log(ratio).mean()))


# --------------------------------------------------------------------------- sampling


class StepSampler(Sampler[list[SampleKey]]):
    """Batches of SampleKeys for optimiser steps [start_step, end_step), `accumulate` batches
    per step, this rank's share. Each batch is drawn from its own generator seeded with
    (seed, step, micro-batch, rank): the order does not depend on where a run was resumed.

    One category: the source of each sample is drawn with the sources' weights, the object
    uniformly in it. Several categories (docs/method.md section 3, "Several categories"): each
    category gets an equal share of every batch whatever its number of objects, the batch's
    slots going round a random permutation of the categories (so each category has
    floor(B / n) or ceil(B / n) slots, and a batch smaller than n holds distinct ones); a
    slot's source is drawn among the sources holding objects of its category with their
    weights, the object uniformly among that source's objects of the category.

    draws > 0 (data.feature_cache_draws): a sample's seed is one of its object's `draws` fixed
    seeds, picked at random, instead of a fresh one; draws 0 leaves every batch as before.
    """

    def __init__(
        self,
        index: TrainIndex,
        batch_size: int,
        accumulate: int,
        start_step: int,
        end_step: int,
        seed: int,
        rank: int = 0,
        draws: int = 0,
    ) -> None:
        self.sizes = np.array([len(s.train) for s in index.sources])
        self.draws = int(draws)
        w = np.array([s.weight for s in index.sources], float)
        self.p = w / w.sum()
        self.batch_size, self.accumulate = int(batch_size), int(accumulate)
        self.start_step, self.end_step = int(start_step), int(end_step)
        self.seed, self.rank = int(seed), int(rank)
        # Several categories: per category (sorted), the sources holding its objects, their
        # draw probabilities and each one's indices of the category's objects.
        self.by_category: list[tuple[np.ndarray, np.ndarray, list[np.ndarray]]] = []
        if len(index.categories) > 1:
            for cat in index.categories:
                srcs, weights, members = [], [], []
                for si, s in enumerate(index.sources):
                    idx = np.array([i for i, r in enumerate(s.train) if r.category == cat])
                    if idx.size and s.weight > 0:
                        srcs.append(si)
                        weights.append(s.weight)
                        members.append(idx)
                w = np.array(weights, float)
                self.by_category.append((np.array(srcs), w / w.sum(), members))

    def __len__(self) -> int:
        return max(0, self.end_step - self.start_step) * self.accumulate

    def batch(self, step: int, micro: int) -> list[SampleKey]:
        rng = np.random.default_rng([self.seed, 1, step, micro, self.rank])
        if self.by_category:
            return self._balanced_batch(rng)
        src = rng.choice(len(self.p), size=self.batch_size, p=self.p)
        keys = []
        for s in src:
            idx = int(rng.integers(0, self.sizes[s]))
            keys.append(SampleKey(int(s), idx, self._sample_seed(rng, int(s), idx)))
        return keys

    def _sample_seed(self, rng: np.random.Generator, source: int, index: int) -> int:
        """The sample's generator seed: a fresh one (draws 0), or the seed of one of the
        object's `draws` fixed augmentations, the same for every step and rank that draws it
        (so that train.feature_cache can reuse what it made)."""
        if not self.draws:
            return int(rng.integers(0, 2**63 - 1))
        draw = int(rng.integers(0, self.draws))
        fixed = np.random.default_rng([self.seed, 3, source, index, draw])
        return int(fixed.integers(0, 2**63 - 1))

    def _balanced_batch(self, rng: np.random.Generator) -> list[SampleKey]:
        """A batch with an equal share per category (class docstring)."""
        n = len(self.by_category)
        order = rng.permutation(n)
        keys = []
        for slot in range(self.batch_size):
            srcs, p, members = self.by_category[int(order[slot % n])]
            j = int(rng.choice(len(srcs), p=p))
            idx = int(members[j][int(rng.integers(0, len(members[j])))])
            keys.append(SampleKey(int(srcs[j]), idx, self._sample_seed(rng, int(srcs[j]), idx)))
        return keys

    def __iter__(self) -> Iterator[list[SampleKey]]:
        for step in range(self.start_step, self.end_step):
            for micro in range(self.accumulate):
                yield self.batch(step, micro)


def validation_keys(index: TrainIndex, max_images: int) -> list[SampleKey]:
    """The fixed list of validation samples: up to max_images of all sources' `val` objects,
    a uniform draw by the fixed generator VAL_SEED (the same for every training seed), in
    index order (keys into each source's `val` list)."""
    pool = [(si, i) for si, s in enumerate(index.sources) for i in range(len(s.val))]
    if not pool:
        return []
    rng = np.random.default_rng([VAL_SEED, 2])
    order = rng.permutation(len(pool))[:max_images]
    return [SampleKey(pool[j][0], pool[j][1], VAL_SEED) for j in sorted(order)]
