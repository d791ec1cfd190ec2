"""What a `c2f infer` run is (its identity), the partial file its predictions are appended to
as they are made (resume after a kill), and its shard of the images (`--shard I/N`,
`c2f merge`). Formats and rules: docs/design.md "Predictions at dataset scale".

Identity (`run_identity`, written as `run` into the partial file and the predictions):

    {shard [I, N], images {count, sha256}, checkpoint_sha256, calibration_sha256 | null,
     config (the resolved InferConfig but cache_dir and calibration; non-finite numbers as
     "inf", "-inf", "nan"), options {init,
     boxes_sha256, K, fov, split, max_images}}

and, in a finished predictions file, `in_shard` (this shard's images) and `failed` (those of
them that could not be estimated). Everything in it but `shard` changes what an image's
prediction is, or which images there are: a resume must match it all, shards of one job all
but `shard` (`consistency_differences`).

The partial file, `<--out>.partial.jsonl`, is JSON lines: a header line

    {"schema": "c2f-infer-partial/1", "run": identity, "trace": bool}

then one line per estimated image, `{"index": i, "image": entry[, "trace": entry]}` (i: the
image's place in the run's image list; entry: predictions.image_record, a trace image of
infer.trace). A line is written with one write() and fsync'd, so after kill -9 a line is
complete or absent but for the last, which may be torn: a last line without its newline, or
that is not JSON, is dropped (and cut off before the next append). Anything else out of place
is bad input, named with its line number.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from posecore.config import to_plain

PARTIAL_SCHEMA = "c2f-infer-partial/1"
#: the keys of a run's identity that only say which share of the images it did
SHARD_KEYS = ("shard", "in_shard", "failed")


def partial_path(out: str | Path) -> Path:
    """The partial file of predictions `out`: beside it, `<name>.partial.jsonl`."""
    out = Path(out)
    return out.with_name(out.name + ".partial.jsonl")


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex): what identifies a checkpoint or a calibration,
    wherever it is and whatever it is called."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def images_identity(items: Iterable[tuple[str, int, int, str]]) -> dict[str, Any]:
    """{count, sha256} of a run's image list: (split, scene_id, im_id, the image's path
    relative to --input, posix) per image, in order. Two runs agree on it when they see the
    same images in the same order, wherever the input folder is mounted."""
    rows = [[sp, int(sid), int(im), rel] for sp, sid, im, rel in items]
    digest = hashlib.sha256(json.dumps(rows, separators=(",", ":")).encode()).hexdigest()
    return {"count": len(rows), "sha256": digest}


def config_identity(config: Any) -> dict[str, Any]:
    """The InferConfig keys that change predictions, plain: all but cache_dir (the coarse
    caches are a pure function of mesh, grid and camera, loaded or computed alike) and
    calibration (a path; the file's content is `calibration_sha256` of the identity)."""
    plain = _finite_json(to_plain(config))
    return {k: v for k, v in plain.items() if k not in ("cache_dir", "calibration")}


def _finite_json(obj: Any) -> Any:
    """obj with each non-finite float as the string "inf", "-inf" or "nan": strict JSON (the
    files refuse NaN and infinities), and still telling -inf (estimate.min_confidence's
    "keep all") from every other value."""
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def run_identity(
    *,
    shard: tuple[int, int],
    images: dict[str, Any],
    checkpoint_sha256: str,
    calibration_sha256: str | None,
    config: dict[str, Any],
    options: dict[str, Any],
) -> dict[str, Any]:
    """The identity of a run (module docstring), plain JSON."""
    return {"shard": [int(shard[0]), int(shard[1])], "images": images,
            "checkpoint_sha256": checkpoint_sha256, "calibration_sha256": calibration_sha256,
            "config": config, "options": options}  # fmt: skip


def differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys where two plain JSON values differ, with both values ("config.refine.steps:
    3 vs 5"); [] when equal."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            key = f"{prefix}.{k}" if prefix else str(k)
            if k not in a or k not in b:
                out.append(
                    f"{key}: {_short(a.get(k, '(absent)'))} vs {_short(b.get(k, '(absent)'))}"
                )
            else:
                out += differences(a[k], b[k], key)
        return out
    return [] if a == b else [f"{prefix or 'value'}: {_short(a)} vs {_short(b)}"]


def _short(v: Any) -> str:
    text = json.dumps(v) if not isinstance(v, str) else v
    return text if len(text) <= 24 else text[:12] + "..."


def consistency_differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """`differences` of two identities but their shard keys: what makes two shards' images
    not the one run's."""
    a, b = ({k: v for k, v in r.items() if k not in SHARD_KEYS} for r in (a, b))
    return differences(a, b)


class PartialError(ValueError):
    """A partial file that is not this run's, or is damaged; names the file (bad input)."""


@dataclass
class PartialState:
    """What a partial file holds for this run: done {index: line} and the length in bytes of
    its usable beginning (header and whole image lines; 0: start the file afresh)."""

    done: dict[int, dict[str, Any]] = field(default_factory=dict)
    valid_bytes: int = 0


def make_header(identity: dict[str, Any], trace: bool) -> dict[str, Any]:
    """The partial file's first line."""
    return {"schema": PARTIAL_SCHEMA, "run": identity, "trace": bool(trace)}


def read_partial(
    path: Path, header: dict[str, Any], keys: list[tuple[str, int, int]]
) -> PartialState:
    """The finished images of a partial file, checked against this run.

    header: this run's header line (`make_header`); keys: (split, scene_id, im_id) of every
    image of the run's list, by index. No file, or one cut before its header line ended: empty.

    Raises:
        PartialError: the file is another run's (the message lists what differs: checkpoint,
            config, options, images, shard, --trace) or a line other than the last is
            malformed.
    """
    if not path.is_file():
        return PartialState()
    data = path.read_bytes()
    # split keeps what follows the last newline as the last item: b"" for a whole file, else
    # a torn line, never used
    lines = data.split(b"\n")[:-1]
    if not lines:
        return PartialState()  # killed while writing the header: nothing was done
    try:
        head = json.loads(lines[0])
    except ValueError:
        if len(lines) == 1:
            return PartialState()
        raise PartialError(f"{path}: line 1: not a JSON header") from None
    if not isinstance(head, dict) or head.get("schema") != PARTIAL_SCHEMA:
        got = head.get("schema") if isinstance(head, dict) else head
        raise PartialError(f"{path}: line 1: expected schema {PARTIAL_SCHEMA!r}, got {got!r:.40}")
    diff = differences(head.get("run"), header["run"])
    if head.get("trace") != header["trace"]:
        on = {True: "on", False: "off"}
        diff.append(f"--trace: {on.get(head.get('trace'))} vs {on[header['trace']]}")
    if diff:
        raise PartialError(
            f"{path}: an unfinished run with other arguments ({'; '.join(diff[:4])}"
            f"{'; ...' if len(diff) > 4 else ''}; earlier vs now): re-run it as it was, or "
            "delete this file to start over"
        )
    shard_i, shard_n = header["run"]["shard"]
    state = PartialState(valid_bytes=len(lines[0]) + 1)
    for n, raw in enumerate(lines[1:], start=2):
        try:
            line = json.loads(raw)
        except ValueError:
            if n == len(lines):
                break  # the last line, torn (a newline, then garbage: what a disk may leave)
            raise PartialError(
                f"{path}: line {n}: not JSON (only a last line can be torn)"
            ) from None
        idx = line.get("index") if isinstance(line, dict) else None
        if not isinstance(idx, int) or not 0 <= idx < len(keys) or idx % shard_n != shard_i:
            raise PartialError(f"{path}: line {n}: index {idx!r} is not an image of this shard")
        try:
            key = (str(line["image"]["split"]), int(line["image"]["scene_id"]),
                   int(line["image"]["im_id"]))  # fmt: skip
        except (KeyError, TypeError, ValueError):
            raise PartialError(f"{path}: line {n}: malformed image entry") from None
        if key != keys[idx] or idx in state.done:
            what = "a second entry" if idx in state.done else f"{key}, not {keys[idx]}"
            raise PartialError(f"{path}: line {n}: image {idx} is {what}")
        state.done[idx] = line
        state.valid_bytes += len(raw) + 1
    return state


class PartialWriter:
    """Appends image lines to a partial file, holding an exclusive flock on it (a second
    `c2f infer` on the same --out is refused; the kernel drops the lock of a killed process).

    Opening cuts the file to `valid_bytes` (a torn last line goes), and writes the header
    there when nothing is usable."""

    def __init__(self, path: Path, header: dict[str, Any], valid_bytes: int):
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            self._fd = -1
            raise PartialError(f"{path}: another c2f infer is writing these predictions") from None
        os.ftruncate(self._fd, valid_bytes)
        os.lseek(self._fd, valid_bytes, os.SEEK_SET)
        if valid_bytes == 0:
            self._write(header)

    def _write(self, obj: dict[str, Any]) -> None:
        # one write() of the whole line: a kill leaves it complete or absent; allow_nan=False
        # as records.atomic_write_json, so that the final file takes every line
        data = (json.dumps(obj, allow_nan=False, separators=(",", ":")) + "\n").encode()
        start = os.lseek(self._fd, 0, os.SEEK_CUR)
        written = os.write(self._fd, data)
        if written != len(data):  # a full disk: no half line may stay behind
            os.ftruncate(self._fd, start)
            os.lseek(self._fd, start, os.SEEK_SET)
            raise OSError(f"{self.path}: short write ({written} of {len(data)} bytes)")
        os.fsync(self._fd)

    def append(self, index: int, image: dict[str, Any], trace: dict[str, Any] | None) -> None:
        """Record one finished image (its entry, and its trace entry with --trace)."""
        line: dict[str, Any] = {"index": int(index), "image": image}
        if trace is not None:
            line["trace"] = trace
        self._write(line)

    def close(self, remove: bool = False) -> None:
        """Release the lock; remove: delete the file first (the run is finished)."""
        if self._fd < 0:
            return
        if remove:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
        os.close(self._fd)
        self._fd = -1
