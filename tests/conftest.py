import importlib.util
import os

# Waiting OpenMP threads must not spin: with other busy processes on 2 cores, spinning makes
# torch up to 30x slower (measured). Set before torch is imported anywhere.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
import pytest

#: What `pip install` line provides bpy (pyproject: the synth extra).
BPY_INSTALL = "pip install -e '.[synth]'"


def in_ci(environ=os.environ) -> bool:
    """Whether this is a CI run: the CI variable is "true" or "1" (as CI services set it)."""
    return environ.get("CI", "").strip().lower() in ("true", "1")


def bpy_decision(has_bpy: bool, ci: bool) -> str:
    """What happens to the tests marked bpy: "run" where bpy is installed; "skip" where it is
    absent on a developer's machine; "fail" where it is absent in CI, which must run them."""
    if has_bpy:
        return "run"
    return "fail" if ci else "skip"


def has_bpy() -> bool:
    """Whether bpy is importable (found without importing it: that takes seconds)."""
    return importlib.util.find_spec("bpy") is not None


#: set on a bpy test that must fail at setup (CI without bpy)
BPY_MISSING_IN_CI = pytest.StashKey[bool]()


def pytest_collection_modifyitems(config, items):
    marked = [item for item in items if item.get_closest_marker("bpy") is not None]
    if not marked:
        return
    decision = bpy_decision(has_bpy(), in_ci())
    if decision == "skip":
        skip = pytest.mark.skip(reason=f"bpy is not installed ({BPY_INSTALL}); CI runs these")
        for item in marked:
            item.add_marker(skip)
    elif decision == "fail":
        for item in marked:
            item.stash[BPY_MISSING_IN_CI] = True


def pytest_runtest_setup(item):
    if item.stash.get(BPY_MISSING_IN_CI, False):
        pytest.fail(
            f"bpy is not installed, and CI={os.environ.get('CI')!r} runs every bpy test: "
            f"{BPY_INSTALL}",
            pytrace=False,
        )


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
