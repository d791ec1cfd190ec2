import importlib.util
import inspect
import os
import re
import sys

# Waiting OpenMP threads must not spin: with other busy processes on 2 cores, spinning makes
# torch up to 30x slower (measured). Set before torch is imported anywhere.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pathlib import Path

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


#: Rough cost of a test for the parallel schedule (seconds on 2 cores): slow-marked tests
#: take 3 s to 2 minutes (the longest say so: @pytest.mark.slow(seconds=S)), bpy ones start
#: Blender workers, the rest take well under a second.
COST_SLOW, COST_BPY, COST_OTHER = 10.0, 4.0, 0.3
SHARED_SCOPES = ("module", "class", "package")


def _unit(item) -> tuple[str, bool]:
    """(the scheduling unit of a test, whether it is a whole file): the test's file where the
    test uses a module-, class- or package-scoped fixture, else the test itself."""
    defs = getattr(item, "_fixtureinfo", None)
    shared = defs is not None and any(
        d[-1].scope in SHARED_SCOPES for d in defs.name2fixturedefs.values() if d
    )
    return (item.nodeid.split("::")[0], True) if shared else (item.nodeid, False)


def imports_bpy_in_process(item) -> bool:
    """Whether a test imports bpy into pytest's own process: a line `import bpy` in its
    function (tests/synth/test_drop.py's Bullet tests). Such a process keeps bpy in sys.modules,
    which tests asserting that c2f synth imports bpy in its workers only cannot tell apart."""
    fn = getattr(item, "function", None)
    try:
        source = inspect.getsource(fn) if fn is not None else ""
    except (OSError, TypeError):
        return False
    return re.search(r"^\s*import bpy\s*$", source, re.MULTILINE) is not None


def schedule_for_workers(items: list) -> None:
    """Order and group the tests for pytest-xdist (`make test`: -n 2 --dist loadgroup
    --no-loadscope-reorder), in place.

    - A test file whose tests share a module- or class-scoped fixture (a rendered dataset, a
      trained checkpoint) is one unit (xdist_group = the file), so that the fixture is made
      once, on one worker; every other test is a unit of its own.
    - Units run heaviest first (the sum of COST_* over their tests), so that the long
      end-to-end tests start at once and the many short ones fill the gaps: neither worker
      is left alone with a two-minute test at the end.
    - Units holding a test that imports bpy in pytest's process (imports_bpy_in_process) run
      after all others (each worker runs the units it is given in order).
    Deterministic, so every worker collects the same order (xdist requires it).
    """
    unit_of: dict[int, str] = {}
    cost: dict[str, float] = {}
    first: dict[str, int] = {}
    late: set[str] = set()
    for i, item in enumerate(items):
        unit, shared = _unit(item)
        if shared:
            item.add_marker(pytest.mark.xdist_group(unit))
        unit_of[id(item)] = unit
        c = COST_OTHER
        slow = item.get_closest_marker("slow")
        if slow is not None:  # @pytest.mark.slow(seconds=S) where it is known to be long
            c += float(slow.kwargs.get("seconds", COST_SLOW))
        if item.get_closest_marker("bpy") is not None:
            c += COST_BPY
            if imports_bpy_in_process(item):
                late.add(unit)
        cost[unit] = cost.get(unit, 0.0) + c
        first.setdefault(unit, i)
    order = {id(item): i for i, item in enumerate(items)}
    items.sort(key=lambda it: (unit_of[id(it)] in late, -cost[unit_of[id(it)]],
                               first[unit_of[id(it)]], order[id(it)]))  # fmt: skip


def bpy_importers_last(items: list) -> None:
    """Without xdist: the units (_unit) holding a test that imports bpy in pytest's process
    moved after all other tests, in place, every test's order otherwise kept."""
    late = {_unit(it)[0] for it in items if imports_bpy_in_process(it)}
    if late:
        items.sort(key=lambda it: _unit(it)[0] in late)  # stable


def pytest_collection_modifyitems(config, items):
    # bpy imported into pytest's process stays there (and in every spawned child's sys.path:
    # _no_bpy_scripts_on_sys_path), so the tests that do so run last, without xdist too
    if hasattr(config, "workerinput"):  # collected in a worker of pytest-xdist (-n N)
        schedule_for_workers(items)
    elif config is not None:
        bpy_importers_last(items)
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


@pytest.fixture(autouse=True)
def _no_bpy_scripts_on_sys_path():
    """Take bpy's scripts folders back off sys.path after a test that imported bpy in pytest's
    own process (tests/synth/test_drop.py's Bullet tests). They hold a Python package `bpy`
    (bpy/5.0/scripts/modules/bpy) that shadows the bpy module in a process that the
    multiprocessing `spawn` start method makes afterwards (it gets the parent's sys.path), and
    there `import bpy` failed with "No module named '_bpy'": every later in-process
    synth.pipeline.run of that pytest process (or xdist worker) lost its Blender worker.
    synth.pipeline's workers now take them off themselves before importing bpy
    (drop_blender_script_paths, tests/synth/test_worker_sys_path.py); this keeps pytest's own
    process as it was for the tests after, whatever else they spawn. The bpy already imported
    here keeps working."""
    before = set(sys.path)
    yield
    sys.path[:] = [p for p in sys.path if p in before or "bpy" not in Path(p).parts]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
