"""docs/config.md, the configuration reference, generated from the config dataclasses.

Every key of the three config trees (SynthConfig, TrainConfig, InferConfig) is declared once,
with its help text, by posecore.config.option; this module renders them as Markdown tables so
that the docs list exactly the keys that exist. tests/test_readme.py fails when docs/config.md
is stale; refresh it with

    python -m c2f.reference --write docs/config.md
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal

#: (title, "module:class", preset folder) of each config tree, in README order.
TREES = (
    ("`c2f synth` (configs/synth/*.yaml)", "synth.config:SynthConfig"),
    (
        "`c2f train` (configs/train/*.yaml; each key is also a flag, e.g. `--optim.lr 3e-4`)",
        "train.config:TrainConfig",
    ),  # fmt: skip
    ("`c2f infer` (configs/infer/*.yaml, `--config`)", "infer.config:InferConfig"),
)
HEADER = """# Configuration reference

Generated from the config dataclasses by `python -m c2f.reference --write docs/config.md`;
do not edit by hand. Presets are YAML files in configs/; one strict loader (posecore/config.py)
reads all three trees, so an unknown key or a value of the wrong type is an error naming the
file and the key. Dotted keys are nested sections: `coarse.max_peaks` is

    coarse:
      max_peaks: 4
"""


def _type_text(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Literal:
        return " \\| ".join(str(a) for a in args)
    if origin is list:
        return f"list[{_type_text(args[0])}]"
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list[{_type_text(args[0])}]"
        return "[" + ", ".join(_type_text(a) for a in args) + "]"
    if origin is dict:
        return f"{{{_type_text(args[0])}: {_type_text(args[1])}}}"
    if args and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return " \\| ".join(_type_text(a) for a in rest) + " \\| null"
    if origin in (typing.Union, types.UnionType):
        return " \\| ".join(_type_text(a) for a in args)
    return getattr(tp, "__name__", str(tp)).replace("Any", "any")


def _default_text(value: Any) -> str:
    if dataclasses.is_dataclass(value):
        return ""
    if value is None:
        return "null"
    if value == "":
        return '""'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        value = list(value)
    if isinstance(value, dict):
        value = {k: list(v) if isinstance(v, tuple) else v for k, v in value.items()}
    return str(value).replace("|", "\\|")


def rows(cls: type, instance: Any, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(dotted key, type, default, help) of every leaf field of dataclass `cls`, depth first."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, value = hints[f.name], getattr(instance, f.name)
        name = prefix + f.name
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            out += rows(tp, value, name + ".")
        else:
            help_ = str(f.metadata.get("help", "")).replace("|", "\\|")
            out.append((name, _type_text(tp), _default_text(value), help_))
    return out


def config_reference() -> str:
    """The whole text of docs/config.md."""
    parts = [HEADER.rstrip()]
    for title, target in TREES:
        module, name = target.split(":")
        cls = getattr(importlib.import_module(module), name)
        lines = [
            "",
            f"## {title}",
            "",
            "| key | type | default | what it does |",
            "| --- | --- | --- | --- |",
        ]
        lines += [f"| `{k}` | {t} | `{d}` | {h} |" for k, t, d, h in rows(cls, cls())]
        parts += lines
    return "\n".join(parts) + "\n"


def config_keys() -> set[str]:
    """Every dotted key of the three trees (e.g. "optim.lr", "coarse.max_peaks")."""
    keys = set()
    for _, target in TREES:
        module, name = target.split(":")
        cls = getattr(importlib.import_module(module), name)
        keys |= {k for k, _, _, _ in rows(cls, cls())}
    return keys


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m c2f.reference", description=__doc__.split("\n")[0])
    ap.add_argument("--write", metavar="PATH", help="write the reference to this file")
    args = ap.parse_args(argv)
    text = config_reference()
    if not args.write:
        print(text, end="")
        return 0
    path = Path(args.write)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
