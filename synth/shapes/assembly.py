"""The assembler every family builds with: `_Builder` collects closed pieces per part and
stacks them into one Instance; `_assemble` seeds an instance's random stream and runs a
generator into a fresh `_Builder`; `VARIANTS` lists the sub-types per category.

A leaf of the shape modules: the family modules and `builder` (the registry and
`make_instance`) import it, it imports none of them.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y, x = y cross z;
`_Builder.build` puts the origin at the bounding-box centre. Each face carries a part id;
parts are material slots for the renderer, with a material kind (synth.objects.MATERIAL_KINDS)
and a base colour.
"""

from __future__ import annotations

import numbers
import zlib
from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from synth.objects import Instance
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


def _check_seed(seed: int) -> None:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")


def _assemble(category: str, seed: int, variant: str | None, generator: _GeneratorFn) -> Instance:
    """Run `generator` for (category, seed) into a new _Builder and build the Instance named
    f"{variant}_{seed}". The stream is seeded with (seed, crc32(category)), so car 3 and chair 3
    are independent; the variant is drawn from VARIANTS[category] first, even when `variant`
    forces another (the stream stays aligned: the same seed gives the same proportions whatever
    the variant). Arguments are checked by the callers."""
    rng = np.random.default_rng([int(seed), zlib.crc32(category.encode())])
    drawn = _pick(rng, VARIANTS[category])
    chosen = drawn if variant is None else variant
    b = _Builder()
    generator(rng, b, chosen)
    return b.build(category, f"{chosen}_{int(seed)}", chosen)
