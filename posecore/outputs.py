"""The one check of a command's output paths, made before anything is written (docs/design.md,
"Outputs and inputs"): every output can be written, and none is an input, another output, or
inside (or around) a dataset the command reads. A refusal is a ValueError naming the flag, the
path and what is wrong, so each command reports it as bad input (exit 2, one line).

    check_output_file(path, "--out", (".json",))    a file can be written there
    check_output_dir(path, "--out")                 a folder can be written in there
    check_overlaps(outputs=[("--out", out)], inputs=[("--pred", pred)],
                   datasets=[("--gt", gt)])         no output overwrites what is read
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

#: (flag, path) pairs; a None path (an option not given) is ignored
Paths = Iterable[tuple[str, "str | os.PathLike[str] | None"]]

REFUSED = "refused: an output must not overwrite what the command reads"


def check_output_file(path: str | os.PathLike, flag: str, suffixes: tuple[str, ...] = ()) -> Path:
    """`path` can be written as a file: not a directory, no file where one of its folders would
    go, a writable existing file or first existing folder, and (when given) one of `suffixes`.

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


def check_output_dir(path: str | os.PathLike, flag: str) -> Path:
    """`path` can be used as a folder to write in: an existing writable folder, or one that
    can be made (no file in the way, a writable first existing folder above it)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{flag}: {p} exists and is not a directory")
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise ValueError(f"{flag}: cannot write in {p} (permission denied)")
        return p
    _check_parents(p, flag)
    return p


def _check_parents(p: Path, flag: str) -> None:
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{flag}: {parent} is not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ValueError(f"{flag}: cannot write in {parent} (permission denied)")
            return


def _resolved(path: str | os.PathLike) -> Path:
    return Path(path).expanduser().resolve(strict=False)


def _same(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    if _resolved(a) == _resolved(b):
        return True
    try:  # hard links, or two spellings resolve() could not join
        return os.path.samefile(a, b)
    except OSError:
        return False


def _pairs(paths: Paths) -> list[tuple[str, str | os.PathLike]]:
    return [(flag, p) for flag, p in paths if p is not None and str(p) != ""]


def check_overlaps(outputs: Paths, inputs: Paths = (), datasets: Paths = ()) -> None:
    """Refuse an output that would overwrite what the command reads, before anything is written.

    outputs: (flag, path) of every file or folder the command writes (derived files too, such
        as `c2f eval`'s `X.md` beside `--out X.json`).
    inputs: (flag, path) of the files (or run folders) it reads: an output may not be one.
    datasets: (flag, folder) of the datasets and source folders it reads: an output may not be
        one, nor lie inside one, nor (a folder output) hold one.

    Raises:
        ValueError: "<flag>: <path> is <what it clashes with>; refused: ..." for the first
            clash, in the order outputs are given.
    """
    outs, ins, dsets = _pairs(outputs), _pairs(inputs), _pairs(datasets)
    for k, (flag, out) in enumerate(outs):
        for other_flag, other in outs[:k]:
            if _same(out, other):
                raise ValueError(f"{flag}: {out} is also the output of {other_flag}; {REFUSED}")
        for in_flag, inp in ins:
            if _same(out, inp):
                raise ValueError(f"{flag}: {out} is also an input ({in_flag}); {REFUSED}")
        r = _resolved(out)
        for ds_flag, ds in dsets:
            d = _resolved(ds)
            if r == d or _same(out, ds):
                raise ValueError(f"{flag}: {out} is the dataset {ds_flag} {ds}; {REFUSED}")
            if r.is_relative_to(d):
                raise ValueError(f"{flag}: {out} is inside the dataset {ds_flag} {ds}; {REFUSED}")
            if d.is_relative_to(r):
                raise ValueError(f"{flag}: {out} holds the dataset {ds_flag} {ds}; {REFUSED}")
