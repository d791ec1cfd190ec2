"""The README documents exactly what exists: every subcommand and flag of `c2f`; every config key
is in docs/config.md (generated, and current) and every key the README names exists; no doc
points outside the repository."""

import re
from pathlib import Path

import pytest

from c2f import cli, reference

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
FLAG = re.compile(r"--[A-Za-z][\w-]*(?:\.[A-Za-z_][\w]*)*")
#: subcommands whose first argument picks a kind with flags of its own
KINDS = {
    "import": ("pascal3d", "objectnet3d", "occluded-pascal3d", "bop"),
    "viz": ("landscape",),
    "export": ("coco",),
}


def _commands() -> list[str]:
    names = []
    for name in cli.COMMANDS:
        names += [f"{name} {k}" for k in KINDS[name]] if name in KINDS else [name]
    return names


def _help_flags(command: str, capsys) -> set[str]:
    try:
        cli.main([*command.split(), "--help"])
    except SystemExit:
        pass
    text = capsys.readouterr().out
    placeholder = re.compile(r"--[A-Z_]+\.[A-Z_]+")  # e.g. "--SECTION.FIELD" in a help text
    return {f for f in FLAG.findall(text) if not placeholder.fullmatch(f)} - {"--help"}


def _readme_flags() -> dict[str, set[str]]:
    """Flags per command in the code blocks of the README's "Commands" section."""
    section = README.split("\n## Commands", 1)[1].split("\n## ", 1)[0]
    flags: dict[str, set[str]] = {}
    current = None
    for block in re.findall(r"```\n(.*?)```", section, re.S):
        for line in block.splitlines():
            m = re.match(r"c2f ([\w-]+)(?: ([\w-]+))?", line)
            if m:
                first, second = m.groups()
                current = f"{first} {second}" if first in KINDS else first
                flags.setdefault(current, set())
            if current is not None:
                flags[current] |= set(FLAG.findall(line))
    return flags


def test_every_subcommand_is_in_the_readme_and_nothing_else():
    assert sorted(_readme_flags()) == sorted(_commands())


@pytest.mark.parametrize("command", _commands())
def test_readme_flags_match_the_command_line(command, capsys):
    keys = reference.config_keys()

    # `c2f train --section.key` flags are the config keys, documented in the reference block
    def documented_as_config(flag: str) -> bool:
        return command == "train" and flag[2:] in keys

    actual = {f for f in _help_flags(command, capsys) if not documented_as_config(f)}
    written = {f for f in _readme_flags().get(command, set()) if not documented_as_config(f)}
    assert written - actual == set(), f"c2f {command}: README names flags that do not exist"
    assert actual - written == set(), f"c2f {command}: flags missing from the README"


def test_config_reference_is_current():
    written = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    assert written == reference.config_reference(), (
        "docs/config.md is stale: run `python -m c2f.reference --write docs/config.md`"
    )


def test_config_keys_in_prose_exist():
    """Dotted keys written in backticks anywhere in the README (e.g. `coarse.objective`) exist."""
    keys = reference.config_keys()
    sections = {k.split(".")[0] for k in keys if "." in k}
    text = README + "".join(p.read_text() for p in (ROOT / "docs").glob("*.md"))
    named = set(re.findall(r"`([a-z_]+\.[a-z_.]+)(?:[:=][^`]*)?`", text))
    named = {n for n in named if n.split(".")[0] in sections}
    assert named - keys == set()


def test_no_design_doc_outside_the_repository():
    outside = "shared" + "/design"  # spelt in two parts so that this file does not match
    hits = []
    for path in ROOT.rglob("*"):
        if {".venv", ".git", "out"} & set(path.relative_to(ROOT).parts) or not path.is_file():
            continue
        if path.suffix not in (".py", ".md", ".yaml", ".toml", ".sh", ".cfg", ".txt"):
            continue
        if outside in path.read_text(encoding="utf-8", errors="replace"):
            hits.append(str(path.relative_to(ROOT)))
    assert hits == []
