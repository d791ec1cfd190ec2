"""posecore, datasets, train, infer, testing and the bpy-free parts of synth import with bpy
blocked, and the dependency directions of docs/design.md ("Layout and import rules") hold."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("posecore", "datasets", "synth", "train", "infer", "testing", "c2f")

SCRIPT = """
import importlib, pkgutil, sys
sys.modules["bpy"] = None  # any `import bpy` now raises ImportError
failed = []
for top in {packages!r}:
    m = importlib.import_module(top)
    for info in pkgutil.walk_packages(m.__path__, top + "."):
        if info.name.startswith("synth.blender") or info.name.endswith("__main__"):
            continue
        try:
            importlib.import_module(info.name)
        except Exception as exc:
            failed.append(f"{{info.name}}: {{type(exc).__name__}}: {{exc}}")
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def test_everything_but_synth_blender_imports_without_bpy():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(packages=PACKAGES)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_posecore_top_level_imports_no_torch():
    code = (
        "import sys, importlib, pkgutil, posecore\n"
        "for i in pkgutil.iter_modules(posecore.__path__):\n"
        "    if i.name != 'diff': importlib.import_module('posecore.' + i.name)\n"
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


ALLOWED = {
    "posecore": set(),
    "datasets": {"posecore"},
    "synth": {"posecore", "datasets"},
    "train": {"posecore", "datasets"},
    # infer.closed_loop (`c2f demo --closed-loop`) renders its known-answer feature maps with
    # testing.features, the same ones the infer tests use.
    "infer": {"posecore", "train", "testing"},
    "testing": {"posecore", "train"},  # testing.presets builds the tiny TrainConfig
    "c2f": {"posecore"},  # plus lazy importlib dispatch, which ast does not see
}


def _imported_top_levels(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_dependencies_point_one_way():
    bad = []
    for pkg, allowed in ALLOWED.items():
        for path in (ROOT / pkg).rglob("*.py"):
            ours = _imported_top_levels(path) & set(PACKAGES)
            for dep in sorted(ours - allowed - {pkg}):
                bad.append(f"{path.relative_to(ROOT)} imports {dep}")
            if "bpy" in _imported_top_levels(path) and "blender" not in path.parts:
                bad.append(f"{path.relative_to(ROOT)} imports bpy outside synth/blender")
    assert not bad, "\n".join(bad)
