"""A tiny rendered dataset for tests, benchmarks and smoke runs (no Blender needed).

Each image shows one textured cuboid of category "car" (the cuboid itself is the "CAD model",
so the neural mesh fits it exactly) at a random PASCAL3D+-style viewpoint over a procedural
background, sometimes partly hidden by a flat-coloured rectangle (an occluder, so the visible
mask differs from the full one). Rendered with posecore.diff (per-vertex colours interpolated
by the rasterizer) and written in the dataset format with posecore.records: dataset.json,
scene_camera / scene_gt / scene_gt_info / scene_gt_c2f, rgb, mask, mask_visib.

The surface colour is a smooth function of the 3D position plus a tint per side, so that
every region of the cuboid looks different and features can tell vertices apart.

`categories` (default just "car") makes a several-category set: image i shows one cuboid of
categories[i % n] (TOY_CUBOIDS: a car and a bus), with its own colours and at distances
scaled by its size, so that every category fills the image alike. The car-only set is
byte-identical to the one written before the option existed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from posecore import pascal3d, records
from posecore.cuboid import make_cuboid
from posecore.diff import rasterize, render_features, transform_points
from posecore.textures import procedural_texture

__all__ = ["TOY_CUBOID", "TOY_CUBOIDS", "write_toy_dataset"]

#: The toy car's cuboid (metres, object frame: z up, front toward -y).
TOY_CUBOID = ((-0.9, -2.2, -0.7), (0.9, 2.2, 0.7))
#: The toy categories' cuboids (metres): the car and a bus, longer and taller.
TOY_CUBOIDS = {"car": TOY_CUBOID, "bus": ((-1.25, -5.0, -1.5), (1.25, 5.0, 1.5))}


def _surface_colours(vertices: np.ndarray, sides: np.ndarray, seed: int | list[int]) -> np.ndarray:
    """(V, 3) float colours in [0, 1]: smooth random waves over 3D position + a side tint."""
    rng = np.random.default_rng([*np.atleast_1d(seed).tolist(), 77])
    freqs = rng.normal(size=(3, 3)) * 1.2  # cycles per metre, one wave per channel
    phase = rng.uniform(0, 2 * math.pi, 3)
    tint = rng.uniform(0.0, 1.0, size=(6, 3))
    waves = 0.5 + 0.5 * np.sin(vertices @ freqs * 2 * math.pi / 3 + phase)
    return np.clip(0.55 * waves + 0.45 * tint[sides], 0.0, 1.0)


def write_toy_dataset(
    root: str | Path,
    n_images: int = 12,
    image_size: tuple[int, int] = (96, 128),
    seed: int = 0,
    split: str = "train",
    images_per_scene: int = 6,
    occluder_p: float = 0.3,
    categories: tuple[str, ...] = ("car",),
) -> Path:
    """Render and write a toy dataset; returns `root`. Deterministic for a given seed.

    Args:
        root: dataset folder (created; an existing dataset.json is overwritten).
        n_images: images in the split, one object each.
        image_size: (H, W) pixels.
        split: split folder name (call again with another split to add e.g. "val").
        images_per_scene: images per scene folder.
        occluder_p: probability that a rectangle hides part of the object.
        categories: names in TOY_CUBOIDS; image i shows categories[i % len(categories)].
    """
    root = Path(root)
    H, W = image_size
    unknown = [c for c in categories if c not in TOY_CUBOIDS]
    if not categories or unknown:
        raise ValueError(f"categories: expected names in {sorted(TOY_CUBOIDS)}, got {categories}")
    # model id k + 1 per category; the car keeps its instance name and colours of before
    names = {c: "toy-cuboid" if c == "car" else f"toy-{c}-cuboid" for c in categories}
    records.write_dataset_info(
        root,
        records.DatasetInfo(
            name="toy-cars" if tuple(categories) == ("car",) else "toy",
            length_unit="m",
            categories={c: records.CategoryInfo(list(TOY_CUBOIDS[c][0]), list(TOY_CUBOIDS[c][1]))
                        for c in categories},
            models={k + 1: records.ModelInfo(c, names[c]) for k, c in enumerate(categories)},
            generator={"name": "testing.toydata", "seed": int(seed)},
        ),
    )  # fmt: skip
    shapes = {}
    car_diagonal = float(np.linalg.norm(np.subtract(TOY_CUBOID[1], TOY_CUBOID[0])))
    for k, c in enumerate(categories):
        mesh = make_cuboid(np.array(TOY_CUBOIDS[c][0]), np.array(TOY_CUBOIDS[c][1]), 2400)
        colour_seed = seed if c == "car" else [seed, k, 5]
        vertex_rgb = torch.tensor(_surface_colours(mesh.vertices, mesh.vertex_side, colour_seed))
        size = float(np.linalg.norm(np.subtract(TOY_CUBOIDS[c][1], TOY_CUBOIDS[c][0])))
        shapes[c] = (torch.tensor(mesh.vertices), torch.tensor(mesh.faces), vertex_rgb,
                     size / car_diagonal)  # fmt: skip
    f = 1.2 * W
    K = np.array([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng([seed, 1 if split == "train" else 2])
    n_scenes = math.ceil(n_images / images_per_scene)
    for scene_id in range(n_scenes):
        scene = records.scene_dir(root, split, scene_id)
        frames = []
        for im_id in range(min(images_per_scene, n_images - scene_id * images_per_scene)):
            cat = categories[(scene_id * images_per_scene + im_id) % len(categories)]
            verts, faces, colours, size = shapes[cat]
            vp = pascal3d.Viewpoint(
                azimuth=float(rng.uniform(0, 2 * math.pi)),
                elevation=float(rng.uniform(0.1, 0.5)),
                theta=float(rng.uniform(-0.1, 0.1)),
                distance=float(rng.uniform(9.0, 12.0)) * size,
                px=float((W - 1) / 2 + rng.uniform(-0.1, 0.1) * W),
                py=float((H - 1) / 2 + rng.uniform(-0.1, 0.1) * H),
                focal=f,
            )
            cam_from_obj = pascal3d.to_cam_from_obj(vp, K)
            T = torch.tensor(cam_from_obj)
            vc = transform_points(T[None, :3, :3], T[None, :3, 3], verts)
            frag = rasterize(vc, faces, torch.tensor(K), (H, W), cull_backfaces=True)
            car = render_features(frag, colours)[0].permute(1, 2, 0).numpy()  # (H, W, 3)
            full = frag.mask[0].numpy()
            tex = procedural_texture(int(rng.integers(0, 64)))
            bg = tex[:H, :W] if tex.shape[0] >= H and tex.shape[1] >= W else None
            if bg is None:
                bg = np.resize(tex, (H, W, 3))
            rgb = np.where(full[..., None], car * 255.0, bg.astype(np.float64))
            visible = full.copy()
            if rng.uniform() < occluder_p and full.any():
                ys, xs = np.nonzero(full)
                bw, bh = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
                ow, oh = int(bw * rng.uniform(0.3, 0.5)), int(bh * rng.uniform(0.5, 1.0))
                x0 = int(rng.integers(xs.min(), max(xs.min() + 1, xs.max() - ow + 1)))
                y0 = int(rng.integers(ys.min(), max(ys.min() + 1, ys.max() - oh + 1)))
                rgb[y0 : y0 + oh, x0 : x0 + ow] = rng.uniform(0, 255, 3)
                visible[y0 : y0 + oh, x0 : x0 + ow] = False
            rgb = np.clip(rgb + rng.normal(0, 3.0, rgb.shape), 0, 255).astype(np.uint8)
            records.write_rgb(records.rgb_path(scene, im_id), rgb)
            records.write_mask(records.mask_path(scene, im_id, 0, visible=False), full)
            records.write_mask(records.mask_path(scene, im_id, 0, visible=True), visible)
            n_all, n_vis = int(full.sum()), int(visible.sum())
            frames.append(
                records.FrameRecord(
                    im_id,
                    records.CameraRecord(K),
                    [
                        records.ObjectRecord(
                            obj_id=categories.index(cat) + 1,
                            cam_from_obj=cam_from_obj,
                            info=records.GTInfo(
                                bbox_obj=_bbox(full),
                                bbox_visib=_bbox(visible),
                                px_count_all=n_all,
                                px_count_valid=n_all,
                                px_count_visib=n_vis,
                                visib_fract=n_vis / max(n_all, 1),
                            ),
                            c2f=records.C2FInfo(
                                category=cat,
                                instance=names[cat],
                                role="target",
                                viewpoint=vp,
                                occ_ratio=1.0 - n_vis / max(n_all, 1),
                                trunc_ratio=0.0,
                                seed=int(seed),
                            ),
                        )
                    ],
                )
            )
        records.write_scene_labels(scene, frames)
    return root


_bbox = records.bbox_of_mask
