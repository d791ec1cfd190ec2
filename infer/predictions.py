"""Predictions files: our JSON (docs/design.md "Predictions and metrics") and the BOP results CSV.

    {schema_version, checkpoint, categories, images: [{split, scene_id, im_id, path, time_s,
      objects: [{category, score, cam_R_m2c (row-major 9), cam_t_m2c (mm), viewpoint,
                 probability (only with a calibration)}]}],
     run (what c2f infer ran, and which shard: infer.runs; optional)}

cam_t_m2c is in BOP millimetres like scene_gt.json; in memory poses are metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from posecore import records
from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.records import RecordError

SCHEMA_VERSION = 1


@dataclass
class PredictedObject:
    category: str
    score: float
    cam_from_obj: np.ndarray  # (4, 4) metres
    viewpoint: dict[str, float] | None = None
    #: the calibrated probability of being a real object (c2f calibrate), when known
    probability: float | None = None


@dataclass
class ImagePrediction:
    split: str
    scene_id: int
    im_id: int
    path: str
    time_s: float
    objects: list[PredictedObject] = field(default_factory=list)


def image_record(im: ImagePrediction) -> dict[str, Any]:
    """One image's entry of `images` (plain JSON: cam_t_m2c in mm, cam_R_m2c row-major 9)."""
    objs = []
    for o in im.objects:
        T = np.asarray(o.cam_from_obj, float)
        obj = {
            "category": o.category,
            "score": float(o.score),
            "cam_R_m2c": [float(x) for x in T[:3, :3].ravel()],
            "cam_t_m2c": [float(x) for x in T[:3, 3] / METRES_PER_BOP_UNIT],
            "viewpoint": o.viewpoint,
        }  # fmt: skip
        if o.probability is not None:
            obj["probability"] = float(o.probability)
        objs.append(obj)
    return {"split": im.split, "scene_id": int(im.scene_id), "im_id": int(im.im_id),
            "path": im.path, "time_s": float(im.time_s), "objects": objs}  # fmt: skip


def image_key(record: dict[str, Any]) -> tuple[str, int, int]:
    """(split, scene_id, im_id) of an `images` entry: unique within an input, and the order
    `c2f infer` and `c2f merge` write the entries in (the same however the work was split)."""
    return str(record["split"]), int(record["scene_id"]), int(record["im_id"])


def document(
    images: list[dict[str, Any]],
    checkpoint: str,
    categories: list[str] | None = None,
    run: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The predictions file of `images` entries (`image_record`), kept in the given order.
    run: the run's identity and shard (infer.runs), which `c2f merge` checks shards by."""
    data: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "checkpoint": checkpoint,
                            "images": images}  # fmt: skip
    if categories is not None:
        data["categories"] = sorted(categories)  # the model's categories (ours, optional)
    if run is not None:
        data["run"] = run
    return data


def to_json(
    images: list[ImagePrediction], checkpoint: str, categories: list[str] | None = None
) -> dict[str, Any]:
    return document([image_record(im) for im in images], checkpoint, categories)


def write(
    path: str | Path,
    images: list[ImagePrediction],
    checkpoint: str,
    categories: list[str] | None = None,
) -> None:
    records.atomic_write_json(path, to_json(images, checkpoint, categories))


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_image(record: Any, where: str) -> None:
    """Every field of one `images` entry (module docstring), or RecordError naming it. The
    pose entries need only be numbers here: whether they make a pose is c2f eval's check
    (infer.evaluate.check_poses), which names the image."""
    if not isinstance(record, dict):
        raise RecordError(f"{where}: expected an object, got {type(record).__name__}")
    for key in ("split", "scene_id", "im_id", "objects"):
        if key not in record:
            raise RecordError(f"{where}.{key}: missing field")
    if not isinstance(record["split"], str):  # "" for a plain image
        raise RecordError(f"{where}.split: expected a split name, got {record['split']!r:.60}")
    for key in ("scene_id", "im_id"):
        v = record[key]
        if not _is_int(v) or v < 0:
            raise RecordError(f"{where}.{key}: expected an integer >= 0, got {v!r:.60}")
    if not isinstance(record.get("path", ""), str):
        raise RecordError(f"{where}.path: expected a string, got {record['path']!r:.60}")
    t = record.get("time_s", 0.0)
    if not _is_number(t) or not math.isfinite(t) or t < 0:
        raise RecordError(f"{where}.time_s: expected a finite number >= 0, got {t!r:.60}")
    objects = record["objects"]
    if not isinstance(objects, list):
        raise RecordError(f"{where}.objects: expected a list, got {type(objects).__name__}")
    for j, o in enumerate(objects):
        w = f"{where}.objects[{j}]"
        if not isinstance(o, dict):
            raise RecordError(f"{w}: expected an object, got {type(o).__name__}")
        for key in ("category", "score", "cam_R_m2c", "cam_t_m2c"):
            if key not in o:
                raise RecordError(f"{w}.{key}: missing field")
        if not isinstance(o["category"], str) or not o["category"]:
            raise RecordError(f"{w}.category: expected a name, got {o['category']!r:.60}")
        score = o["score"]
        if not _is_number(score) or not math.isfinite(score):
            raise RecordError(f"{w}.score: expected a finite number, got {score!r:.60}")
        for key, n in (("cam_R_m2c", 9), ("cam_t_m2c", 3)):
            v = o[key]
            if not isinstance(v, list) or len(v) != n or not all(_is_number(x) for x in v):
                raise RecordError(f"{w}.{key}: expected {n} numbers, got {v!r:.80}")
        prob = o.get("probability")
        if prob is not None and (not _is_number(prob) or not 0 <= prob <= 1):
            raise RecordError(f"{w}.probability: expected a number in [0, 1], got {prob!r:.60}")
        vp = o.get("viewpoint")
        if vp is not None and not isinstance(vp, dict):
            raise RecordError(f"{w}.viewpoint: expected an object or null, got {vp!r:.60}")


def image_from_record(record: Any, where: str) -> ImagePrediction:
    """The ImagePrediction of one `images` entry (cam_t_m2c mm -> metres); RecordError naming
    `where` and the field when it is malformed."""
    _check_image(record, where)
    objs = []
    for o in record["objects"]:
        R = np.asarray(o["cam_R_m2c"], float).reshape(3, 3)
        t = np.asarray(o["cam_t_m2c"], float).reshape(3) * METRES_PER_BOP_UNIT
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        prob = o.get("probability")
        objs.append(PredictedObject(o["category"], float(o["score"]), T, o.get("viewpoint"),
                                    None if prob is None else float(prob)))  # fmt: skip
    return ImagePrediction(
        record["split"], record["scene_id"], record["im_id"], record.get("path", ""),
        float(record.get("time_s", 0.0)), objs,
    )  # fmt: skip


def read(path: str | Path) -> tuple[list[ImagePrediction], str, list[str] | None]:
    """Read and validate a predictions JSON: (images, checkpoint, the model's categories or
    None). Every field is checked (the top level, each image and object, an image given twice);
    RecordError names the file and the field at fault."""
    data = records.read_json(path)
    w = str(path)
    if not isinstance(data, dict):
        raise RecordError(f"{w}: expected a JSON object at the top, got {type(data).__name__}")
    if data.get("schema_version") != SCHEMA_VERSION:
        got = data.get("schema_version")
        raise RecordError(f"{w}.schema_version: expected {SCHEMA_VERSION}, got {got!r}")
    if "images" not in data:
        raise RecordError(f"{w}.images: missing field")
    if not isinstance(data["images"], list):
        raise RecordError(f"{w}.images: expected a list, got {type(data['images']).__name__}")
    checkpoint = data.get("checkpoint", "")
    if not isinstance(checkpoint, str):
        raise RecordError(f"{w}.checkpoint: expected a string, got {checkpoint!r:.60}")
    cats = data.get("categories")
    if cats is not None and (
        not isinstance(cats, list) or not all(isinstance(c, str) and c for c in cats)
    ):
        raise RecordError(f"{w}.categories: expected a list of names, got {cats!r:.80}")
    if data.get("run") is not None and not isinstance(data["run"], dict):
        raise RecordError(f"{w}.run: expected an object, got {type(data['run']).__name__}")
    images, seen = [], {}
    for i, im in enumerate(data["images"]):
        images.append(image_from_record(im, f"{w}.images[{i}]"))
        key = image_key(im)
        if key in seen:
            raise RecordError(
                f"{w}.images[{i}]: image {key[0]}/{key[1]}/{key[2]} (split/scene_id/im_id) is "
                f"also images[{seen[key]}]"
            )
        seen[key] = i
    return images, checkpoint, None if cats is None else list(cats)


def write_bop_csv(
    path: str | Path, images: list[ImagePrediction], obj_id_of: dict[str, int]
) -> None:
    """BOP results CSV: scene_id,im_id,obj_id,score,R (9, space-separated),t (mm),time."""
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for im in images:
        for o in im.objects:
            T = np.asarray(o.cam_from_obj, float)
            R = " ".join(f"{x:.8f}" for x in T[:3, :3].ravel())
            t = " ".join(f"{x:.4f}" for x in T[:3, 3] / METRES_PER_BOP_UNIT)
            oid = obj_id_of.get(o.category, -1)
            lines.append(f"{im.scene_id},{im.im_id},{oid},{o.score:.6f},{R},{t},{im.time_s:.4f}")
    records.atomic_write_bytes(path, ("\n".join(lines) + "\n").encode())
