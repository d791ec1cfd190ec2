"""Occlusion levels of the dataset format: the occ_ratio bins that name L0-L3.

A target's level is the bin that holds its occlusion ratio (docs/design.md, "Dataset format").
The default bins follow Occluded PASCAL3D+: L0 under 5%, L1 20-40%, L2 40-60%, L3 60-80%;
an occ_ratio between bins has no level (None).
"""

from __future__ import annotations

__all__ = ["DEFAULT_LEVEL_BINS", "level_of"]

#: level -> [lo, hi) bin of occ_ratio (a share of the full silhouette inside the image).
DEFAULT_LEVEL_BINS: dict[int, tuple[float, float]] = {
    0: (0.0, 0.05),
    1: (0.2, 0.4),
    2: (0.4, 0.6),
    3: (0.6, 0.8),
}


def level_of(occ_ratio: float, bins: dict[int, tuple[float, float]]) -> int | None:
    """The level whose [lo, hi) bin holds occ_ratio, or None between bins."""
    for lvl in sorted(bins):
        lo, hi = bins[lvl]
        if lo <= occ_ratio < hi:
            return lvl
    return None
