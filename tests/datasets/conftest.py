"""Fixtures of the dataset tests: the tiny source datasets (testing.source_datasets), built and
imported once per session."""

from __future__ import annotations

import pytest

from testing.source_datasets import build_bop, build_objectnet3d, build_occluded, build_pascal3d


@pytest.fixture(scope="session")
def sources(tmp_path_factory) -> dict:
    """All source fixtures, built once: {name: root path} plus expected values."""
    base = tmp_path_factory.mktemp("sources")
    p3d = base / "PASCAL3D+_release1.1"
    masks = build_pascal3d(p3d)
    build_objectnet3d(base / "ObjectNet3D")
    ratios = build_occluded(base / "OccludedPASCAL3D", p3d, masks)
    bop = build_bop(base / "bop")
    return {
        "pascal3d": p3d,
        "objectnet3d": base / "ObjectNet3D",
        "occluded": base / "OccludedPASCAL3D",
        "bop": base / "bop",
        "p3d_masks": masks,
        "occluded_ratios": ratios,
        "bop_expected": bop,
    }


@pytest.fixture(scope="session")
def imported(sources, tmp_path_factory) -> dict:
    """The fixtures imported once (read-only for the tests): {name: dataset root}."""
    from datasets.importers.bop import import_bop
    from datasets.importers.occluded_pascal3d import import_occluded_pascal3d
    from datasets.importers.pascal3d import import_pascal3d

    base = tmp_path_factory.mktemp("imported")
    out = {"pascal3d": base / "p3d"}
    out["pascal3d_summary"] = import_pascal3d(sources["pascal3d"], out["pascal3d"], split="train")
    out["occluded"] = base / "occ"
    out["occluded_summary"] = import_occluded_pascal3d(
        sources["occluded"], sources["pascal3d"], out["occluded"]
    )
    out["bop"] = base / "bop"
    out["bop_summary"] = import_bop(
        sources["bop"], out["bop"], split="test", category_map={1: "box"}, with_depth=True
    )
    return out
