"""A Blender worker starts whatever its parent has imported: a parent that imported bpy itself
(as tests/synth/test_drop.py's Bullet tests do in pytest's process) has bpy's script folders
on sys.path, which a `spawn`ed worker inherits and where a pure-Python package `bpy` shadows
the compiled module ("No module named '_bpy'"). synth.pipeline's workers take those folders
off sys.path before importing bpy (drop_blender_script_paths)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from synth.pipeline import drop_blender_script_paths

ROOT = Path(__file__).resolve().parents[2]

#: a parent that imports bpy in-process, then renders one tiny scene with one worker; it
#: prints how many sys.path entries hold a pure-Python `bpy` (the shadowing package)
_PARENT = """
import sys, tempfile
from pathlib import Path

if __name__ == "__main__":  # (spawn runs the main module again in the worker)
    import bpy  # noqa: F401
    from synth.config import load_config
    from synth.pipeline import run

    shadows = [p for p in sys.path if (Path(p) / "bpy" / "__init__.py").is_file()]
    print("SHADOWING", len(shadows))
    cfg = load_config(sys.argv[1], {"resolution": (96, 72), "samples": 1})
    out = Path(tempfile.mkdtemp(dir=sys.argv[2])) / "ds"
    s = run(cfg, out, scenes=1, base_seed=5, workers=1, progress=False)
    print("DONE", s.rendered + s.dropped)
"""


@pytest.mark.bpy
@pytest.mark.slow
def test_a_parent_that_imported_bpy_still_gets_working_blender_workers(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    tiny = ROOT / "configs" / "synth" / "tiny.yaml"
    res = subprocess.run([sys.executable, str(script), str(tiny), str(tmp_path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    # the case is there: the parent's sys.path holds bpy's scripts/modules/bpy package
    assert "SHADOWING 1" in res.stdout, res.stdout + res.stderr[-3000:]
    # without the fix: WorkerDied (the worker's `import bpy` found the shadowing package)
    assert res.returncode == 0 and "No module named '_bpy'" not in res.stderr, res.stderr[-3000:]
    assert "DONE 1" in res.stdout


def _compiled_bpy(site: Path) -> Path:
    """A fake bpy wheel in `site`: bpy/__init__.so (the compiled module) and bpy's scripts,
    with the pure-Python package scripts/modules/bpy."""
    pkg = site / "bpy"
    (pkg / "5.0" / "scripts" / "modules" / "bpy").mkdir(parents=True)
    (pkg / "5.0" / "scripts" / "modules" / "bpy" / "__init__.py").write_text("")
    (pkg / "5.0" / "scripts" / "startup").mkdir()
    (pkg / "__init__.so").write_bytes(b"")
    return pkg / "5.0" / "scripts"


def test_only_the_folders_inside_the_compiled_bpy_come_off(tmp_path):
    site = tmp_path / "site-packages"
    scripts = _compiled_bpy(site)
    # a project under a folder that happens to be named bpy, and a pure-Python bpy elsewhere
    # (fake-bpy-module's stubs): not Blender's script folders, kept
    project = tmp_path / "bpy" / "project"
    project.mkdir(parents=True)
    stubs = tmp_path / "stubs"
    (stubs / "bpy").mkdir(parents=True)
    (stubs / "bpy" / "__init__.py").write_text("")
    path = [str(project), str(scripts / "startup"), str(site), str(scripts / "modules"),
            str(stubs), "", str(tmp_path / "missing")]  # fmt: skip
    removed = drop_blender_script_paths(path)
    assert removed == [str(scripts / "startup"), str(scripts / "modules")]
    assert path == [str(project), str(site), str(stubs), "", str(tmp_path / "missing")]
    assert drop_blender_script_paths(path) == [] and len(path) == 5  # nothing left to take
