"""Atomic file writes, JSON reads and the error every read of the dataset format raises.

Every write is atomic (a temporary file in the same folder, then os.replace), and a whole
scene can be written atomically with `scene_transaction`. RecordError names the file and the
field at fault.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "RecordError",
    "atomic_write_bytes",
    "atomic_write_json",
    "finite_or_none",
    "read_json",
    "scene_transaction",
]


class RecordError(ValueError):
    """A dataset file is missing, unreadable or malformed; the message names file and field."""


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically: a reader sees the old file or the new, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def finite_or_none(obj: Any) -> Any:
    """`obj` with every NaN or infinite float (in nested dicts and lists) replaced by None, so
    that it is valid JSON (atomic_write_json refuses non-finite numbers)."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented JSON atomically (NaN and infinities are refused)."""
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False)
    atomic_write_bytes(path, (text + "\n").encode("utf-8"))


def read_json(path: str | os.PathLike) -> Any:
    """Parse a JSON file; RecordError names the file and the line of a syntax error."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordError(f"{path}: cannot read ({exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordError(
            f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
        ) from None
    except RecursionError:  # arrays or objects nested thousands deep
        raise RecordError(f"{path}: invalid JSON: nested too deeply") from None


@contextlib.contextmanager
def scene_transaction(scene_dir: str | os.PathLike) -> Iterator[Path]:
    """Write a whole scene folder atomically.

    Yields a temporary folder beside `scene_dir`; when the block ends without an exception it
    replaces `scene_dir` (an older copy is removed only after the new one is complete). On an
    exception the temporary folder is deleted and `scene_dir` is left untouched.
    """
    scene_dir = Path(scene_dir)
    scene_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{scene_dir.name}.", suffix=".tmp", dir=scene_dir.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if scene_dir.exists():
        old = scene_dir.with_name(f".{scene_dir.name}.old-{os.getpid()}")
        os.replace(scene_dir, old)
    os.replace(tmp, scene_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
