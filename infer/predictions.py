"""Predictions files: our JSON (docs/design.md "Predictions and metrics") and the BOP results CSV.

    {schema_version, checkpoint, categories, images: [{split, scene_id, im_id, path, time_s,
      objects: [{category, score, cam_R_m2c (row-major 9), cam_t_m2c (mm), viewpoint,
                 probability (only with a calibration)}]}],
     run (what c2f infer ran, and which shard: infer.runs; optional)}

cam_t_m2c is in BOP millimetres like scene_gt.json; in memory poses are metres.
"""

from __future__ import annotations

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


def image_from_record(record: Any, where: str) -> ImagePrediction:
    """The ImagePrediction of one `images` entry (cam_t_m2c mm -> metres); RecordError naming
    `where` when it is malformed."""
    try:
        objs = []
        for o in record["objects"]:
            R = np.asarray(o["cam_R_m2c"], float).reshape(3, 3)
            t = np.asarray(o["cam_t_m2c"], float).reshape(3) * METRES_PER_BOP_UNIT
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            prob = o.get("probability")
            objs.append(PredictedObject(str(o["category"]), float(o["score"]), T,
                                        o.get("viewpoint"),
                                        None if prob is None else float(prob)))  # fmt: skip
        return ImagePrediction(
            str(record["split"]), int(record["scene_id"]), int(record["im_id"]),
            str(record.get("path", "")), float(record.get("time_s", 0.0)), objs,
        )  # fmt: skip
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise RecordError(f"{where}: malformed prediction ({exc!r})") from None


def read(path: str | Path) -> tuple[list[ImagePrediction], str, list[str] | None]:
    """Read and validate a predictions JSON: (images, checkpoint, the model's categories or
    None); RecordError names the field at fault."""
    data = records.read_json(path)
    w = str(path)
    if not isinstance(data, dict) or data.get("schema_version") != SCHEMA_VERSION:
        got = data.get("schema_version") if isinstance(data, dict) else type(data).__name__
        raise RecordError(f"{w}.schema_version: expected {SCHEMA_VERSION}, got {got!r}")
    images = [
        image_from_record(im, f"{w}.images[{i}]") for i, im in enumerate(data.get("images", []))
    ]
    cats = data.get("categories")
    return images, str(data.get("checkpoint", "")), None if cats is None else list(cats)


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
