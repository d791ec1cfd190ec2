"""Read a dataset with the BOP toolkit's own readers: does bop_toolkit_lib load our files?

    python bench/bop_toolkit_check.py BOP_TOOLKIT_CHECKOUT DATASET [--split S ...]
        [--max-images N]

BOP_TOOLKIT_CHECKOUT is a clone of https://github.com/thodan/bop_toolkit (not on PyPI; its
inout module needs numpy, imageio and pypng: `pip install imageio pypng`). Per scene it runs
`inout.load_scene_gt`, `load_scene_camera` and `load_json` (scene_gt_info.json), per image
`load_im` (rgb, mask/, mask_visib/) and `load_depth` (depth/<im_id>.png), and per model
`load_json` (models/models_info.json) and `load_ply`, and checks what they return: shapes and
dtypes (K 3x3, R 3x3 orthonormal, t 3x1; masks uint8 0/255 of the rgb's size; depth 16-bit),
mask pixel counts against scene_gt_info.json, depth PNG x depth_scale against our EXR (within
one quantum), PLY bounds against models_info.json.

Prints one JSON line: {bench, toolkit, dataset, splits, scenes, images, objects, rgb, masks,
depth_pngs, depth_max_err_quanta, models, errors, first_errors}. Exit 0 when everything read
and agreed, 1 when something did not (see first_errors), 2 when the checkout or the dataset
cannot be used (one line on stderr).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from posecore import records

TOOLKIT_URL = "https://github.com/thodan/bop_toolkit"


class Unusable(Exception):
    """The checkout or the dataset cannot be used at all (exit 2)."""


def load_toolkit(checkout: Path):
    """bop_toolkit_lib.inout imported from `checkout`; Unusable with the reason otherwise."""
    if not checkout.is_dir():
        raise Unusable(
            f"BOP_TOOLKIT_CHECKOUT: {checkout} is not a folder (clone {TOOLKIT_URL} there)"
        )
    if not (checkout / "bop_toolkit_lib" / "inout.py").is_file():
        raise Unusable(
            f"BOP_TOOLKIT_CHECKOUT: {checkout} has no bop_toolkit_lib/inout.py "
            f"(expected a clone of {TOOLKIT_URL})"
        )
    sys.path.insert(0, str(checkout.resolve()))
    try:
        inout = importlib.import_module("bop_toolkit_lib.inout")
    except Exception as exc:  # a missing requirement (imageio, pypng, ...) or a broken file
        raise Unusable(
            f"BOP_TOOLKIT_CHECKOUT: cannot import bop_toolkit_lib.inout from {checkout} "
            f"({type(exc).__name__}: {exc}); install its requirements "
            "(pip install imageio pypng)"
        ) from None
    where = Path(inout.__file__ or checkout).resolve()
    if checkout.resolve() not in where.parents:
        raise Unusable(
            f"BOP_TOOLKIT_CHECKOUT: bop_toolkit_lib was imported from {where}, not from "
            f"{checkout} (an installed copy shadows it)"
        )
    return inout


class Checker:
    def __init__(self, inout, root: Path, max_images: int | None):
        self.inout = inout
        self.root = root
        self.max_images = max_images
        self.counts = dict.fromkeys(
            ("splits", "scenes", "images", "objects", "rgb", "masks", "depth_pngs", "models"), 0
        )
        self.depth_err_quanta: float | None = None
        self.errors: list[str] = []
        self.obj_ids: set[int] = set()

    def error(self, path: Path | str, message: str) -> None:
        p = Path(path)
        rel = p.relative_to(self.root).as_posix() if self.root in p.parents else str(p)
        self.errors.append(f"{rel}: {message}")

    def guarded(self, path: Path, fn, *args):
        """fn(*args), or None with an error naming `path` when it raises."""
        try:
            return fn(*args)
        except Exception as exc:  # the toolkit raises whatever its readers raise
            self.error(path, f"{type(exc).__name__}: {exc}")
            return None

    # ------------------------------------------------------------------ models

    def models(self) -> None:
        info_path = self.root / "models" / "models_info.json"
        if not info_path.is_file():
            self.error(info_path, "file not found")
            return
        info = self.guarded(info_path, self.inout.load_json, str(info_path), True)
        if not isinstance(info, dict):
            return
        for obj_id, entry in sorted(info.items()):
            if not isinstance(obj_id, int):
                self.error(info_path, f"key {obj_id!r} is not an integer obj_id")
                continue
            self.obj_ids.add(obj_id)
            ply = self.root / "models" / f"obj_{obj_id:06d}.ply"
            model = self.guarded(ply, self.inout.load_ply, str(ply))
            if model is None:
                continue
            self.counts["models"] += 1
            pts = np.asarray(model["pts"])
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
                self.error(ply, f"load_ply gave pts of shape {pts.shape}")
                continue
            if "faces" not in model or len(model["faces"]) == 0:
                self.error(ply, "load_ply found no faces")
            lo, size = pts.min(0), pts.max(0) - pts.min(0)
            want_lo = np.array([entry.get(f"min_{a}", np.nan) for a in "xyz"], float)
            want_size = np.array([entry.get(f"size_{a}", np.nan) for a in "xyz"], float)
            tol = 1e-3 * max(1.0, float(entry.get("diameter", 0.0)))
            if not (np.abs(lo - want_lo).max() <= tol and np.abs(size - want_size).max() <= tol):
                self.error(info_path, f"[{obj_id}]: bounds disagree with {ply.name}")

    # ------------------------------------------------------------------ scenes

    def splits(self) -> list[Path]:
        found = []
        for p in sorted(self.root.iterdir()):
            if p.is_dir() and p.name != "models" and not p.name.startswith("."):
                if any(c.is_dir() and c.name.isdigit() for c in p.iterdir()):
                    found.append(p)
        return found

    def scene(self, scene: Path) -> None:
        io = self.inout
        gt_path, cam_path = scene / "scene_gt.json", scene / "scene_camera.json"
        info_path = scene / "scene_gt_info.json"
        scene_gt = self.guarded(gt_path, io.load_scene_gt, str(gt_path))
        scene_camera = self.guarded(cam_path, io.load_scene_camera, str(cam_path))
        gt_info = (
            self.guarded(info_path, io.load_json, str(info_path), True)
            if info_path.is_file()
            else None
        )
        if scene_gt is None or scene_camera is None:
            return
        self.counts["scenes"] += 1
        for im_id in sorted(scene_camera):
            if self.max_images is not None and self.counts["images"] >= self.max_images:
                return
            self.image(scene, im_id, scene_camera[im_id], scene_gt.get(im_id), gt_info)

    def image(self, scene: Path, im_id: int, cam: dict, gts: list | None, gt_info) -> None:
        io = self.inout
        self.counts["images"] += 1
        cam_path = scene / "scene_camera.json"
        K = np.asarray(cam.get("cam_K"))
        if K.shape != (3, 3) or not np.allclose(K[2], [0, 0, 1]):
            self.error(cam_path, f"[{im_id}].cam_K: {K.tolist()} is not a 3x3 pinhole matrix")
        scale = cam.get("depth_scale")
        if not isinstance(scale, int | float) or not scale > 0:
            self.error(cam_path, f"[{im_id}].depth_scale: {scale!r} is not a number > 0")
            scale = None
        if gts is None:
            self.error(scene / "scene_gt.json", f"[{im_id}]: missing")
            return
        size = None
        rgb = next(
            (p for ext in (".png", ".jpg") if (p := scene / "rgb" / f"{im_id:06d}{ext}").is_file()),
            None,
        )
        if rgb is None:
            self.error(scene / "rgb" / f"{im_id:06d}.png", "file not found")
        else:
            im = self.guarded(rgb, io.load_im, str(rgb))
            if im is not None:
                self.counts["rgb"] += 1
                if im.dtype != np.uint8 or im.ndim != 3 or im.shape[2] != 3:
                    self.error(rgb, f"load_im gave {im.dtype} {im.shape}, expected uint8 HxWx3")
                size = im.shape[:2]
        depth_png = scene / "depth" / f"{im_id:06d}.png"
        if depth_png.is_file():
            self.depth(depth_png, scene, im_id, size, scale)
        infos = gt_info.get(im_id) if isinstance(gt_info, dict) else None
        for gt_id, gt in enumerate(gts):
            self.counts["objects"] += 1
            self.object(scene, im_id, gt_id, gt, infos[gt_id] if infos else None, size)

    def depth(self, path: Path, scene: Path, im_id: int, size, scale: float | None) -> None:
        d = self.guarded(path, self.inout.load_depth, str(path))
        if d is None:
            return
        self.counts["depth_pngs"] += 1
        raw = self.guarded(path, self.inout.load_im, str(path))
        if raw is not None and raw.dtype != np.uint16:
            self.error(path, f"stored as {raw.dtype}, expected 16-bit (uint16)")
        if size is not None and d.shape != tuple(size):
            self.error(path, f"shape {d.shape}, the rgb is {tuple(size)}")
            return
        exr = records.depth_path(scene, im_id)
        if scale is None or not exr.is_file():
            return
        ours = records.read_depth(exr).astype(np.float64) * 1000.0  # metres -> mm
        err = float(np.abs(d.astype(np.float64) * scale - ours).max()) / scale
        self.depth_err_quanta = max(self.depth_err_quanta or 0.0, err)
        if err > 1.0 + 1e-6:
            self.error(path, f"load_depth x depth_scale {scale} is {err:.3g} quanta off {exr.name}")

    def object(self, scene: Path, im_id: int, gt_id: int, gt: dict, info, size) -> None:
        where = f"[{im_id}][{gt_id}]"
        gt_path = scene / "scene_gt.json"
        obj_id = gt.get("obj_id")
        if not isinstance(obj_id, int):
            self.error(gt_path, f"{where}.obj_id: {obj_id!r} is not an integer")
        elif self.obj_ids and obj_id not in self.obj_ids:
            self.error(gt_path, f"{where}.obj_id: {obj_id} is not in models_info.json")
        if "cam_R_m2c" in gt:
            R, t = np.asarray(gt["cam_R_m2c"]), np.asarray(gt.get("cam_t_m2c"))
            if R.shape != (3, 3) or np.abs(R.T @ R - np.eye(3)).max() > 1e-4:
                self.error(gt_path, f"{where}.cam_R_m2c: not a 3x3 rotation")
            if t.shape != (3, 1):
                self.error(gt_path, f"{where}.cam_t_m2c: shape {t.shape}, expected (3, 1)")
        for sub, key in (("mask", "px_count_all"), ("mask_visib", "px_count_visib")):
            path = scene / sub / f"{im_id:06d}_{gt_id:06d}.png"
            if not path.is_file():
                continue
            m = self.guarded(path, self.inout.load_im, str(path))
            if m is None:
                continue
            self.counts["masks"] += 1
            if m.dtype != np.uint8 or m.ndim != 2 or not set(np.unique(m)) <= {0, 255}:
                self.error(path, f"load_im gave {m.dtype} {m.shape}, expected uint8 HxW 0/255")
                continue
            if size is not None and m.shape != tuple(size):
                self.error(path, f"shape {m.shape}, the rgb is {tuple(size)}")
            if isinstance(info, dict) and info.get(key) != int((m > 0).sum()):
                self.error(
                    scene / "scene_gt_info.json",
                    f"{where}.{key}: {info.get(key)} but {sub}/{path.name} has "
                    f"{int((m > 0).sum())} pixel(s)",
                )

    def run(self, splits: list[str] | None) -> dict[str, Any]:
        self.models()
        present = self.splits()
        if splits:
            missing = sorted(set(splits) - {p.name for p in present})
            if missing:
                raise Unusable(f"--split: {missing} not in {self.root}")
            present = [p for p in present if p.name in splits]
        for split in present:
            self.counts["splits"] += 1
            for scene in records.list_scenes(self.root, split.name):
                self.scene(scene)
        return {
            **self.counts,
            "depth_max_err_quanta": self.depth_err_quanta,
            "errors": len(self.errors),
            "first_errors": self.errors[:10],
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkout", type=Path, metavar="BOP_TOOLKIT_CHECKOUT")
    ap.add_argument("dataset", type=Path, metavar="DATASET")
    ap.add_argument("--split", action="append", help="split to read (repeatable; default: all)")
    ap.add_argument("--max-images", type=int, default=None, help="stop after N images")
    args = ap.parse_args(argv)
    try:
        inout = load_toolkit(args.checkout)
        root = args.dataset
        if not (root / "dataset.json").is_file() and not (root / "models").is_dir():
            raise Unusable(f"DATASET: {root} is not a dataset (no dataset.json, no models/)")
        out = Checker(inout, args.dataset.resolve(), args.max_images).run(args.split)
    except Unusable as exc:
        print(f"bop_toolkit_check: error: {exc}", file=sys.stderr)
        return 2
    line = {
        "bench": "bop_toolkit_check",
        "toolkit": str(args.checkout),
        "dataset": str(args.dataset),
        **out,
    }
    print(json.dumps(line))
    return 1 if out["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
