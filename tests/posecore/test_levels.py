"""Occlusion level bins of the dataset format (posecore.levels)."""

from posecore import levels


def test_level_of_bins():
    bins = levels.DEFAULT_LEVEL_BINS
    assert levels.level_of(0.0, bins) == 0
    assert levels.level_of(0.049, bins) == 0
    assert levels.level_of(0.1, bins) is None
    assert levels.level_of(0.2, bins) == 1
    assert levels.level_of(0.79, bins) == 3
    assert levels.level_of(0.85, bins) is None
