"""Shared by the hardening tables (issue #27): a tiny dataset, a dummy checkpoint, and `refused`,
which runs one command line in-process (c2f.cli.main) and checks a row of a table: the exit
code, a message naming the argument, field or file, no traceback, and every input's bytes
unchanged (with exit 2, nothing added either)."""

from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path

import pytest

from c2f.cli import main as c2f_main
from testing.toydata import write_toy_dataset


def snapshot(*roots: Path) -> dict[str, tuple]:
    """path -> ("dir",) | (sha256,) for every folder and file under `roots`."""
    out: dict[str, tuple] = {}
    for root in roots:
        for p in [root, *sorted(root.rglob("*"))] if root.exists() else []:
            out[str(p)] = ("dir",) if p.is_dir() else (hashlib.sha256(p.read_bytes()).hexdigest(),)
    return out


def run_cli(argv: list[str], capfd) -> tuple[int, str, str]:
    """c2f.cli.main(argv) in this process: (exit code, stdout, stderr)."""
    capfd.readouterr()
    try:
        code = c2f_main([str(a) for a in argv])
    except SystemExit as exc:  # argparse in a subcommand that lets it through
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    out, err = capfd.readouterr()
    return code, out, err


@pytest.fixture(scope="session")
def hardening_inputs(tmp_path_factory) -> dict[str, Path]:
    """Read-only inputs shared by the tables: DS (a 2-image test split), CKPT (a file that is
    no checkpoint: every row is refused before a model loads), PRED (a predictions file)."""
    root = tmp_path_factory.mktemp("hardening")
    ds = write_toy_dataset(root / "ds", n_images=2, seed=1, split="test", images_per_scene=2)
    ckpt = root / "run" / "checkpoints" / "last.pt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"not a checkpoint")
    pred = root / "pred.json"
    pred.write_text('{"schema_version": 1, "checkpoint": "x", "images": []}')
    return {"ROOT": root, "DS": ds, "CKPT": ckpt, "PRED": pred}


@pytest.fixture
def workdir(hardening_inputs, tmp_path) -> Path:
    """A writable copy of the dataset, for rows that may write (or must not)."""
    shutil.copytree(hardening_inputs["DS"], tmp_path / "ds")
    return tmp_path


@pytest.fixture
def refused(capfd):
    """refused(argv, code, named, *roots, stream="err"): run the row and check it (module
    docstring; `named` is searched in `stream`, with exit 2 the one line of stderr); returns
    that stream."""

    def check(argv: list, code: int, named: str, *roots: Path, stream: str = "err") -> str:
        before = snapshot(*roots)
        got, out, err = run_cli(argv, capfd)
        text = out + err
        assert "Traceback" not in text, text
        assert got == code, (got, text)
        message = out if stream == "out" else err
        assert re.search(named, message), f"{named!r} not in:\n{message}"
        if code == 2:
            lines = [ln for ln in err.splitlines() if ln.strip()]
            assert len(lines) == 1, err
        after = snapshot(*roots)
        changed = sorted(p for p in before if after.get(p) != before[p])
        assert not changed, f"changed or removed: {changed}"
        if code == 2:
            added = sorted(set(after) - set(before))
            assert not added, f"bad input, yet written: {added}"
        return message

    return check
