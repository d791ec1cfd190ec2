"""The rule of tests/conftest.py for tests marked bpy: skipped only where bpy is absent outside
CI; in CI (CI=true or 1) they run, and fail loudly when bpy is missing."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"


@pytest.fixture(scope="module")
def rules():
    spec = importlib.util.spec_from_file_location("tests_root_conftest", CONFTEST)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("has_bpy", "ci", "decision"),
    [(True, False, "run"), (True, True, "run"), (False, False, "skip"), (False, True, "fail")],
)
def test_bpy_tests_are_skipped_only_without_bpy_outside_ci(rules, has_bpy, ci, decision):
    assert rules.bpy_decision(has_bpy, ci) == decision


@pytest.mark.parametrize(
    ("value", "ci"),
    [("true", True), ("TRUE", True), ("1", True), (" true\n", True), ("false", False),
     ("0", False), ("", False), ("yes", False), (None, False)],
)  # fmt: skip
def test_ci_is_true_or_1(rules, value, ci):
    environ = {} if value is None else {"CI": value}
    assert rules.in_ci(environ) is ci


class _Item:
    """What the hooks use of a pytest item: its bpy marker, add_marker and stash."""

    def __init__(self, bpy: bool):
        self.bpy, self.added, self.stash = bpy, [], {}

    def get_closest_marker(self, name):
        return object() if name == "bpy" and self.bpy else None

    def add_marker(self, mark):
        self.added.append(mark)


@pytest.mark.parametrize(
    ("has_bpy", "ci", "outcome"),
    [(True, "true", "run"), (True, "", "run"), (False, "", "skip"), (False, "1", "fail")],
)
def test_the_hooks_act_on_bpy_tests_only(rules, monkeypatch, has_bpy, ci, outcome):
    monkeypatch.setattr(rules, "has_bpy", lambda: has_bpy)
    monkeypatch.setenv("CI", ci)
    bpy_item, plain = _Item(bpy=True), _Item(bpy=False)
    rules.pytest_collection_modifyitems(None, [bpy_item, plain])
    assert [m.name for m in bpy_item.added] == (["skip"] if outcome == "skip" else [])
    assert plain.added == [] and plain.stash == {}
    rules.pytest_runtest_setup(plain)  # never fails a test without the marker
    if outcome == "fail":
        with pytest.raises(pytest.fail.Exception, match=r"bpy is not installed, and CI='1'"):
            rules.pytest_runtest_setup(bpy_item)
    else:
        rules.pytest_runtest_setup(bpy_item)


def test_bpy_is_looked_up_without_importing_it():
    """In a fresh process (this one may have imported bpy through another test): importing bpy
    takes seconds and changes sys.path, so the lookup must not."""
    import subprocess
    import sys

    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('rules', {str(CONFTEST)!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        "m.has_bpy()\n"
        "print('bpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
