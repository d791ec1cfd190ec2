"""Tiny box datasets for the `c2f augment` / `c2f occlude` / `c2f check` tests, written with
posecore.records.

Masks are rendered with the project's rasterizer: a box (the category
cuboid) at known poses; full masks from each box alone, visible masks by z-buffer, depth (on
request) from the same z-buffer. dataset.json declares the files written (`files`), so a valid
box dataset passes `c2f check` and a missing mask or depth file is a defect.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from posecore import cuboid, pascal3d, records
from posecore.diff import rasterize
from posecore.levels import DEFAULT_LEVEL_BINS, level_of
from posecore.records import (
    C2FInfo,
    CameraRecord,
    CategoryInfo,
    DatasetInfo,
    FrameRecord,
    GTInfo,
    ModelInfo,
    ObjectRecord,
)

LOWER = np.array([-0.5, -0.3, -0.25])
UPPER = np.array([0.5, 0.3, 0.25])
WIDTH, HEIGHT = 192, 144
FOCAL = 4800.0
#: The crowd scene's wide-angle camera (about 51 degrees across): objects off the image centre
#: are seen along oblique rays, where approximate image-space labels show their errors.
WIDE_FOCAL = 200.0
MESH = cuboid.make_cuboid(LOWER, UPPER, n_vertices=60)
_FACES = torch.as_tensor(MESH.faces)


def camera_K(width: int = WIDTH, height: int = HEIGHT, focal: float = FOCAL) -> np.ndarray:
    return np.array([[focal, 0.0, width / 2 - 0.3], [0.0, focal, height / 2 + 0.2], [0, 0, 1.0]])


def render_box(T: np.ndarray, K: np.ndarray, height: int, width: int):
    """(mask (H, W) bool, zbuf (H, W) float) of the box at cam_from_obj T."""
    v = MESH.vertices @ T[:3, :3].T + T[:3, 3]
    frags = rasterize(torch.as_tensor(v)[None], _FACES, torch.as_tensor(K), (height, width))
    return frags.mask[0].numpy(), frags.zbuf[0].numpy()


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(int((a | b).sum()), 1))


def _background(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    base = rng.uniform(40, 200, 3)
    yy, xx = np.mgrid[0:height, 0:width]
    ramp = (np.sin(xx / 7.0 + rng.uniform(0, 6)) + np.cos(yy / 5.0))[..., None] * 25
    noise = rng.normal(0, 12, (height, width, 3))
    return np.clip(base + ramp + noise, 0, 255).astype(np.uint8)


def _gt_info(full: np.ndarray, vis: np.ndarray) -> GTInfo:
    def bbox(m):
        ys, xs = np.nonzero(m)
        if xs.size == 0:
            return [-1, -1, -1, -1]
        return [int(xs.min()), int(ys.min()), int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1]

    n_all, n_vis = int(full.sum()), int(vis.sum())
    return GTInfo(bbox(full), bbox(vis), n_all, n_all, n_vis, n_vis / n_all if n_all else 0.0)


def make_box_dataset(
    root: Path,
    n_images: int = 3,
    distance: float = 40.0,
    two_object_image: bool = True,
    seed: int = 0,
    crowd: int = 0,
    with_depth: bool = False,
) -> Path:
    """Write a dataset: split "train", scene 0 with `n_images` one-box images, (optional)
    scene 1 with one image of two boxes, the nearer one partly hiding the other, and (with
    `crowd` > 0) the next scene with one wide-angle image (focal WIDE_FOCAL) of `crowd` boxes
    spread around the image centre at distances 5, 6.2, 7.4, ... (some partly hidden).

    Every image has rgb/, mask/ and mask_visib/ files for every box, and depth/ with
    `with_depth`; dataset.json declares them. Returns `root`.
    """
    rng = np.random.default_rng(seed)
    K = camera_K()
    files = records.IMAGE_FILES if with_depth else records.RGB_AND_MASKS
    records.write_dataset_info(
        root,
        DatasetInfo(
            name="boxes",
            categories={"box": CategoryInfo(LOWER.tolist(), UPPER.tolist())},
            models={1: ModelInfo("box", "box_0")},
            generator={"name": "test fixture"},
            files=files,
        ),
    )
    records.write_model(root, 1, MESH.vertices, MESH.faces)
    records.write_models_info(root, {1: records.model_info_from_vertices(MESH.vertices)})

    def pose(px: float, py: float, d: float, K: np.ndarray = K) -> np.ndarray:
        vp = pascal3d.Viewpoint(
            azimuth=rng.uniform(0, 2 * math.pi),
            elevation=rng.uniform(-0.2, 0.6),
            theta=rng.uniform(-0.2, 0.2),
            distance=d,
            px=px,
            py=py,
            focal=float(K[0, 0]),
        )
        return pascal3d.to_cam_from_obj(vp, K)

    centre = (WIDTH / 2, HEIGHT / 2)
    # Per scene, per image: (K, poses).
    scenes = [
        [
            (
                K,
                [pose(centre[0] + rng.uniform(-12, 12), centre[1] + rng.uniform(-8, 8), distance)],
            )
            for _ in range(n_images)
        ]
    ]
    if two_object_image:
        near = pose(centre[0] - 18, centre[1], distance)
        far = pose(centre[0] + 18, centre[1] + 6, 1.2 * distance)
        scenes.append([(K, [near, far])])
    if crowd > 0:
        wide = camera_K(focal=WIDE_FOCAL)
        phase = rng.uniform(0, 2 * math.pi)
        poses = []
        for i in range(crowd):
            a = phase + 2 * math.pi * i / crowd
            r = 0.0 if i == 0 else 1.0  # the first at the centre, the others around it
            px, py = centre[0] + r * 55 * math.cos(a), centre[1] + r * 38 * math.sin(a)
            poses.append(pose(px, py, 5.0 + 1.2 * i, wide))
        scenes.append([(wide, poses)])
    for scene_id, images in enumerate(scenes):
        sdir = records.scene_dir(root, "train", scene_id)
        frames = []
        for im_id, (K, poses) in enumerate(images):
            rgb = _background(rng, HEIGHT, WIDTH)
            renders = [render_box(T, K, HEIGHT, WIDTH) for T in poses]
            depth = np.stack([np.where(m, z, np.inf) for m, z in renders])
            front = np.argmin(depth, axis=0)
            if with_depth:
                nearest = depth.min(axis=0)
                z = np.where(np.isfinite(nearest), nearest, 0.0)
                records.write_depth(records.depth_path(sdir, im_id), z)
            objs = []
            for gt_id, (T, (full, _)) in enumerate(zip(poses, renders, strict=True)):
                vis = full & (front == gt_id)
                colour = rng.uniform(30, 255, 3)
                shade = np.linspace(0.6, 1.0, WIDTH)[None, :, None]
                rgb = np.where(vis[..., None], np.clip(colour * shade, 0, 255), rgb)
                records.write_mask(records.mask_path(sdir, im_id, gt_id), full)
                records.write_mask(records.mask_path(sdir, im_id, gt_id, visible=True), vis)
                occ = 1.0 - vis.sum() / full.sum()
                c2f = C2FInfo(
                    category="box",
                    instance="box_0",
                    viewpoint=pascal3d.from_cam_from_obj(T, K),
                    occ_ratio=float(occ),
                    trunc_ratio=0.0,
                    level=level_of(float(occ), DEFAULT_LEVEL_BINS),
                    seed=int(rng.integers(1 << 30)),
                )
                objs.append(ObjectRecord(1, T, _gt_info(full, vis), c2f))
            records.write_rgb(records.rgb_path(sdir, im_id), rgb.astype(np.uint8))
            frames.append(FrameRecord(im_id, CameraRecord(K.copy()), objs))
        records.write_scene_labels(sdir, frames)
    return root
