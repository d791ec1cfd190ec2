"""`c2f merge`: the predictions of the N shards of one `c2f infer` job as one file.

    c2f merge PRED_0.json PRED_1.json ... --out PRED.json

Each input is a finished `c2f infer --shard I/N` output (its `run` record, infer.runs, says
which shard it is, of which image list, checkpoint, calibration, config and options). The
merged file is the one an unsharded run writes (`run.shard` [0, 1], the images in order of
(split, scene_id, im_id), the entries copied unchanged), so `c2f eval` and everything else
reads it as any predictions file; merged, only `time_s` differs from the one run's.

Refused as bad input, naming the file: a file without a `run` record or not a predictions
file; shards of another run (another checkpoint, calibration, config, options or image list:
the message lists the keys that differ); overlapping shards (the same I/N twice, or an image in
two files); missing shards (the message lists them) or a shard short of images; an --out that
is one of the inputs.

Exit codes: 0 done; 2 bad input (named in one line; nothing written); 1 the output could not
be written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from infer import predictions as preds
from infer import runs
from infer.paths import check_output_file, check_overlaps
from posecore import records
from posecore.records import RecordError

#: run_identity's arguments besides the shard, read back from a shard's run record
_IDENTITY_ARGS = ("images", "checkpoint_sha256", "calibration_sha256", "config", "options")


def _read_shard(path: Path) -> dict[str, Any]:
    """A predictions file with its `run` record checked; RecordError naming file and field."""
    preds.read(path)  # the schema and every entry (RecordError names the one at fault)
    data = records.read_json(path)
    run = data.get("run")
    if not isinstance(run, dict):
        raise RecordError(f"{path}.run: absent; not a c2f infer output that records its shard")
    absent = [k for k in _IDENTITY_ARGS if k not in run]
    if absent:
        raise RecordError(f"{path}.run: lacks {', '.join(absent)}")
    shard = run.get("shard")
    ok = isinstance(shard, list) and len(shard) == 2 and all(type(x) is int for x in shard)
    if not ok or not 0 <= shard[0] < shard[1]:
        raise RecordError(f"{path}.run.shard: expected [I, N] with 0 <= I < N, got {shard!r}")
    for key in ("in_shard", "failed"):
        if type(run.get(key)) is not int or run[key] < 0:
            raise RecordError(f"{path}.run.{key}: expected a count >= 0, got {run.get(key)!r}")
    images = run.get("images")
    if not isinstance(images, dict) or type(images.get("count")) is not int:
        raise RecordError(f"{path}.run.images: expected {{count, sha256}}, got {images!r:.60}")
    return data


def merge(paths: list[Path]) -> dict[str, Any]:
    """The merged predictions document of shard files (module docstring).

    Raises:
        RecordError: naming the file at fault (an unreadable or malformed file, another run's
            shard, an overlap, a missing shard, a shard short of images).
    """
    docs = [_read_shard(p) for p in paths]
    first, path0 = docs[0]["run"], paths[0]
    n = first["shard"][1]
    by_index: dict[int, Path] = {}
    for p, doc in zip(paths, docs, strict=True):
        run = doc["run"]
        diff = runs.consistency_differences(first, run)
        if docs[0].get("categories") != doc.get("categories"):
            diff.append(f"categories: {docs[0].get('categories')} vs {doc.get('categories')}")
        if diff:
            raise RecordError(
                f"{p}: a shard of another run than {path0} ({'; '.join(diff[:4])}"
                f"{'; ...' if len(diff) > 4 else ''})"
            )
        i, count = run["shard"]
        if count != n:
            raise RecordError(f"{p}: shard {i}/{count}, but {path0} is one of {n} shards")
        if i in by_index:
            raise RecordError(f"{p}: overlaps {by_index[i]}: both are shard {i}/{n}")
        by_index[i] = p
        # mine = the images i % n == I of the list: with the failed ones, all of them
        expected = len(range(i, first["images"]["count"], n))
        if run["in_shard"] != expected or len(doc["images"]) + run["failed"] != expected:
            raise RecordError(
                f"{p}: shard {i}/{n} of {first['images']['count']} images should hold "
                f"{expected}, holds {len(doc['images'])} (+ {run['failed']} failed)"
            )
    missing = [i for i in range(n) if i not in by_index]
    if missing:
        listed = ", ".join(f"{i}/{n}" for i in missing)
        raise RecordError(f"{path0}: missing shard(s) {listed} (given {len(paths)} of {n})")
    entries: dict[tuple[str, int, int], tuple[dict, Path]] = {}
    for p, doc in zip(paths, docs, strict=True):
        for entry in doc["images"]:
            key = preds.image_key(entry)
            if key in entries:  # only when a file was edited: shards' image lists are disjoint
                raise RecordError(f"{p}: image {key} is also in {entries[key][1]} (overlap)")
            entries[key] = (entry, p)
    # the run record of the one unsharded run these shards are
    run = runs.run_identity(shard=(0, 1), **{k: first[k] for k in _IDENTITY_ARGS})
    run.update(in_shard=first["images"]["count"], failed=sum(d["run"]["failed"] for d in docs))
    images = [entries[k][0] for k in sorted(entries)]
    return preds.document(images, docs[0].get("checkpoint", ""), docs[0].get("categories"), run)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="c2f merge", description=__doc__.splitlines()[0])
    ap.add_argument("pred", nargs="+", help="the shards' predictions JSON (c2f infer, sharded)")
    ap.add_argument("--out", required=True, help="merged predictions JSON")
    args = ap.parse_args(argv)
    paths = [Path(p) for p in args.pred]
    try:
        out = check_output_file(args.out, "--out")
        check_overlaps([("--out", out)], [("PRED", p) for p in paths])
        doc = merge(paths)
    except (ValueError, OSError) as exc:  # RecordError too
        print(f"c2f merge: {exc}", file=sys.stderr)
        return 2
    try:
        records.atomic_write_json(out, doc)
    except OSError as exc:
        print(f"c2f merge: cannot write {out}: {exc}", file=sys.stderr)
        return 1
    n_obj = sum(len(e["objects"]) for e in doc["images"])
    print(f"c2f merge: {len(paths)} shards, {len(doc['images'])} images, {n_obj} objects, "
          f"{doc['run']['failed']} failed -> {out}")  # fmt: skip
    return 0
