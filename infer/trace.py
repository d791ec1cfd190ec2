"""Where the right answer of each ground-truth target is lost in the estimator: a trace of
every hypothesis (`c2f infer --trace T.json`, infer.estimate.Trace) read against the labels
(`c2f eval --trace T.json`).

A hypothesis pose is *right* for a target when its rotation error is below pi/6 and its ADD
below the category's diameter (the matching gate of infer.evaluate). Per target, the stages:

    proposed  a coarse proposal was right
    refined   a hypothesis was right after its first refinement
    kept      ... and survived duplicate merging (not dropped)
    final     a final estimate is right

and the stage where it was lost: "coarse" (nothing right proposed or refined), "duplicate"
(right after refinement, dropped for a wrong duplicate), "round2" (kept, wrong at the end:
second round or confidence), or "ok". "final" can exceed the accuracy `c2f eval` reports:
there the most confident estimate near a target scores it, and a wrong one may outrank the
right one. This is how the coarse stage's distance bias and the duplicates' flip losses were
found (docs/results.md).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from posecore import metrics, records
from posecore.cuboid import add_keypoints, diagonal
from posecore.records import RecordError

SCHEMA = "c2f-trace"
STAGES = ("proposed", "refined", "kept", "final")
LOST = ("coarse", "duplicate", "round2", "ok")


def write_trace(path: str | Path, images: list[dict], checkpoint: str) -> None:
    """Write per-image event lists ({"split", "scene_id", "im_id", "image", "events"})."""
    doc = {"schema": SCHEMA, "schema_version": 1, "checkpoint": checkpoint,
           "images": records.finite_or_none(images)}  # fmt: skip
    records.atomic_write_json(path, doc)


def read_trace(path: str | Path) -> dict[tuple[str, int, int], list[dict]]:
    """{(split, scene_id, im_id): events} of a trace file; RecordError names what is wrong."""
    doc = records.read_json(path)
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise RecordError(f"{path}: not a trace (expected schema {SCHEMA!r})")
    if doc.get("schema_version") != 1:
        raise RecordError(f"{path}: schema_version expected 1, got {doc.get('schema_version')!r}")
    out = {}
    for i, im in enumerate(doc.get("images", [])):
        try:
            out[(str(im["split"]), int(im["scene_id"]), int(im["im_id"]))] = list(im["events"])
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordError(f"{path}: images[{i}]: {exc!r}") from None
    return out


def target_stages(
    events: list[dict], gt_pose: np.ndarray, category: str, keypoints, symmetry: str = "none"
) -> dict:
    """The stages (STAGES -> bool) and "lost" (one of LOST) of one target (gt_pose (4, 4));
    errors modulo the category's symmetry (posecore.metrics.SYMMETRIES), as c2f eval's."""
    diameter = diagonal(keypoints.min(0), keypoints.max(0))  # as c2f eval's matching gate

    def right(ev: dict) -> bool:
        if ev.get("category") not in (None, category):
            return False
        pose = np.asarray(ev["pose"], float)
        rot = float(metrics.rotation_error(pose[:3, :3], gt_pose[:3, :3], symmetry))
        add = float(metrics.add_error(pose[None], gt_pose[None], keypoints, symmetry)[0])
        return rot < math.pi / 6 and add < diameter

    dropped = {e["id"] for e in events if e["event"] == "dropped" and e["reason"] != "confidence"}
    right_refined = {e["id"] for e in events if e["event"] == "refined" and right(e)}
    out = {
        "proposed": any(right(e) for e in events if e["event"] == "proposed"),
        "refined": bool(right_refined),
        "kept": bool(right_refined - dropped),
        "final": any(right(e) for e in events if e["event"] == "final"),
    }
    if out["final"]:
        out["lost"] = "ok"
    elif out["kept"]:
        out["lost"] = "round2"
    elif out["refined"]:
        out["lost"] = "duplicate"
    else:
        out["lost"] = "coarse"
    return out


def analyse(trace_path: str | Path, gt_root: str | Path) -> dict:
    """{"overall": summary, "per_level": {level: summary}} over the labelled targets of the
    traced images (`summary`)."""
    traces = read_trace(trace_path)
    info = records.read_dataset_info(gt_root)
    kps = {c: add_keypoints(ci.cuboid_lower, ci.cuboid_upper) for c, ci in info.categories.items()}
    rows: dict[str, list[dict]] = defaultdict(list)
    for sp in sorted({k[0] for k in traces}):
        for scene in records.list_scenes(gt_root, sp):
            for frame in records.read_scene_labels(scene):
                events = traces.get((sp, int(scene.name), frame.im_id))
                if events is None:
                    continue
                for o in frame.objects:
                    if o.cam_from_obj is None or (o.c2f is not None and o.c2f.role != "target"):
                        continue
                    cat = info.category_of(o.obj_id)
                    sym = info.categories[cat].symmetry
                    st = target_stages(events, o.cam_from_obj, cat, kps[cat], sym)
                    rows["all"].append(st)
                    if o.c2f is not None and o.c2f.level is not None:
                        rows[str(o.c2f.level)].append(st)

    levels = sorted((k for k in rows if k != "all"), key=int)
    return {"overall": summary(rows["all"]), "per_level": {k: summary(rows[k]) for k in levels}}


def summary(stages: list[dict]) -> dict:
    """A group's figures from its targets' target_stages: "n", each stage's fraction, "lost"
    {LOST: count} and "refinement": of the targets with no right proposal, how many a
    refined hypothesis got right ("fixed" of "not_proposed"), and of those with one, how many
    still had a right hypothesis after refinement ("still_right" of "proposed")."""
    s: dict = {"n": len(stages)}
    s.update({k: float(np.mean([st[k] for st in stages])) if stages else None for k in STAGES})
    lost = Counter(st["lost"] for st in stages)
    s["lost"] = {k: lost.get(k, 0) for k in LOST}
    proposed = [st for st in stages if st["proposed"]]
    missed = [st for st in stages if not st["proposed"]]
    s["refinement"] = {
        "fixed": sum(st["refined"] for st in missed), "not_proposed": len(missed),
        "still_right": sum(st["refined"] for st in proposed), "proposed": len(proposed),
    }  # fmt: skip
    return s


def markdown_table(result: dict) -> str:
    """The analysis as a Markdown table: a row per group, the stages' fractions and the counts
    of targets by the stage where they were lost."""
    lost = (f"lost: {k}" if k != "ok" else "right at the end" for k in LOST)
    fixes = ("refinement fixed (of no right proposal)", "still right (of a right proposal)")
    head = ["n", *STAGES, *lost, *fixes]
    lines = ["| group | " + " | ".join(head) + " |", "| --- " * (len(head) + 1) + "|"]
    groups = [("overall", result["overall"])] + [
        (f"L{k}", v) for k, v in result["per_level"].items()
    ]
    for name, s in groups:
        cells = [str(s["n"])] + ["-" if s[k] is None else f"{s[k]:.3f}" for k in STAGES]
        cells += [str(s["lost"][k]) for k in LOST]
        r = s["refinement"]
        cells += [f"{r['fixed']} / {r['not_proposed']}", f"{r['still_right']} / {r['proposed']}"]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
