"""The infer modules import one another without a cycle, counting every import in a file
(function bodies included, read with ast): a cycle hidden in function-level imports works only
as long as nobody moves one of them to the top, and it couples modules that should not know
of each other (the predictor and the command that fits its calibration, say)."""

from __future__ import annotations

import ast
from pathlib import Path

INFER = Path(__file__).resolve().parents[2] / "infer"


def _infer_imports(path: Path) -> set[str]:
    """The infer modules ("infer.x") that a file imports anywhere in it."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "infer":  # from infer import predictions
                out |= {f"infer.{a.name}" for a in node.names}
            elif node.module.startswith("infer."):
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("infer.")}
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle found by a depth-first walk from each module (as module lists)."""
    found = []

    def walk(path: list[str]) -> None:
        for dep in sorted(graph.get(path[-1], ())):
            if dep in path:
                found.append(path[path.index(dep) :] + [dep])
            elif len(path) < len(graph):
                walk([*path, dep])

    for mod in sorted(graph):
        walk([mod])
    return found


def test_the_cycle_finder_finds_a_known_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert ["a", "b", "c", "a"] in _cycles(graph)
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_infer_modules_import_without_a_cycle():
    graph = {f"infer.{p.stem}": _infer_imports(p) for p in INFER.glob("*.py")}
    assert graph["infer.calibrate"] >= {"infer.args", "infer.calibration"}  # the walk sees them
    cycles = _cycles(graph)
    assert cycles == [], "\n".join(" -> ".join(c) for c in cycles)
