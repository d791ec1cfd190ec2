"""The seeded random draws every family makes: uniform sizes (metres, or degrees where a spec
says so), chances, picks and jittered colours (sRGB in [0, 1]), all from the one
np.random.Generator of an instance. The draw order is part of what a seed means: reordering
a generator's draws changes every instance it makes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _chance(rng: np.random.Generator, p: float) -> bool:
    return bool(rng.random() < p)


def _pick(rng: np.random.Generator, options: Sequence, p: Sequence[float] | None = None):
    return options[int(rng.choice(len(options), p=p))]


def _color(rng: np.random.Generator, palette: Sequence[tuple[float, float, float]], jitter=0.04):
    base = np.asarray(_pick(rng, palette), dtype=np.float64)
    return tuple(np.clip(base + rng.uniform(-jitter, jitter, 3), 0.0, 1.0))
