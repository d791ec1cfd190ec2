"""posecore, datasets, train, infer, testing and the bpy-free parts of synth import with bpy
blocked, the dependency directions of docs/design.md ("Layout and import rules") hold, no
modules import each other in a cycle, and no source file is over 800 lines."""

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


def test_every_subcommand_help_imports_no_torch():
    """`c2f SUB --help` (and so a bad argument, which argparse rejects before any work) loads no
    torch: importing it costs 2-3 CPU-s, which `c2f infer --help` paid until session 15 (issue
    #26). The modules that need it import it where the work starts. One process runs every
    subcommand's --help in turn and names the first after which torch is loaded."""
    code = (
        "import contextlib, io, sys\n"
        "from c2f.cli import COMMANDS, main\n"
        "for name in COMMANDS:\n"
        "    if name == 'viz':\n"
        "        continue  # `c2f viz PLOT`: its --help lists the plots from their modules\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        try:\n"
        "            main([name, '--help'])\n"
        "        except SystemExit:\n"
        "            pass\n"
        "    if 'torch' in sys.modules:\n"
        "        print('torch after', name)\n"
        "        break\n"
        "else:\n"
        "    print('no torch after', len(COMMANDS) - 1, 'subcommands')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    from c2f.cli import COMMANDS

    assert out.stdout.strip() == f"no torch after {len(COMMANDS) - 1} subcommands"


def test_training_and_inference_import_no_torchvision_until_a_resnet_is_built():
    """The modules every `c2f train` / `c2f infer` process imports leave torchvision (and the
    torch._dynamo it pulls in through torchvision.ops) unimported: about 3 CPU-s at each start
    on this machine (issue #26). A ResNet built afterwards in the same process still works."""
    code = (
        "import sys, train.loop, train.cli, infer.estimate, infer.predictor\n"
        "print(sorted(m for m in ('torchvision', 'torch._dynamo') if m in sys.modules))\n"
        "from train.backbones.resnet import ResNetEncoder\n"
        "print(ResNetEncoder('resnet18').channels)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "[]", f"training and inference modules also imported {lines[0]}"
    assert lines[1] == "(128, 256, 512)"


def test_posecore_records_imports_no_scipy_or_trimesh():
    """`import posecore.records` (every `c2f` process and Blender worker) leaves scipy, trimesh
    and networkx unimported (about 0.45 s of CPU at each start, issue #26): the modules that need
    them (posecore.se3, posecore.metrics, posecore.records.models) import them in the functions
    that use them. A function using them still works in the same process afterwards."""
    code = (
        "import sys, posecore.records\n"
        "print(sorted(m for m in ('scipy', 'trimesh', 'networkx') if m in sys.modules))\n"
        "import numpy as np\n"
        "from posecore.records import model_info_from_vertices\n"
        "print(model_info_from_vertices(np.eye(3))['diameter'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert lines[0] == "[]", f"import posecore.records also imported {out.stdout.splitlines()[0]}"
    # The three unit points (metres, BOP millimetres in the record) are sqrt(2) m apart.
    assert abs(float(lines[1]) - 2**0.5 * 1000.0) < 1e-6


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


# ------------------------------------------------------------------ no cycles, no huge files

#: modules whose imports must form no cycle (bench: scripts, but they may import each other)
GRAPH_PACKAGES = (*PACKAGES, "bench")


def _modules() -> dict[str, pathlib.Path]:
    """Dotted module name -> file, for every .py of GRAPH_PACKAGES (a package by its
    __init__.py)."""
    mods = {}
    for pkg in GRAPH_PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def _import_graph() -> dict[str, set[str]]:
    """module -> the modules of ours it imports, module-level and function-level alike (every
    import statement in the file, read with ast; relative imports resolved). `from P import N`
    points at the module P.N when there is one, else at P; `import A.B` at A.B. The implicit
    imports of parent packages (running A/__init__.py before A.B) are not edges: a package's
    __init__ that re-exports its modules is not a cycle."""
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names if a.name in mods)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*up, base] if base else up)
                for a in node.names:
                    if f"{base}.{a.name}" in mods:
                        deps.add(f"{base}.{a.name}")
                    elif base in mods:
                        deps.add(base)
        deps.discard(name)
        graph[name] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_the_cycle_finder_finds_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"f"}, "f": set()}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    graph = _import_graph()
    assert "synth.shapes.builder" in graph["synth.shapes"]  # the graph is not empty
    bad = [
        " <-> ".join(c) + "\n    " + "\n    ".join(f"{m} -> {sorted(graph[m] & set(c))}" for m in c)
        for c in _cycles(graph)
    ]
    assert not bad, "import cycles:\n" + "\n".join(bad)


#: the most lines a source file may have: split a longer one by responsibility
MAX_LINES = 800
SIZE_CHECKED = (*GRAPH_PACKAGES, "tests")


def test_no_source_file_is_over_800_lines():
    long = []
    for pkg in SIZE_CHECKED:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            n = len(path.read_text().splitlines())
            if n > MAX_LINES:
                long.append(f"{path.relative_to(ROOT)}: {n} lines")
    assert not long, f"files over {MAX_LINES} lines:\n" + "\n".join(long)
