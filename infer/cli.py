"""`c2f infer`: coarse-to-fine 6D pose estimation with a trained checkpoint.

    c2f infer --checkpoint RUN/checkpoints/last.pt --input DIR|IMAGE --out PRED.json
              [--config configs/infer/X.yaml] [--viz DIR] [--device cpu|cuda]
              [--init generative|boxes] [--boxes FILE] [--no-multi-object]
              [--split S] [--K fx,fy,cx,cy] [--bop-csv PATH] [--max-images N]
              [--trace TRACE.json]

--input is a dataset folder (dataset.json: every image of the split(s), with its K and, for
--viz and --init boxes, its ground truth), a folder of images, or one image (then the camera
is --K, default the PASCAL3D+ convention f = 3000 px at the image centre).
--init boxes starts from 2D boxes instead of generative proposals (the paper's detector
ablation): the ground truth's visible boxes of the dataset (an oracle detector), or --boxes, a
JSON {"image key": {"category": [[x, y, w, h], ...]}} with keys "split/scene_id/im_id" or
image file names. --trace records every hypothesis' path through the estimator (proposed,
refined, dropped as a duplicate, final) for `c2f eval --trace`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import yaml

from infer import predictions as preds
from infer.coarse import CoarseConfig
from infer.estimate import EstimateConfig, Trace
from infer.grid import GridConfig
from infer.predictor import InferConfig
from infer.refine import RefineConfig
from posecore import pascal3d, records
from posecore.records import RecordError

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_SECTIONS = {"grid": GridConfig, "coarse": CoarseConfig, "refine": RefineConfig,
             "estimate": EstimateConfig}  # fmt: skip


def _build(cls, data: dict, where: str):
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; known: {sorted(names)}")
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**kw)


def load_infer_config(path: str | None) -> InferConfig:
    """An InferConfig from a YAML preset with sections grid, coarse, refine, estimate and the
    keys image_size, image_scale, cache_dir; defaults when path is None."""
    if path is None:
        return InferConfig()
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--config: file not found: {p}")
    data = yaml.safe_load(p.read_text()) or {}
    kw = {}
    for key, value in data.items():
        if key in _SECTIONS:
            kw[key] = _build(_SECTIONS[key], value, f"{p}:{key}")
        elif key == "image_size":
            kw[key] = tuple(value) if value is not None else None
        elif key == "image_scale":
            kw[key] = None if value is None else float(value)
        elif key == "cache_dir":
            kw[key] = value
        else:
            raise ValueError(
                f"{p}: unknown key {key!r}; known: {sorted(_SECTIONS)} + image_size, image_scale, "
                "cache_dir"
            )
    return InferConfig(**kw)


def _parse_K(text: str | None, width: int, height: int) -> np.ndarray:
    if text is None:
        f = pascal3d.PASCAL3D_VIEWPORT
        return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    try:
        fx, fy, cx, cy = (float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--K: expected fx,fy,cx,cy, got {text!r}") from None
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])


def iter_inputs(path: Path, split: str | None, K_text: str | None):
    """Yield (key, image path, K or None (from --K after decoding), split, scene_id, im_id,
    frame or None) for a dataset folder, an image folder or one image."""
    if (path / "dataset.json").is_file():
        splits = (
            [split]
            if split
            else sorted(
                p.name
                for p in path.iterdir()
                if p.is_dir() and not p.name.startswith((".", "models"))
            )
        )
        for sp in splits:
            for scene in records.list_scenes(path, sp):
                for frame in records.read_scene_labels(scene):
                    img = records.find_rgb(scene, frame.im_id)
                    key = f"{sp}/{int(scene.name)}/{frame.im_id}"
                    yield key, img, frame.camera.K, sp, int(scene.name), frame.im_id, frame
    elif path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.suffix.lower() in IMAGE_EXTS)
        if not files:
            raise ValueError(f"--input: no images ({', '.join(IMAGE_EXTS)}) in {path}")
        for i, f in enumerate(files):
            yield f.name, f, None, "", 0, i, None
    elif path.is_file():
        yield path.name, path, None, "", 0, 0, None
    else:
        raise ValueError(f"--input: not found: {path}")


def _gt_boxes(frame, info) -> dict[str, list[list[float]]]:
    boxes: dict[str, list[list[float]]] = {}
    for o in frame.objects:
        if o.cam_from_obj is None or (o.c2f is not None and o.c2f.role != "target"):
            continue
        if o.info is None or o.info.bbox_visib[2] <= 0:
            continue
        boxes.setdefault(info.category_of(o.obj_id), []).append(
            [float(x) for x in o.info.bbox_visib]
        )
    return boxes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="c2f infer", description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--input", required=True)
    ap.add_argument("--out", required=True, help="predictions JSON")
    ap.add_argument("--config", help="YAML preset (configs/infer/*.yaml)")
    ap.add_argument("--viz", help="folder for overlays")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--init", choices=["generative", "boxes"], default="generative")
    ap.add_argument("--boxes", help="JSON of 2D boxes for --init boxes")
    ap.add_argument("--no-multi-object", action="store_true", help="ablate pixel competition")
    ap.add_argument("--split", help="dataset split (default: all)")
    ap.add_argument("--K", help="fx,fy,cx,cy for plain images")
    ap.add_argument("--bop-csv", help="also write the BOP results CSV here")
    ap.add_argument("--max-images", type=int, help="stop after N images")
    ap.add_argument("--trace", help="also write every hypothesis' path (c2f eval --trace)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    try:
        cfg = load_infer_config(args.config)
        from infer.predictor import Predictor

        predictor = Predictor(args.checkpoint, args.device, cfg)
        inp = Path(args.input)
        info = records.read_dataset_info(inp) if (inp / "dataset.json").is_file() else None
        if info is not None and not set(info.categories) & set(predictor.categories):
            raise ValueError(
                f"--checkpoint: {args.checkpoint} is a model of {predictor.categories}, but the "
                f"dataset {inp} has only {sorted(info.categories)}"
            )
        box_file = json.loads(Path(args.boxes).read_text()) if args.boxes else None
        items = list(iter_inputs(inp, args.split, args.K))
    except (ValueError, RecordError, OSError) as exc:
        print(f"c2f infer: {exc}", file=sys.stderr)
        return 2
    if args.max_images:
        items = items[: args.max_images]
    if args.init == "boxes" and box_file is None and info is None:
        print("c2f infer: --init boxes needs --boxes FILE or a dataset --input", file=sys.stderr)
        return 2
    out_images, failed, traces = [], 0, []
    cuboids = {m.name: (m.mesh.lower, m.mesh.upper) for m in predictor.models}
    bar = tqdm(items, desc="images", unit="img", disable=args.quiet)
    for key, path, K, sp, sid, im_id, frame in bar:
        try:
            rgb = records.read_rgb(path)
            if K is None:
                K = _parse_K(args.K, rgb.shape[1], rgb.shape[0])
            boxes = None
            if args.init == "boxes":
                boxes = (
                    box_file.get(key, box_file.get(path.name, {}))
                    if box_file
                    else _gt_boxes(frame, info)
                )
            trace = Trace() if args.trace else None
            ests, timing = predictor.predict(rgb, K, boxes, not args.no_multi_object, trace)
        except (RecordError, ValueError) as exc:
            warnings.warn(f"{path}: skipped ({exc})", stacklevel=1)
            failed += 1
            continue
        objs = []
        for e in ests:
            vp = (
                pascal3d.from_cam_from_obj(e.cam_from_obj, K).to_dict()
                if e.cam_from_obj[2, 3] > 0
                else None
            )
            objs.append(preds.PredictedObject(e.category, e.score, e.cam_from_obj, vp))
        total = timing["features"] + timing["estimate"]
        out_images.append(preds.ImagePrediction(sp, sid, im_id, str(path), total, objs))
        if trace is not None:
            traces.append({"split": sp, "scene_id": sid, "im_id": im_id, "image": str(path),
                           "events": trace.events})  # fmt: skip
        if args.viz:
            from infer.overlays import write_overlay

            gt = None
            if frame is not None and info is not None:
                gt = [
                    (info.category_of(o.obj_id), o.cam_from_obj)
                    for o in frame.objects
                    if o.cam_from_obj is not None and (o.c2f is None or o.c2f.role == "target")
                ]
            name = key.replace("/", "_") + ".png"
            write_overlay(Path(args.viz) / name, rgb, K, ests, cuboids, timing["prepared"],
                          predictor.models, gt)  # fmt: skip
        bar.set_postfix(objects=len(objs), s=f"{total:.1f}")
    preds.write(args.out, out_images, str(args.checkpoint), predictor.categories)
    if args.trace:
        from infer.trace import write_trace

        write_trace(args.trace, traces, str(args.checkpoint))
    if args.bop_csv:
        obj_ids = {}
        if info is not None:
            for oid, m in sorted(info.models.items()):
                obj_ids.setdefault(m.category, oid)
        preds.write_bop_csv(args.bop_csv, out_images, obj_ids)
    n_obj = sum(len(im.objects) for im in out_images)
    print(f"c2f infer: {len(out_images)} images, {n_obj} objects, {failed} skipped -> {args.out}")
    return 0 if out_images or not items else 1
