"""Parts shared by the commands that derive a dataset from another (`c2f augment`,
`c2f occlude`): input checks, reading an image with its masks, per-object figures recomputed
from masks, seeds, the output header (dataset.json, models/).

A derived dataset is written in the format of docs/design.md through
`posecore.records`: each scene folder in one `scene_transaction`, models/ first and
dataset.json last, so a folder without dataset.json is an unfinished run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import posecore
from datasets.provenance import parse_level_bins, recorded_level_bins
from posecore import outputs, records
from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.imageops import LabelledImage
from posecore.levels import DEFAULT_LEVEL_BINS
from posecore.records import C2FInfo, DatasetInfo, FrameRecord


class InputError(ValueError):
    """Bad command-line input, found before anything is written; the message names the
    argument (e.g. "--in: /x has no dataset.json")."""


def run_command(command: str, parser: argparse.ArgumentParser, argv, work: Callable) -> int:
    """Parse `argv` with `parser` and run `work(args)` (returning a summary with `format()` and
    `failed_scenes`, optionally `nothing_written`) under the exit-code rule of docs/design.md,
    "Command line": 2 bad input (an InputError: one line on stderr, nothing written), 1 a
    failed run (an OSError such as a full disk, scenes that failed, or nothing written), 0
    done. `command` names the subcommand in messages."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help or a usage error, already printed by argparse
        return int(exc.code or 0)
    try:
        summary = work(args)
    except InputError as exc:
        print(f"c2f {command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. --out not writable, a full disk: a failed run
        print(f"c2f {command}: failed: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    print(summary.format())
    # a run that wrote no image at all (augment: every copy dropped) failed too
    return 1 if summary.failed_scenes or getattr(summary, "nothing_written", False) else 0


# --------------------------------------------------------------------------- seeds


def seed_for(*parts: int | str) -> int:
    """A 63-bit seed from a base seed and the identity of an item (ints and strings).

    Strings enter through their CRC-32, so an item's seed depends only on what it is (split,
    scene, image, object, ...), never on the order in which items are processed.
    """
    words = [zlib.crc32(p.encode("utf-8")) if isinstance(p, str) else int(p) for p in parts]
    if any(w < 0 for w in words):
        raise ValueError(f"parts: expected non-negative integers or strings, got {parts!r}")
    state = np.random.SeedSequence(words).generate_state(1, dtype=np.uint64)[0]
    return int(state >> np.uint64(1))


# --------------------------------------------------------------------------- input checks


def check_input_dataset(path: str | os.PathLike, arg: str = "--in") -> DatasetInfo:
    """Read DATASET/dataset.json of an input dataset; InputError naming `arg` if unusable."""
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{arg}: {root} is not a folder")
    try:
        return records.read_dataset_info(root)
    except records.RecordError as exc:
        raise InputError(f"{arg}: {root} is not a dataset ({exc})") from None


def list_splits(root: str | os.PathLike) -> list[str]:
    """Split folders of a dataset: sub-folders (not models/, not hidden) holding a scene."""
    root = Path(root)
    out = []
    for p in sorted(root.iterdir()):
        if not p.is_dir() or p.name.startswith(".") or p.name == "models":
            continue
        if any(c.is_dir() and c.name.isdigit() for c in p.iterdir()):
            out.append(p.name)
    return out


def resolve_splits(root: str | os.PathLike, requested: list[str] | None) -> list[str]:
    """The splits to process: all of them, or the requested ones (InputError naming --split)."""
    for split in requested or []:
        try:
            records.check_split_name(split)
        except ValueError as exc:
            raise InputError(str(exc)) from None
    present = list_splits(root)
    if not requested:
        if not present:
            raise InputError(f"--in: {root} holds no split folder with scenes")
        return present
    missing = [s for s in requested if s not in present]
    if missing:
        raise InputError(f"--split: {missing} not in {root} (splits: {present})")
    return list(requested)


def check_output(
    src: Path, out: Path, overwrite: bool, inputs: outputs.Paths = (), datasets: outputs.Paths = ()
) -> None:
    """Refuse an output inside the input (or the reverse, or inside another folder read:
    `datasets`, or a file read: `inputs`; posecore.outputs), an output that cannot be written,
    and a non-empty output folder unless `overwrite` (then its scene folders are replaced one
    by one)."""
    refuse_overlaps([("--out", out)], inputs, [("--in", src), *datasets])
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"--out: {out} is not empty (pass --overwrite to write over it)")
    try:
        outputs.check_output_dir(out, "--out")
    except ValueError as exc:
        raise InputError(str(exc)) from None


def refuse_overlaps(
    outs: outputs.Paths, inputs: outputs.Paths = (), datasets: outputs.Paths = ()
) -> None:
    """posecore.outputs.check_overlaps, its refusal an InputError (bad input, exit 2)."""
    try:
        outputs.check_overlaps(outs, inputs, datasets)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def parse_pair(text: str, arg: str, positive: bool = True) -> tuple[float, float]:
    """'A,B' -> (A, B) with A < B (and A > 0 when `positive`); InputError naming `arg`."""
    parts = text.split(",")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"{arg}: expected two numbers A,B, got {text!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or not lo < hi or (positive and lo <= 0):
        want = "0 < A < B" if positive else "A < B"
        raise InputError(f"{arg}: expected {want}, got {text!r}")
    return lo, hi


# --------------------------------------------------------------------------- reading


@dataclass
class SourceImage:
    """One input image with its labels, as read from a scene folder."""

    split: str
    scene_id: int
    frame: FrameRecord
    image: LabelledImage
    ext: str  # the rgb file's extension, kept for the output (".png" or ".jpg")
    #: planar depth (H, W) float32 metres, 0 = none; None when the image has no depth file
    depth: np.ndarray | None = None


def read_depth_of(
    scene: Path, im_id: int, shape: tuple[int, int], depth_scale: float
) -> np.ndarray | None:
    """The planar depth (H, W) float32 metres (0 = none) of one image: its EXR, else its BOP
    PNG times `depth_scale` (scene_camera.json's, mm per unit); None without either
    (RecordError when one is unreadable or of another size than `shape`)."""
    exr = records.depth_path(scene, im_id)
    png = records.depth_png_path(scene, im_id)
    if exr.is_file():
        depth, where = records.read_depth(exr), exr
    elif png.is_file():
        mm = records.read_depth_png(png).astype(np.float64) * depth_scale
        depth, where = (mm * METRES_PER_BOP_UNIT).astype(np.float32), png
    else:
        return None
    if depth.shape != tuple(shape):
        raise records.RecordError(
            f"{where}: expected depth of shape {tuple(shape)}, got {depth.shape}"
        )
    return depth


def read_image(split: str, scene: Path, frame: FrameRecord) -> SourceImage:
    """Read the rgb of `frame`, every mask file that exists and its depth (`read_depth_of`;
    RecordError when unreadable)."""
    path = records.find_rgb(scene, frame.im_id)
    rgb = records.read_rgb(path)
    H, W = rgb.shape[:2]
    full: list[np.ndarray | None] = []
    visib: list[np.ndarray | None] = []
    for gt_id in range(len(frame.objects)):
        for visible, out in ((False, full), (True, visib)):
            p = records.mask_path(scene, frame.im_id, gt_id, visible=visible)
            out.append(records.read_mask(p, (H, W)) if p.is_file() else None)
    image = LabelledImage(
        rgb,
        frame.camera.K,
        [o.cam_from_obj for o in frame.objects],
        full if any(m is not None for m in full) else None,
        visib if any(m is not None for m in visib) else None,
    )
    ext = ".jpg" if path.suffix.lower() in (".jpg", ".jpeg") else ".png"
    depth = read_depth_of(scene, frame.im_id, (H, W), frame.camera.depth_scale)
    return SourceImage(split, int(scene.name), frame, image, ext, depth)


def mask_of(masks: list[np.ndarray | None] | None, i: int) -> np.ndarray | None:
    return None if masks is None else masks[i]


# --------------------------------------------------------------------------- figures


# One definition each, in posecore.records (re-exported for the commands using them here).
bbox_of = records.bbox_of_mask
gt_info_from_masks = records.gt_info_from_masks


def occ_ratio_of(full: np.ndarray, visib: np.ndarray) -> float | None:
    """(full silhouette inside the image - visible) / full inside the image (docs/design.md);
    None when the full silhouette has no pixel in the image."""
    n_all = int(full.sum())
    if n_all == 0:
        return None
    return float((n_all - int((visib & full).sum())) / n_all)


def occluder_pixels(
    i: int, masks: list[np.ndarray | None], masks_visib: list[np.ndarray | None]
) -> dict[int, int]:
    """{gt_id j: pixels of object i's full silhouette where object j is visible}, j != i."""
    full = masks[i]
    out: dict[int, int] = {}
    if full is None:
        return out
    for j, vj in enumerate(masks_visib):
        if j == i or vj is None:
            continue
        n = int((full & vj).sum())
        if n:
            out[j] = n
    return out


def c2f_or_default(obj: records.ObjectRecord, info: DatasetInfo) -> C2FInfo:
    """The object's scene_gt_c2f entry, or a fresh one (category from dataset.json)."""
    if obj.c2f is not None:
        return obj.c2f
    model = info.models.get(int(obj.obj_id))
    return C2FInfo(
        category=model.category if model else "", instance=model.instance if model else ""
    )


def source_level_bins(info: DatasetInfo) -> dict[int, tuple[float, float]]:
    """The occlusion level bins of a dataset as c2f check reads them: the nearest recorded in
    its generator chain (datasets.provenance.recorded_level_bins), else DEFAULT_LEVEL_BINS (also
    for malformed ones, which check reports on the source). A derived dataset records the bins
    it used (write_header_last), so check reads its levels in the same bins."""
    value = recorded_level_bins(info.generator)
    if value is not None:
        try:
            return parse_level_bins(value)
        except ValueError:
            pass
    return dict(DEFAULT_LEVEL_BINS)


def is_target(obj: records.ObjectRecord) -> bool:
    """Targets: objects whose role is "target" (or that have no scene_gt_c2f entry)."""
    return obj.c2f is None or obj.c2f.role == "target"


# --------------------------------------------------------------------------- writing


def write_image_files(
    scene_tmp: Path, im_id: int, image: LabelledImage, ext: str, depth: np.ndarray | None = None
) -> None:
    """Write rgb/<im_id><ext>, the masks that exist (mask/, mask_visib/) of one image and its
    depth (H, W) metres when given (depth/<im_id>.exr and BOP's .png: records.write_depth)."""
    records.write_rgb(records.rgb_path(scene_tmp, im_id, ext), image.rgb)
    if depth is not None:
        records.write_depth(records.depth_path(scene_tmp, im_id), depth)
    for visible, masks in ((False, image.masks), (True, image.masks_visib)):
        if masks is None:
            continue
        for gt_id, m in enumerate(masks):
            if m is not None:
                records.write_mask(records.mask_path(scene_tmp, im_id, gt_id, visible), m)


def finish_infos(frames: list[FrameRecord]) -> None:
    """scene_gt_info is all or nothing per scene (records.write_scene_labels): drop it when
    any object lacks an entry."""
    if any(o.info is None for f in frames for o in f.objects):
        for f in frames:
            for o in f.objects:
                o.info = None


def _link_or_copy(src: str, dst: str) -> str:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst


def copy_models(src: Path, out: Path) -> None:
    """Hard-link (or copy, across file systems) src/models/ into out/models/."""
    models = src / "models"
    if not models.is_dir():
        return
    target = out / "models"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(models, target, copy_function=_link_or_copy)


def write_header_last(
    out: Path,
    src: Path,
    info: DatasetInfo,
    command: str,
    config: dict[str, Any],
    seed: int,
    written: tuple[str, ...],
) -> None:
    """dataset.json of the derived dataset: the input's, with this command as generator.

    `written`: the per-image file kinds the command writes wherever the source has them; the
    output declares those the source declared (records.derived_files). generator.level_bins
    records the bins its levels are in (source_level_bins).
    """
    bins = source_level_bins(info)
    derived = DatasetInfo(
        name=f"{info.name}-{command}",
        length_unit=info.length_unit,
        categories=info.categories,
        models=info.models,
        generator={
            "name": f"c2f {command}",
            "version": posecore.__version__,
            "config": config,
            "seed": int(seed),
            "level_bins": {str(k): [float(lo), float(hi)] for k, (lo, hi) in sorted(bins.items())},
            "source": {"path": str(src), "name": info.name, "generator": info.generator},
        },
        files=records.derived_files(info.files, written),
    )
    records.write_dataset_info(out, derived)
