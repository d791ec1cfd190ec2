"""`c2f infer`: coarse-to-fine 6D pose estimation with a trained checkpoint.

    c2f infer [--checkpoint RUN/checkpoints/last.pt] --input DIR|IMAGE --out PRED.json
              [--config configs/infer/X.yaml] [--viz DIR] [--device cpu|cuda|cuda:K]
              [--init generative|boxes] [--boxes FILE] [--no-multi-object]
              [--split S] [--K fx,fy,cx,cy | --fov DEG] [--bop-csv PATH]
              [--max-images N] [--shard I/N] [--trace TRACE.json]

Without --checkpoint the shipped car model runs (infer/models/car.pt, infer.shipped; a line on
stderr names it). --input is a dataset folder (dataset.json: every image of the split(s), with
its K and, for --viz and --init boxes, its ground truth), a folder of images, or one image (then
the camera is --K, else --fov, else the EXIF focal length, else a 55-degree horizontal field of
view, with a one-line notice per image: infer.intrinsics).
--init boxes starts from 2D boxes instead of generative proposals (the paper's detector
ablation): the ground truth's visible boxes of the dataset (an oracle detector), or --boxes, a
JSON {"image key": {"category": [[x, y, w, h], ...]}} with keys "split/scene_id/im_id" or
image file names. --trace records every hypothesis' path through the estimator (proposed,
refined, dropped as a duplicate, final) for `c2f eval --trace`.

Dataset scale (infer.runs, docs/design.md "Predictions at dataset scale"): each image's
predictions are appended to `<--out>.partial.jsonl` as they are made, and the outputs are
written (atomically, images in (split, scene_id, im_id) order) when the shard's last image is
done, the partial file removed. Re-running the same command after a kill resumes: finished
images are skipped; a partial file of other arguments (checkpoint or calibration bytes,
config, --init/--boxes/--K/--fov/--split/--max-images, the input's image list, --shard,
--trace) is refused. --shard I/N estimates images i % N == I of the input (after
--max-images), the convention of `c2f synth --shard`; `c2f merge` joins the N outputs. One
process per GPU: `for k in 0 1 2 3; do c2f infer ... --out P$k.json --shard $k/4
--device cuda:$k & done; wait`; processes may share the coarse cache folder (atomic writes).

Exit codes: 0 done; 2 bad input (a bad argument, config, checkpoint or input, named in one line;
every argument is checked before the model loads, the partial file right after it, and nothing
is written before all pass); 1 a failed run (no image could be estimated, or an output could
not be written); 130, 143, 129 after SIGINT, SIGTERM, SIGHUP (one line; the same command
resumes). An unreadable image is skipped with a warning (and tried again by a resumed run).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from dataclasses import replace
from pathlib import Path

from infer import predictions as preds
from infer import runs
from infer.args import add_device_argument, check_device, iter_inputs
from infer.config import InferConfig, load_infer_config
from infer.intrinsics import DEFAULT_FOV_DEG, check_fov, parse_K, photo_intrinsics
from infer.paths import check_output_dir, check_output_file, check_overlaps
from posecore import interrupt, pascal3d, records
from posecore.records import RecordError
from posecore.shards import parse_shard


def _read_boxes(path: str) -> dict[str, dict[str, list[list[float]]]]:
    """The --boxes file: {"image key": {"category": [[x, y, w, h], ...]}}, checked."""
    data = records.read_json(path)
    if not isinstance(data, dict):
        raise ValueError(f"--boxes: {path}: expected a mapping of image keys, got {data!r:.60}")
    for key, per_cat in data.items():
        if not isinstance(per_cat, dict):
            raise ValueError(f"--boxes: {path}[{key!r}]: expected a mapping of categories")
        for cat, boxes in per_cat.items():
            where = f"--boxes: {path}[{key!r}][{cat!r}]"
            if not isinstance(boxes, list):
                raise ValueError(f"{where}: expected a list of [x, y, w, h], got {boxes!r:.60}")
            for i, b in enumerate(boxes):
                ok = isinstance(b, list) and len(b) == 4
                ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in b)
                ok = ok and all(math.isfinite(x) for x in b) and b[2] > 0 and b[3] > 0
                if not ok:
                    raise ValueError(f"{where}[{i}]: expected [x, y, w, h], w, h > 0, got {b!r}")
    return data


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


def _prepare(args) -> tuple[InferConfig, list, records.DatasetInfo | None, dict | None]:
    """Everything checked before the model loads or any output is touched: (config, inputs,
    the dataset's info or None, the --boxes file or None); ValueError names the argument."""
    cfg = load_infer_config(args.config)
    if args.no_multi_object:
        cfg = replace(cfg, estimate=replace(cfg.estimate, multi_object=False))
    check_output_file(args.out, "--out")
    for flag, value in (("--trace", args.trace), ("--bop-csv", args.bop_csv)):
        if value is not None:
            check_output_file(value, flag)
    if args.viz is not None:
        check_output_dir(args.viz, "--viz")
    inp = Path(args.input)
    check_overlaps(
        [("--out", args.out), ("--out", runs.partial_path(args.out)), ("--trace", args.trace),
         ("--bop-csv", args.bop_csv), ("--viz", args.viz)],
        [("--checkpoint", args.checkpoint), ("--boxes", args.boxes), ("--config", args.config),
         ("--input", None if inp.is_dir() else inp)],
        [("--input", inp if inp.is_dir() else None)],
    )  # fmt: skip
    if args.max_images is not None and args.max_images < 1:
        raise ValueError(f"--max-images: expected an integer >= 1, got {args.max_images}")
    check_device(args.device)
    inp = Path(args.input)
    is_dataset = (inp / "dataset.json").is_file()
    if args.K is not None:
        parse_K(args.K)
        if is_dataset:
            raise ValueError(f"--K: {inp} is a dataset, whose images have their own camera")
    if args.fov is not None:
        check_fov(args.fov)
        if is_dataset:
            raise ValueError(f"--fov: {inp} is a dataset, whose images have their own camera")
        if args.K is not None:
            raise ValueError("--fov: give --K or --fov, not both")
    if args.split is not None and not is_dataset:
        raise ValueError(f"--split: {inp} is not a dataset folder (no dataset.json)")
    if args.boxes is not None and args.init != "boxes":
        raise ValueError("--boxes: only with --init boxes")
    if args.init == "boxes" and args.boxes is None and not is_dataset:
        raise ValueError("--init boxes: needs --boxes FILE or a dataset --input")
    box_file = _read_boxes(args.boxes) if args.boxes else None
    info = records.read_dataset_info(inp) if is_dataset else None
    items = list(iter_inputs(inp, args.split))
    if args.max_images:
        items = items[: args.max_images]
    return cfg, items, info, box_file


def _run_identity(args, cfg: InferConfig, items: list, calibration: Path | None) -> dict:
    """This run's identity (infer.runs): what a resume must match, and shards of one job."""
    from train.checkpoint import checkpoint_path

    inp = Path(args.input)
    root = inp if inp.is_dir() else inp.parent
    rel = [(sp, sid, im_id, Path(path).relative_to(root).as_posix())
           for _key, path, _K, sp, sid, im_id, _frame in items]  # fmt: skip
    options = {
        "init": args.init,
        "boxes_sha256": runs.file_sha256(args.boxes) if args.boxes else None,
        "K": list(parse_K(args.K)) if args.K is not None else None,
        "fov": args.fov,
        "split": args.split,
        "max_images": args.max_images,
    }
    return runs.run_identity(
        shard=args.shard,
        images=runs.images_identity(rel),
        checkpoint_sha256=runs.file_sha256(checkpoint_path(args.checkpoint)),
        calibration_sha256=runs.file_sha256(calibration) if calibration is not None else None,
        config=runs.config_identity(cfg),
        options=options,
    )


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 done, 2 bad input (nothing written), 1 a failed run (no image could be
    estimated, or an output could not be written), 130 interrupted (resumable)."""
    ap = argparse.ArgumentParser(prog="c2f infer", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--checkpoint",
        help="a checkpoint or packed model (c2f pack); default: the shipped car model "
        "(infer/models/car.pt, infer.shipped)",
    )
    ap.add_argument("--input", required=True)
    ap.add_argument("--out", required=True, help="predictions JSON")
    ap.add_argument("--config", help="YAML preset (configs/infer/*.yaml)")
    ap.add_argument("--viz", help="folder for overlays")
    add_device_argument(ap)
    ap.add_argument("--init", choices=["generative", "boxes"], default="generative")
    ap.add_argument("--boxes", help="JSON of 2D boxes for --init boxes")
    ap.add_argument(
        "--no-multi-object",
        action="store_true",
        help="ablate pixel competition (as estimate.multi_object: false)",
    )
    ap.add_argument("--split", help="dataset split (default: all)")
    ap.add_argument("--K", help="fx,fy,cx,cy (pixels) for plain images")
    ap.add_argument(
        "--fov",
        type=float,
        help="horizontal field of view (degrees) of plain images; default: the EXIF focal "
        f"length, else {DEFAULT_FOV_DEG:g} (infer.intrinsics)",
    )
    ap.add_argument("--bop-csv", help="also write the BOP results CSV here")
    ap.add_argument("--max-images", type=int, help="stop after N images")
    ap.add_argument(
        "--shard",
        type=parse_shard,
        default=(0, 1),
        help="I/N: estimate only images i %% N == I of the input (after --max-images), as "
        "c2f synth --shard; combine the N outputs with c2f merge",
    )
    ap.add_argument("--trace", help="also write every hypothesis' path (c2f eval --trace)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    partial = runs.partial_path(args.out)
    try:
        if args.checkpoint is None:
            from infer import shipped

            args.checkpoint = str(shipped.default_model())
            if not args.quiet:
                print(f"c2f infer: no --checkpoint: the shipped model, "
                      f"{shipped.describe(Path(args.checkpoint))}", file=sys.stderr)  # fmt: skip
        cfg, items, info, box_file = _prepare(args)
        index, count = args.shard
        mine = [i for i in range(len(items)) if i % count == index]
        from infer.predictor import Predictor

        predictor = Predictor(args.checkpoint, args.device, cfg)
        if info is not None and not set(info.categories) & set(predictor.categories):
            raise ValueError(
                f"--checkpoint: {args.checkpoint} is a model of {predictor.categories}, but the "
                f"dataset {args.input} has only {sorted(info.categories)}"
            )
        identity = _run_identity(args, cfg, items, predictor.calibration_path)
        header = runs.make_header(identity, bool(args.trace))
        keys = [(sp, sid, im_id) for _k, _p, _K, sp, sid, im_id, _f in items]
        state = runs.read_partial(partial, header, keys)
        writer = runs.PartialWriter(partial, header, state.valid_bytes)
    except (ValueError, OSError) as exc:  # ConfigError, RecordError, CheckpointError too
        print(f"c2f infer: {exc}", file=sys.stderr)
        return 2
    try:
        return _estimate(args, predictor, cfg, items, mine, info, box_file, identity, state, writer)
    finally:
        writer.close()


def _estimate(args, predictor, cfg, items, mine, info, box_file, identity, state, writer) -> int:
    """Estimate this shard's images not yet in the partial file, appending each as it is made;
    then, all done, write the outputs and remove the partial file. The exit code."""
    from tqdm import tqdm

    from infer.estimate import NULL_TRACE, Trace  # torch: not for --help or a bad argument

    if predictor.calibration_path is not None and not args.quiet:
        p = cfg.estimate.min_probability
        dropped = f"estimates under {p:g} dropped" if p > 0 else "none dropped"
        print(f"c2f infer: probabilities from {predictor.calibration_path} ({dropped})",
              file=sys.stderr)  # fmt: skip
    if state.done and not args.quiet:
        print(f"c2f infer: resuming {writer.path}: {len(state.done)} of {len(mine)} images done",
              file=sys.stderr)  # fmt: skip
    lines = dict(state.done)  # index -> {"image": entry, "trace": entry (with --trace)}
    failed = 0
    cuboids = {m.name: (m.mesh.lower, m.mesh.upper) for m in predictor.models}
    todo = [i for i in mine if i not in lines]
    bar = tqdm(todo, desc="images", unit="img", disable=args.quiet)
    try:
        for i in bar:
            key, path, K, sp, sid, im_id, frame = items[i]
            try:
                rgb = records.read_rgb(path)
                if K is None:
                    K, note = photo_intrinsics(path, rgb.shape[1], rgb.shape[0], args.K, args.fov)
                    if not args.quiet:
                        tqdm.write(f"c2f infer: camera of {note}", file=sys.stderr)
                boxes = None
                if args.init == "boxes":
                    boxes = (
                        box_file.get(key, box_file.get(path.name, {}))
                        if box_file is not None
                        else _gt_boxes(frame, info)
                    )
                trace = Trace() if args.trace else NULL_TRACE
                ests, timing = predictor.predict(rgb, K, boxes, trace)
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
                objs.append(preds.PredictedObject(e.category, e.score, e.cam_from_obj, vp,
                                                  e.extra.get("probability")))  # fmt: skip
            total = timing["features"] + timing["estimate"]
            entry = preds.image_record(
                preds.ImagePrediction(sp, sid, im_id, str(path), total, objs)
            )
            trace_entry = None
            if isinstance(trace, Trace):
                trace_entry = records.finite_or_none(
                    {
                        "split": sp,
                        "scene_id": sid,
                        "im_id": im_id,
                        "image": str(path),
                        "events": trace.events,
                    }  # fmt: skip
                )
            try:
                writer.append(i, entry, trace_entry)
            except OSError as exc:
                print(f"c2f infer: cannot write {writer.path}: {exc}", file=sys.stderr)
                return 1
            lines[i] = {"image": entry, "trace": trace_entry}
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
                prep_host, models_host = predictor.on_host(timing["prepared"])  # numpy drawing
                try:
                    write_overlay(Path(args.viz) / name, rgb, K, ests, cuboids, prep_host,
                                  models_host, gt)  # fmt: skip
                except OSError as exc:
                    print(f"c2f infer: --viz: cannot write {name}: {exc}", file=sys.stderr)
                    return 1
            bar.set_postfix(objects=len(objs), s=f"{total:.1f}")
    except KeyboardInterrupt as exc:  # posecore.interrupt: SIGINT, SIGTERM, SIGHUP
        print(f"c2f infer: stopped by {interrupt.signal_name(exc)} with {len(lines)} of "
              f"{len(mine)} images done (in {writer.path}); the same command resumes",
              file=sys.stderr)  # fmt: skip
        return interrupt.exit_code(exc)
    if mine and not lines:
        writer.close(remove=True)  # nothing was estimated: leave nothing behind
        print(f"c2f infer: none of the {len(mine)} images could be estimated ({failed} "
              f"skipped, see the warnings); nothing written", file=sys.stderr)  # fmt: skip
        return 1
    # the order of the files: by image, whatever order (or run) estimated them
    order = sorted(lines, key=lambda i: preds.image_key(lines[i]["image"]))
    entries = [lines[i]["image"] for i in order]
    run = {**identity, "in_shard": len(mine), "failed": len(mine) - len(entries)}
    try:
        records.atomic_write_json(
            args.out, preds.document(entries, str(args.checkpoint), predictor.categories, run)
        )
        if args.trace:
            from infer.trace import write_trace

            write_trace(args.trace, [lines[i]["trace"] for i in order], str(args.checkpoint))
        if args.bop_csv:
            obj_ids = {}
            if info is not None:
                for oid, m in sorted(info.models.items()):
                    obj_ids.setdefault(m.category, oid)
            images = [preds.image_from_record(e, str(args.out)) for e in entries]
            preds.write_bop_csv(args.bop_csv, images, obj_ids)
    except OSError as exc:
        print(f"c2f infer: cannot write the outputs: {exc}", file=sys.stderr)
        return 1
    writer.close(remove=True)  # every output is written: the run is finished
    n_obj = sum(len(e["objects"]) for e in entries)
    skipped = len(mine) - len(entries)
    shard = f" (shard {args.shard[0]}/{args.shard[1]})" if args.shard[1] > 1 else ""
    print(f"c2f infer: {len(entries)} images{shard}, {n_obj} objects, {skipped} skipped -> "
          f"{args.out}")  # fmt: skip
    return 0
