"""Checks of the output paths a command was given, made before any work starts, so that a bad
argument fails at once and never overwrites an existing file."""

from __future__ import annotations

import os
from pathlib import Path


def check_output_file(path: str | Path, flag: str, suffixes: tuple[str, ...] = ()) -> Path:
    """`path` can be written as a file: not a directory, no file where one of its folders would
    go, a writable first existing folder, and (when given) one of `suffixes`.

    Raises:
        ValueError: naming `flag`, the path and what is wrong (nothing is created here).
    """
    p = Path(path)
    if p.is_dir():
        raise ValueError(f"{flag}: {p} is a directory; expected a file name")
    if suffixes and p.suffix.lower() not in suffixes:
        raise ValueError(f"{flag}: expected a {' / '.join(suffixes)} file name, got {p}")
    _check_parents(p, flag)
    return p


def check_output_dir(path: str | Path, flag: str) -> Path:
    """`path` can be used as a folder to write in (it exists as a folder or can be made)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{flag}: {p} exists and is not a directory")
    _check_parents(p, flag)
    return p


def _check_parents(p: Path, flag: str) -> None:
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{flag}: {parent} is not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ValueError(f"{flag}: cannot write in {parent}")
            return
