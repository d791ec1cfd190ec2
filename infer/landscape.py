"""`c2f viz landscape`: the render-and-compare loss along each of the six pose dimensions
around a pose (the paper's Figure 3): azimuth, elevation, theta (degrees), distance (relative),
and the image location px, py (feature-map pixels), each varied alone through the PASCAL3D+
viewpoint of the pose (posecore.pascal3d, one real K).

    c2f viz landscape --checkpoint RUN/checkpoints/last.pt --input DATASET [--split S]
                      [--scene N] [--im N] [--gt-id N] --out landscape.png
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import torch

from infer.paths import check_output_file, check_overlaps
from infer.refine import ImageScores, render_and_compare_loss
from posecore import pascal3d, records
from posecore.camera import check_camera
from posecore.diff import transform_points

#: dimension -> (offsets, unit label); angles in degrees, distance as a factor, pixels on the map
DIMENSIONS = {
    "azimuth": (np.linspace(-180, 180, 73), "deg"),
    "elevation": (np.linspace(-60, 60, 49), "deg"),
    "theta": (np.linspace(-60, 60, 49), "deg"),
    "distance": (np.linspace(0.5, 1.5, 41), "x"),
    "px": (np.linspace(-8, 8, 33), "px"),
    "py": (np.linspace(-8, 8, 33), "px"),
}


def loss_landscape(scores: ImageScores, mesh, K_feat: np.ndarray, cam_from_obj: np.ndarray):
    """{dimension: (offsets (N,), losses (N,))} around cam_from_obj (4, 4) on one image,
    rendered on the device of its scores."""
    vp = pascal3d.from_cam_from_obj(cam_from_obj, K_feat)
    dev = scores.vertex_scores.device
    verts = torch.as_tensor(mesh.vertices, dtype=torch.float32, device=dev)
    faces = torch.as_tensor(mesh.faces, device=dev)
    Kt = torch.as_tensor(K_feat, dtype=torch.float32, device=dev)
    out = {}
    for dim, (offsets, _) in DIMENSIONS.items():
        poses = []
        for o in offsets:
            if dim in ("azimuth", "elevation", "theta"):
                v = dataclasses.replace(vp, **{dim: getattr(vp, dim) + np.radians(o)})
            elif dim == "distance":
                v = dataclasses.replace(vp, distance=vp.distance * o)
            else:
                v = dataclasses.replace(vp, **{dim: getattr(vp, dim) + o})
            poses.append(pascal3d.to_cam_from_obj(v, K_feat))
        T = torch.tensor(np.stack(poses), dtype=torch.float32, device=dev)
        with torch.no_grad():
            vc = transform_points(T[:, :3, :3], T[:, :3, 3], verts)
            losses = render_and_compare_loss(scores, vc, faces, Kt).cpu().numpy()
        out[dim] = (offsets, losses)
    return out


def plot_landscape(landscape: dict, path: str | Path, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(10, 5.5))
    for ax, (dim, (offsets, losses)) in zip(axes.ravel(), landscape.items(), strict=True):
        ax.plot(offsets, losses, "-", color="tab:blue")
        ref = 1.0 if dim == "distance" else 0.0
        ax.axvline(ref, color="tab:red", lw=0.8, ls="--")
        ax.set_title(dim)
        ax.set_xlabel(DIMENSIONS[dim][1])
        ax.set_ylabel("loss")
        ax.grid(alpha=0.3)
    fig.suptitle(title or "render-and-compare loss around the pose (red: the pose)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Exit codes: 0 done, 2 bad input (argument, dataset, image or checkpoint, named in one
    line; nothing written), 1 a failed run (the plot could not be written)."""
    ap = argparse.ArgumentParser(prog="c2f viz landscape", description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--input", required=True, help="dataset folder")
    ap.add_argument("--split", default="test")
    ap.add_argument("--scene", type=int, default=0)
    ap.add_argument("--im", type=int, default=0)
    ap.add_argument("--gt-id", type=int, default=0, help="the ground-truth object to centre on")
    ap.add_argument("--out", required=True, help="PNG")
    args = ap.parse_args(argv)
    try:
        check_output_file(args.out, "--out", (".png", ".pdf", ".svg"))
        records.check_split_name(args.split)
        check_overlaps([("--out", args.out)], [("--checkpoint", args.checkpoint)],
                       [("--input", args.input)])  # fmt: skip
        where = f"{args.split}/{args.scene}"
        scene = records.scene_dir(args.input, args.split, args.scene)
        if not scene.is_dir():
            raise ValueError(f"--scene: no scene {where} in {args.input} ({scene} not found)")
        frames = {f.im_id: f for f in records.read_scene_labels(scene)}
        if args.im not in frames:
            raise ValueError(f"--im: scene {where} has no image {args.im} ({sorted(frames)})")
        frame = frames[args.im]
        if not 0 <= args.gt_id < len(frame.objects):
            n = len(frame.objects)
            raise ValueError(f"--gt-id: image {where}/{args.im} has {n} objects, not {args.gt_id}")
        obj = frame.objects[args.gt_id]
        if obj.cam_from_obj is None:
            raise ValueError(f"--gt-id: object {args.gt_id} of {where}/{args.im} has no pose label")
        info = records.read_dataset_info(args.input)
        category = info.category_of(obj.obj_id)
        rgb = records.read_rgb(records.find_rgb(scene, args.im))
        check_camera(frame.camera.K, rgb.shape[1], rgb.shape[0], f"{scene}: cam_K of {args.im}")
        from infer.predictor import Predictor

        predictor = Predictor(args.checkpoint)
        models = {m.name: m for m in predictor.models}
        if category not in models:
            raise ValueError(
                f"--checkpoint: a model of {sorted(models)}, but the object is a {category}"
            )
    except ValueError as exc:  # RecordError and CheckpointError are ValueErrors
        print(f"c2f viz landscape: {exc}", file=sys.stderr)
        return 2
    model = models[category]
    prep = predictor.prepare(rgb, frame.camera.K)
    scores = ImageScores.compute(prep.feature_map, model.vertex_features, model.clutter)
    land = loss_landscape(scores, model.mesh, prep.K_feat, obj.cam_from_obj)
    try:
        plot_landscape(
            land, args.out, f"{category}: {args.split}/{args.scene}/{args.im} gt {args.gt_id}"
        )
    except OSError as exc:
        print(f"c2f viz landscape: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    print(f"c2f viz landscape: wrote {args.out}")
    return 0


def viz_main(argv: list[str] | None = None) -> int:
    """`c2f viz KIND ...` (kinds: landscape)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print("usage: c2f viz landscape --help")
        return 0 if args else 2
    if args[0] != "landscape":
        print(f"c2f viz: unknown kind {args[0]!r} (kinds: landscape)", file=sys.stderr)
        return 2
    return main(args[1:])
