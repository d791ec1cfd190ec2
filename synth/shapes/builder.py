"""The assembler and the public entry point: `_Builder` collects closed pieces per part and
stacks them into one Instance; `make_instance(category, seed)` seeds a random stream and runs
the category's generator (the registry `_generators`, which imports the family modules on
first use); `VARIANTS` lists the sub-types per category.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y, x = y cross z;
`_Builder.build` puts the origin at the bounding-box centre. Each face carries a part id;
parts are material slots for the renderer, with a material kind (synth.objects.MATERIAL_KINDS)
and a base colour.
"""

from __future__ import annotations

import functools
import numbers
import zlib
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from synth.objects import CATEGORIES, Instance
from synth.shapes.draws import _pick

# The sub-types each generator draws from (uniformly), per category.
VARIANTS: dict[str, tuple[str, ...]] = {
    "aeroplane": ("airliner", "regional", "light", "fighter"),
    "bicycle": ("road", "mountain", "city", "bmx"),
    "boat": ("motorboat", "sailboat", "rowboat", "ship"),
    "bottle": ("wine", "beer", "water", "spirits"),
    "bus": ("city", "coach", "double", "minibus"),
    "car": ("sedan", "hatchback", "coupe", "suv", "pickup"),
    "chair": ("dining", "office", "cantilever", "armchair"),
    "diningtable": ("rectangular", "square", "round", "oval", "trestle"),
    "motorbike": ("sport", "cruiser", "dirt", "scooter"),
    "sofa": ("loveseat", "three_seater", "chaise", "modern"),
    "train": ("diesel", "highspeed", "steam", "metro"),  # railway trains (railway_train)
    "tvmonitor": ("tv_stand", "tv_feet", "wall", "monitor", "crt"),
}


class _Builder:
    """Collects pieces per part, then stacks them into one Instance centred on its box."""

    def __init__(self) -> None:
        self._names: list[str] = []
        self._materials: list[str] = []
        self._colors: list[tuple[float, float, float]] = []
        self._pieces: list[tuple[int, trimesh.Trimesh]] = []

    def part(self, name: str, material: str, color) -> str:
        """Declare a part (the first declaration of a name wins) and return its name."""
        if name not in self._names:
            self._names.append(name)
            self._materials.append(material)
            self._colors.append(tuple(float(c) for c in color))
        return name

    def add(self, name: str, *meshes: trimesh.Trimesh | Sequence[trimesh.Trimesh]) -> None:
        i = self._names.index(name)
        for m in meshes:
            for piece in m if isinstance(m, list | tuple) else (m,):
                self._pieces.append((i, piece))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo (3,), hi (3,)) of the pieces added so far (to size parts that must clear them)."""
        v = np.concatenate([m.vertices for _, m in self._pieces])
        return v.min(axis=0), v.max(axis=0)

    def build(self, category: str, name: str, variant: str) -> Instance:
        used = sorted({i for i, _ in self._pieces})
        remap = {old: new for new, old in enumerate(used)}
        verts, faces, ids = [], [], []
        offset = 0
        for i, m in self._pieces:
            verts.append(np.asarray(m.vertices, dtype=np.float64))
            faces.append(np.asarray(m.faces, dtype=np.int64) + offset)
            ids.append(np.full(len(m.faces), remap[i], dtype=np.int64))
            offset += len(m.vertices)
        v = np.concatenate(verts)
        v -= (v.min(axis=0) + v.max(axis=0)) / 2.0  # origin at the bounding-box centre
        return Instance(
            category=category,
            name=name,
            mesh=trimesh.Trimesh(v, np.concatenate(faces), process=False),
            part_ids=np.concatenate(ids),
            part_names=tuple(self._names[i] for i in used),
            part_materials=tuple(self._materials[i] for i in used),
            part_colors=np.array([self._colors[i] for i in used], dtype=np.float64),
            variant=variant,
        )


_GeneratorFn = Callable[[np.random.Generator, _Builder, str], None]


@functools.cache
def _generators() -> dict[str, _GeneratorFn]:
    """category -> its family's generator. The family modules import this one (for _Builder),
    so they are imported here, on first use, rather than at the top (no import cycle)."""
    from synth.shapes.aeroplane import _aeroplane
    from synth.shapes.bicycle import _bicycle
    from synth.shapes.boat import _boat
    from synth.shapes.bottle import _bottle
    from synth.shapes.bus import _bus
    from synth.shapes.car import _car
    from synth.shapes.diningtable import _diningtable
    from synth.shapes.motorbike import _motorbike
    from synth.shapes.railway_train import _railway_train
    from synth.shapes.seating import _chair, _sofa
    from synth.shapes.tvmonitor import _tvmonitor

    return {
        "aeroplane": _aeroplane,
        "bicycle": _bicycle,
        "boat": _boat,
        "bottle": _bottle,
        "bus": _bus,
        "car": _car,
        "chair": _chair,
        "diningtable": _diningtable,
        "motorbike": _motorbike,
        "sofa": _sofa,
        "train": _railway_train,
        "tvmonitor": _tvmonitor,
    }


def make_instance(category: str, seed: int, variant: str | None = None) -> Instance:
    """A procedural instance of `category` in its object frame (metres), deterministic for
    (category, seed, variant).

    Args:
        category: one of CATEGORIES.
        seed: any integer >= 0 (e.g. from np.random.SeedSequence(...).generate_state).
        variant: one of VARIANTS[category] to force a sub-type; default: drawn from the seed
            (the same seed then gives the same proportions whatever the variant).

    Returns:
        Instance with name f"{variant}_{seed}", part ids per face and per-part material hints.
    """
    if category not in _generators():
        raise ValueError(f"category: expected one of {CATEGORIES}, got {category!r}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    if variant is not None and variant not in VARIANTS[category]:
        raise ValueError(f"variant: expected one of {VARIANTS[category]}, got {variant!r}")
    # One stream per (seed, category): the category key keeps car 3 and chair 3 independent.
    rng = np.random.default_rng([int(seed), zlib.crc32(category.encode())])
    drawn = _pick(rng, VARIANTS[category])  # drawn even when forced: the stream stays aligned
    chosen = drawn if variant is None else variant
    b = _Builder()
    _generators()[category](rng, b, chosen)
    return b.build(category, f"{chosen}_{int(seed)}", chosen)
