"""The public entry point and the category registry: `make_instance(category, seed)` checks
its arguments and assembles the category's instance with its family's generator
(`_GENERATORS`). The registry points one way: this module imports every family module, and
the families import only the shared modules (`assembly`, `primitives`, `parts`, `palette`,
`draws`), never this one.

Object frame (docs/design.md "Conventions"), metres: z up, front toward -y, x = y cross z;
the origin at the bounding-box centre (`assembly._Builder.build`).
"""

from __future__ import annotations

from synth.objects import CATEGORIES, Instance
from synth.shapes.aeroplane import _aeroplane
from synth.shapes.assembly import VARIANTS, _assemble, _check_seed, _GeneratorFn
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

__all__ = ["VARIANTS", "make_instance"]

#: category -> its family's generator
_GENERATORS: dict[str, _GeneratorFn] = {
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
    if category not in _GENERATORS:
        raise ValueError(f"category: expected one of {CATEGORIES}, got {category!r}")
    _check_seed(seed)
    if variant is not None and variant not in VARIANTS[category]:
        raise ValueError(f"variant: expected one of {VARIANTS[category]}, got {variant!r}")
    return _assemble(category, seed, variant, _GENERATORS[category])
