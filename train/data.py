"""Training samples over posecore datasets: index, on-the-fly augmentation, labels, batching.

A sample is one labelled object of one image. Per sample, all in the training canvas (H, W):

* image: the RGB image fitted into the canvas (resized to fit, the rest padded), then
  augmented: with `augment.object_size`, the target first brought to that apparent size (the
  longer side of its projected cuboid's box, in canvas pixels); scale augmentation with
  texture padding (docs/method.md section 3: content scaled by
  1 / s about the object, distance d' = d s), random 2D translation, horizontal flip (the
  mirrored pose of posecore.imageops.hflip: projecting the cuboid with it is the vertex
  re-indexing by the mirror map); with `augment.crop_size`, the window of that size around
  the target (`_crop`: what the network sees; validation keeps the whole canvas); then, each
  with its own probability (all off by default):
  background replacement (every pixel outside the visible masks of all labelled objects
  from a random photo / texture, posecore.imageops.replace_background), random erasing
  (rectangles of noise or texture over the object, removed from its visible mask:
  posecore.imageops.erase_boxes); colour jitter; then grayscale, Gaussian blur, Gaussian
  sensor noise and a JPEG round trip (`photometric`). All through posecore.imageops or pure
  functions here, which keep K, the poses and the full masks exact.
* the category's cuboid vertices projected with the final pose: pixel (u, v) of every vertex
  and which are visible: exact z-buffer against the cuboid itself (posecore.diff), inside the
  image (every test per vertex, no any/all confusion), and on the object's visible mask
  (dilated by data.mask_margin_px) where the dataset has one.
* background pixels: centres of stride-8 cells that no same-category object covers (cuboid
  silhouette or full mask, dilated by one cell), data.background_samples of them; then
  data.occluder_samples more from the cells wholly covered by what occludes the target
  (`occluder_cells`: inside its full mask, outside every visible mask), none by default.

Randomness: every sample carries its own seed (`SampleKey.seed`), drawn by `StepSampler` from
(config seed, step, micro-batch, rank), so a sample is reproducible alone, the data order
depends only on the step (resume continues it exactly) and not on the worker that loads it.
Background replacement, erasing and the photometric ops each draw from their own stream,
jumped off the sample's generator at the start of each attempt without consuming it
(`_side_streams`): switching them on or off changes nothing else of a sample (its geometry,
vertex labels and background pixels are the same), and with all of them off (the default)
samples are exactly those of before they existed.
A sample that cannot be read (missing or corrupt file) is skipped with a warning and replaced
by another drawn from the same seed; so is one with too few visible vertices (no warning).

The index of usable objects and the step sampler are in `train.index`, the pixel-value ops
in `train.photometric`.
"""

from __future__ import annotations

import math
import warnings
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from posecore import imageops, records
from posecore.diff import Fragments, rasterize, transform_points, vertex_visibility
from posecore.imageops import LabelledImage
from posecore.textures import TextureSource, procedural_texture
from train.backbones import FEATURE_STRIDE
from train.config import AugmentConfig, DataConfig
from train.decoded_cache import DecodedCache
from train.index import DataError, ObjectRef, SampleKey, TrainIndex, category_of
from train.photometric import color_jitter, photometric

__all__ = ["ObjectSampleDataset", "collate", "make_loader", "make_texture_source"]


#: object_size never rescales a sample by more than this factor either way
OBJECT_SIZE_LIMIT = 4.0


class SampleError(Exception):
    """One sample cannot be made (unreadable file, malformed label): it is skipped."""


# --------------------------------------------------------------------------- dataset


def make_texture_source(spec: str) -> TextureSource:
    """augment.textures -> a TextureSource: "" or "builtin" = posecore's offline set (photos
    shipped with scikit-image + procedural), "procedural" = procedural textures only (no photo
    decoding: fast start, for tests), anything else = a folder of images (e.g. DTD)."""
    # Caches that hold a whole built-in set: a miss decodes a photo (tens of ms).
    if spec in ("", "builtin"):
        return TextureSource.builtin(cache_size=64)
    if spec == "procedural":
        entries = [(f"procedural:{i}", partial(procedural_texture, i)) for i in range(24)]
        return TextureSource(entries, description="procedural textures", cache_size=24)
    return TextureSource.from_path(spec, cache_size=64)


class ObjectSampleDataset(Dataset):
    """Map-style dataset over `SampleKey`s of one part ("train" or "val") of a TrainIndex.

    Args:
        index: the TrainIndex.
        part: "train" or "val" (which object list of each source the keys index).
        data, augment: the configs; augmentation is applied only when `train_mode`.
        geometry: {category: (vertices (V, 3) float64, faces (F, 3) int64)} of the neural
            meshes (the bank's, so that labels index exactly its vertices).
        categories: category order; a sample's `category` is its index in it.
        train_mode: augment (train) or only fit the canvas (validation).
    """

    def __init__(
        self,
        index: TrainIndex,
        part: str,
        data: DataConfig,
        augment: AugmentConfig,
        geometry: dict[str, tuple[np.ndarray, np.ndarray]],
        categories: list[str],
        train_mode: bool,
    ) -> None:
        if part not in ("train", "val"):
            raise ValueError(f"part: expected 'train' or 'val', got {part!r}")
        self.index, self.part = index, part
        self.data, self.aug = data, augment
        self.geometry = {
            c: (torch.as_tensor(v, dtype=torch.float64), torch.as_tensor(f, dtype=torch.long))
            for c, (v, f) in geometry.items()
        }
        self.categories = list(categories)
        self.train_mode = train_mode
        augment.validate()  # values set by flags after construction
        if train_mode and augment.background_p > 0:
            spec = augment.backgrounds
            if spec not in ("", "builtin", "procedural") and not Path(spec).is_dir():
                raise DataError(f"augment.backgrounds: {spec} is not a folder of images")
        self._textures: TextureSource | None = None  # built lazily in each worker process
        self._backgrounds: TextureSource | None = None
        self._bad: set[tuple[int, int]] = set()
        self._scenes: dict[str, dict[int, records.FrameRecord]] = {}
        # Decoded images and masks (each process its own: the dataset is pickled empty).
        self._decoded = DecodedCache(int(data.decoded_cache_mb) * 2**20)

    def refs(self, source: int) -> list[ObjectRef]:
        s = self.index.sources[source]
        return s.train if self.part == "train" else s.val

    def __len__(self) -> int:
        return sum(len(self.refs(i)) for i in range(len(self.index.sources)))

    @property
    def textures(self) -> TextureSource:
        if self._textures is None:
            self._textures = make_texture_source(self.aug.textures)
        return self._textures

    @property
    def backgrounds(self) -> TextureSource:
        """augment.backgrounds' source (the padding textures' own object when the same)."""
        if self._backgrounds is None:
            same = self.aug.backgrounds == self.aug.textures
            self._backgrounds = self.textures if same else make_texture_source(self.aug.backgrounds)
        return self._backgrounds

    # ------------------------------------------------------------------ loading

    def _frame(self, scene: str, im_id: int) -> records.FrameRecord:
        """A frame's labels; each process keeps the last few scenes' parsed labels (a scene
        of hundreds of images is parsed once, not once per sample)."""
        frames = self._scenes.pop(scene, None)
        if frames is None:
            frames = {f.im_id: f for f in records.read_scene_labels(scene)}
        self._scenes[scene] = frames  # most recently used last
        while len(self._scenes) > 32:
            self._scenes.pop(next(iter(self._scenes)))
        if im_id not in frames:
            raise records.RecordError(f"{scene}: no labels of image {im_id}")
        return frames[im_id]

    def _load(self, source: int, ref: ObjectRef, foreground: bool = False) -> LabelledImage:
        """The image with the target and the other objects of its category (target first),
        translations in the category cuboid's units; the target's visible mask where the
        dataset has one, every such object's full mask.

        With `foreground`, one more entry (pose None) comes last: as its full mask, the union
        of the visible masks of every labelled object of the image (any category or role; an
        object's full mask where it has no visible one), or None when a labelled object has
        neither: the pixels that background replacement keeps (`_split_foreground`)."""
        src = self.index.sources[source]
        scene = Path(ref.scene)
        try:
            frame = self._frame(ref.scene, ref.im_id)
            rgb = self._decoded.get(
                ("rgb", ref.scene, ref.im_id),
                lambda: records.read_rgb(records.find_rgb(scene, ref.im_id)),
            )
        except (records.RecordError, cv2.error, OSError) as exc:
            raise SampleError(f"{scene} image {ref.im_id}: {exc}") from exc
        H, W = rgb.shape[:2]
        scale = src.scale[ref.category]
        order = [ref.gt_id] + [
            g
            for g, o in enumerate(frame.objects)
            if g != ref.gt_id
            and o.cam_from_obj is not None
            and o.cam_from_obj[2, 3] > 0
            and _safe_category(o, src.info) == ref.category
        ]
        poses, masks, visib = [], [], []
        for g in order:
            T = np.array(frame.objects[g].cam_from_obj, dtype=np.float64)
            T[:3, 3] *= scale
            poses.append(T)
            masks.append(self._mask(records.mask_path(scene, ref.im_id, g), (H, W)))
            visib.append(
                self._mask(records.mask_path(scene, ref.im_id, g, visible=True), (H, W))
                if g == ref.gt_id
                else None
            )
        labels: list[np.ndarray | None] = list(poses)
        if foreground:
            labels.append(None)
            masks.append(self._foreground(scene, ref, frame, (H, W), visib[0], masks[0]))
            visib.append(None)
        return LabelledImage(rgb, frame.camera.K, labels, masks, visib)

    def _mask(self, path: Path, shape: tuple[int, int]) -> np.ndarray | None:
        """The mask at `path` (None where there is no such file), decoded once per process."""
        return self._decoded.get(
            ("mask", str(path), shape), lambda: _read_optional_mask(path, shape)
        )

    def _foreground(
        self,
        scene: Path,
        ref: ObjectRef,
        frame: records.FrameRecord,
        shape: tuple[int, int],
        target_visib: np.ndarray | None,
        target_full: np.ndarray | None,
    ) -> np.ndarray | None:
        """Union of every labelled object's visible mask (full mask where none), or None."""
        out = np.zeros(shape, bool)
        for g, o in enumerate(frame.objects):
            if o.cam_from_obj is None:
                continue
            if g == ref.gt_id:
                m = target_visib if target_visib is not None else target_full
            else:
                m = self._mask(records.mask_path(scene, ref.im_id, g, visible=True), shape)
                if m is None:
                    m = self._mask(records.mask_path(scene, ref.im_id, g), shape)
            if m is None:
                return None
            out |= m
        return out

    def _fit_canvas(self, img: LabelledImage, rng: np.random.Generator | None) -> LabelledImage:
        """Resize to fit the canvas keeping the aspect ratio, pad the rest (centred; with a
        texture when augmenting, black otherwise)."""
        H, W = self.data.image_size
        s = min(W / img.width, H / img.height)
        w, h = max(1, round(img.width * s)), max(1, round(img.height * s))
        if (w, h) != (img.width, img.height):
            img = imageops.resize(img, w, h)
        if (w, h) != (W, H):
            left, top = (W - w) // 2, (H - h) // 2
            fill = self.textures.sample(rng, H, W) if rng is not None else None
            img = imageops.pad(img, left, top, W - w - left, H - h - top, fill=fill)
        return img

    def _augment(
        self,
        img: LabelledImage,
        rng: np.random.Generator,
        side: tuple[np.random.Generator, ...] | None = None,
        foreground: bool = False,
        category: str | None = None,
    ) -> LabelledImage:
        """Geometry (scale, translation, flip) and colour jitter from `rng`; background
        replacement when `foreground` (the image carries `_load`'s foreground entry last; it
        is removed here), random erasing and the photometric ops from the `side` streams
        (`_side_streams`: background, erasing, photometric), the crop from its own stream.
        Order: geometry, crop, background, erasing, colour jitter, photometric. category: the
        target's, for `object_size`."""
        a = self.aug
        H, W = img.height, img.width
        lo, hi = a.scale_range
        s = 1.0
        if a.object_size > 0 and category is not None:
            # normalise the target's apparent size first (NeMo's one distance per object),
            # within OBJECT_SIZE_LIMIT either way so that a tiny object is not blown up to mush
            s = self._distance_factor(img, category, a.object_size)
        if hi > lo and rng.uniform() < a.scale_p:
            s *= float(np.exp(rng.uniform(math.log(lo), math.log(hi))))
        if s != 1.0 or a.center:
            # Scale about the target's origin pixel (d' = d s); with `center` also move it to
            # the canvas centre (object-centred training images, as the reference's).
            src = imageops.origin_pixel(img.cam_from_obj[0], img.K)
            dst = np.array([(W - 1) / 2.0, (H - 1) / 2.0]) if a.center else src
            img = imageops.scale_translate(img, s, src, dst, self.textures.sample(rng, H, W))
        if a.translate > 0:
            img = imageops.random_translate(
                img, rng, self.textures.sample(rng, H, W), max_shift=a.translate
            )
        if rng.uniform() < a.hflip_p:
            img = imageops.hflip(img)
        if a.crop_size and side is not None:
            img = self._crop(img, side[3])
            H, W = img.height, img.width
        if foreground and side is not None:
            img, keep = _split_foreground(img)
            if keep is not None:
                # Keep what the carried union says and every mask the image still has: the
                # target's visible pixels are kept whatever the resampling did.
                bg = self.backgrounds.sample(side[0], H, W)
                img = imageops.replace_background(img, bg, keep=keep)
        if side is not None and a.erase_p > 0 and side[1].uniform() < a.erase_p:
            img = self._erase(img, side[1])
        rgb = color_jitter(img.rgb, rng, a.brightness, a.contrast, a.saturation, a.hue)
        if side is not None:
            rgb = photometric(rgb, side[2], a)
        return LabelledImage(rgb, img.K, img.cam_from_obj, img.masks, img.masks_visib)

    def _crop(self, img: LabelledImage, rng: np.random.Generator) -> LabelledImage:
        """The augment.crop_size (h, w) window around the target (object 0): centred on its
        full mask's box (its visible mask's where it has no full mask, its origin pixel where
        neither has a pixel), moved by up to crop_jitter x (w, h); outside the canvas filled
        with a texture. Everything drawn from `rng` (the crop's own stream)."""
        h, w = (int(x) for x in self.aug.crop_size)
        box = _target_box(img)
        if box is not None:
            bx, by, bw, bh = box
            centre = (bx + (bw - 1) / 2.0, by + (bh - 1) / 2.0)
        else:
            centre = tuple(imageops.origin_pixel(img.cam_from_obj[0], img.K))
        j = self.aug.crop_jitter
        cx = centre[0] + rng.uniform(-j, j) * w
        cy = centre[1] + rng.uniform(-j, j) * h
        x0, y0 = int(round(cx - (w - 1) / 2.0)), int(round(cy - (h - 1) / 2.0))
        inside = x0 >= 0 and y0 >= 0 and x0 + w <= img.width and y0 + h <= img.height
        fill = None if inside else self.textures.sample(rng, h, w)  # drawn only when needed
        return imageops.crop(img, x0, y0, w, h, fill=fill)

    def _distance_factor(self, img: LabelledImage, category: str, size: float) -> float:
        """The distance factor s (imageops.scale_translate about the target's origin pixel:
        t -> s t, R kept) at which the target's projected cuboid box is `size` pixels on its
        longer side; clipped to [1 / OBJECT_SIZE_LIMIT, OBJECT_SIZE_LIMIT]. The box shrinks
        almost as 1 / s; three fixed-point steps s <- s x box(s) / size take up the
        perspective's share (a near object's box grows faster than 1 / distance)."""
        verts = self.geometry[category][0].numpy()
        R, t = img.cam_from_obj[0][:3, :3], img.cam_from_obj[0][:3, 3]
        fxy, cxy = np.diag(img.K)[:2], img.K[:2, 2]
        lo, hi = 1 / OBJECT_SIZE_LIMIT, OBJECT_SIZE_LIMIT

        def box(s: float) -> float:
            pc = verts @ R.T + s * t
            uv = pc[:, :2] / np.maximum(pc[:, 2:3], 1e-6) * fxy + cxy
            return float(max(np.ptp(uv[:, 0]), np.ptp(uv[:, 1]), 1e-3))

        s = 1.0
        for _ in range(3):
            s = float(np.clip(s * box(s) / size, lo, hi))
        return s

    def _erase(self, img: LabelledImage, rng: np.random.Generator) -> LabelledImage:
        """Random erasing over the target: 1..erase_count rectangles (`imageops.random_boxes`
        in the target's box), each filled with uniform noise or a texture patch (even odds),
        and removed from the target's visible mask (made all True first if it had none)."""
        a = self.aug
        H, W = img.height, img.width
        visib = img.masks_visib[0] if img.masks_visib else None
        ref_box = _target_box(img)
        n = int(rng.integers(1, a.erase_count + 1))
        boxes = imageops.random_boxes(rng, H, W, n, a.erase_area, within=ref_box)
        fills = []
        for _x, _y, w, h in boxes:
            if rng.uniform() < 0.5:
                fills.append(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
            else:
                fills.append(self.textures.sample(rng, h, w))
        if visib is None:
            vis: list[np.ndarray | None] = list(img.masks_visib or [None] * img.n_objects)
            vis[0] = np.ones((H, W), bool)
            img = LabelledImage(img.rgb, img.K, img.cam_from_obj, img.masks, vis)
        return imageops.erase_boxes(img, boxes, fills)

    # ------------------------------------------------------------------ labels

    def _labels(self, img: LabelledImage, category: str, rng: np.random.Generator) -> dict | None:
        """Vertex pixels / visibility and background pixels; None when too few vertices."""
        verts, faces = self.geometry[category]
        H, W = img.height, img.width
        K = torch.as_tensor(img.K)
        T = torch.as_tensor(np.stack(img.cam_from_obj))  # (n, 4, 4), target first
        if bool((T[:, 2, 3] <= 0).any()):
            return None
        vc = transform_points(T[:, :3, :3], T[:, :3, 3], verts)  # (n, V, 3)
        frag = rasterize(vc, faces, K, (H, W), cull_backfaces=True)
        target = Fragments(frag.pix_to_face[:1], frag.zbuf[:1], frag.bary[:1], frag.faces)
        vis = vertex_visibility(vc[:1], faces, K, (H, W), fragments=target)[0].numpy()  # (V,)
        uv = (vc[0] @ K.T)[:, :2] / vc[0, :, 2:3]
        uv = uv.numpy()
        target_visib = img.masks_visib[0] if img.masks_visib else None
        if target_visib is not None:
            m = target_visib
            r = int(self.data.mask_margin_px)
            if r > 0:
                m = cv2.dilate(
                    m.astype(np.uint8),
                    cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)),
                ).astype(bool)
            pu = np.clip(np.round(uv[:, 0]).astype(np.int64), 0, W - 1)
            pv = np.clip(np.round(uv[:, 1]).astype(np.int64), 0, H - 1)
            vis &= m[pv, pu]
        if int(vis.sum()) < self.data.min_visible_vertices:
            return None
        # Background: stride-8 cells free of every same-category object, dilated by a cell.
        blocked = frag.mask.any(0).numpy()
        for m in img.masks or []:
            if m is not None:
                blocked |= m
        s = FEATURE_STRIDE
        cells = blocked.reshape(H // s, s, W // s, s).any(axis=(1, 3)).astype(np.uint8)
        cells = cv2.dilate(cells, np.ones((3, 3), np.uint8)).astype(bool)
        free = np.flatnonzero(~cells)
        n_bg = self.data.background_samples
        pick = rng.choice(free, size=min(n_bg, free.size), replace=False) if free.size else free
        n_occ = self.data.occluder_samples
        bg_uv = np.zeros((n_bg + n_occ, 2), np.float32)
        bg_valid = np.zeros(n_bg + n_occ, bool)
        gw = W // s
        bg_uv[: pick.size, 0] = (pick % gw) * s + (s - 1) / 2.0  # cell centre, pixel units
        bg_uv[: pick.size, 1] = (pick // gw) * s + (s - 1) / 2.0
        bg_valid[: pick.size] = True
        if n_occ:
            # Drawn last, so that with occluder_samples 0 every other draw is as before.
            occ = np.flatnonzero(occluder_cells(img, s))
            pick = rng.choice(occ, size=min(n_occ, occ.size), replace=False) if occ.size else occ
            rows = slice(n_bg, n_bg + pick.size)
            bg_uv[rows, 0] = (pick % gw) * s + (s - 1) / 2.0
            bg_uv[rows, 1] = (pick // gw) * s + (s - 1) / 2.0
            bg_valid[rows] = True
        return {
            "uv": torch.from_numpy(uv.astype(np.float32)),
            "visible": torch.from_numpy(vis),
            "bg_uv": torch.from_numpy(bg_uv),
            "bg_valid": torch.from_numpy(bg_valid),
        }

    # ------------------------------------------------------------------ one sample

    def __getitem__(self, key: SampleKey) -> dict:
        rng = np.random.default_rng(key.seed)
        source, index = key.source, key.index
        for _attempt in range(self.data.max_resample + 1):
            ref = self.refs(source)[index]
            if (source, index) not in self._bad:
                side = _side_streams(rng) if self.train_mode and _side_ops(self.aug) else None
                p_bg = self.aug.background_p
                foreground = side is not None and p_bg > 0 and bool(side[0].uniform() < p_bg)
                try:
                    img = self._load(source, ref, foreground)
                except SampleError as exc:
                    self._bad.add((source, index))
                    warnings.warn(f"skipping a bad sample: {exc}", stacklevel=2)
                else:
                    img = self._fit_canvas(img, rng if self.train_mode else None)
                    if self.train_mode:
                        img = self._augment(img, rng, side, foreground, ref.category)
                    labels = self._labels(img, ref.category, rng)
                    if labels is not None:
                        return {
                            "image": torch.from_numpy(np.ascontiguousarray(img.rgb)).permute(
                                2, 0, 1
                            ),
                            "category": self.categories.index(ref.category),
                            "K": torch.from_numpy(img.K.copy()),
                            "cam_from_obj": torch.from_numpy(img.cam_from_obj[0].copy()),
                            **labels,
                        }
                    if not self.train_mode:
                        break  # validation samples are fixed: no redraw
            if self.train_mode:
                # Redraw the image unless it was the only problem-free one; retry augmentation.
                index = int(rng.integers(0, len(self.refs(source))))
        if not self.train_mode:
            return {}
        raise DataError(
            f"no usable sample after {self.data.max_resample + 1} attempts from "
            f"{self.index.sources[source].path} (files unreadable, or objects not visible)"
        )


def occluder_cells(img: LabelledImage, stride: int = FEATURE_STRIDE) -> np.ndarray:
    """(H / stride, W / stride) bool: the feature cells whose every pixel lies inside the
    target's (object 0's) full mask, outside its visible mask and outside the full masks of
    the other objects of its category (objects with a pose): what covers the target that is
    not the category itself (an occluder in front of it, or an erased rectangle). All False
    where the target has no full or no visible mask.

    Why these are sampled as background (data.occluder_samples): at test time the occluder's
    pixels lie inside the target's rendered silhouette, where the fine stage compares them
    with the vertex features and the clutter model; the ordinary background cells keep away
    from every silhouette, so without these no occluder over an object is ever a negative.
    """
    H, W = img.height, img.width
    shape = (H // stride, stride, W // stride, stride)
    masks, visib = img.masks or [], img.masks_visib or []
    if not masks or masks[0] is None or not visib or visib[0] is None:
        return np.zeros(shape[::2], bool)
    covered = masks[0] & ~visib[0]
    for m, pose in zip(masks[1:], img.cam_from_obj[1:], strict=True):
        if m is not None and pose is not None:
            covered &= ~m
    return covered.reshape(shape).all(axis=(1, 3))


def _target_box(img: LabelledImage) -> tuple[int, int, int, int] | None:
    """(x0, y0, width, height) in pixels of the target's (object 0's) full mask, else of its
    visible mask, where that mask has a pixel; None otherwise."""
    for masks in (img.masks, img.masks_visib):
        m = masks[0] if masks else None
        if m is not None and m.any():
            ys, xs = np.nonzero(m)
            x0, y0 = int(xs.min()), int(ys.min())
            return x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1
    return None


def _side_ops(a: AugmentConfig) -> bool:
    """Whether any op that draws from the side streams is on."""
    probs = (a.background_p, a.erase_p, a.grayscale_p, a.blur_p, a.noise_p, a.jpeg_p)
    return any(p > 0 for p in probs) or bool(a.crop_size)


def _side_streams(rng: np.random.Generator) -> tuple[np.random.Generator, ...]:
    """(background, erasing, photometric, crop) generators: `rng`'s bit generator jumped by 1,
    2, 3 and 4 x 2^128 draws (PCG64.jumped), independent of each other and of `rng`, which is
    left untouched; deterministic functions of `rng`'s state."""
    bits: Any = rng.bit_generator  # PCG64 for default_rng; jumped() is not on BitGenerator
    return tuple(np.random.Generator(bits.jumped(k)) for k in (1, 2, 3, 4))


def _split_foreground(img: LabelledImage) -> tuple[LabelledImage, np.ndarray | None]:
    """`_load`'s last entry (the foreground union, pose None) off the image: (the image
    without it, its mask or None)."""
    n = img.n_objects - 1
    keep = img.masks[n] if img.masks is not None else None
    return (
        LabelledImage(
            img.rgb,
            img.K,
            img.cam_from_obj[:n],
            img.masks[:n] if img.masks is not None else None,
            img.masks_visib[:n] if img.masks_visib is not None else None,
        ),
        keep,
    )


def _safe_category(obj: records.ObjectRecord, info: records.DatasetInfo) -> str | None:
    try:
        return category_of(obj, info)
    except records.RecordError:
        return None


def _read_optional_mask(path: Path, shape: tuple[int, int]) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        return records.read_mask(path, shape)
    except records.RecordError as exc:
        raise SampleError(str(exc)) from exc


# --------------------------------------------------------------------------- batching


def collate(samples: list[dict]) -> dict[str, torch.Tensor]:
    """Stack samples; per-vertex tensors are padded to the largest category's V.

    Returns: image (B, 3, H, W) uint8, category (B,) int64, K (B, 3, 3) float64, cam_from_obj
    (B, 4, 4) float64, uv (B, Vmax, 2) float32 pixels, visible (B, Vmax) bool (False in the
    padding), bg_uv (B, S, 2) float32, bg_valid (B, S) bool. Empty samples (a validation
    object no longer visible) are dropped; samples without "image" (train.feature_cache's
    labels) give a batch without it.
    """
    samples = [s for s in samples if s]
    if not samples:
        return {}
    Vmax = max(s["uv"].shape[0] for s in samples)
    B = len(samples)
    uv = torch.zeros(B, Vmax, 2)
    visible = torch.zeros(B, Vmax, dtype=torch.bool)
    for i, s in enumerate(samples):
        V = s["uv"].shape[0]
        uv[i, :V] = s["uv"]
        visible[i, :V] = s["visible"]
    images = {"image": torch.stack([s["image"] for s in samples])} if "image" in samples[0] else {}
    return {
        **images,
        "category": torch.tensor([s["category"] for s in samples], dtype=torch.long),
        "K": torch.stack([s["K"] for s in samples]),
        "cam_from_obj": torch.stack([s["cam_from_obj"] for s in samples]),
        "uv": uv,
        "visible": visible,
        "bg_uv": torch.stack([s["bg_uv"] for s in samples]),
        "bg_valid": torch.stack([s["bg_valid"] for s in samples]),
    }


def network_images(images: torch.Tensor, device: torch.device) -> torch.Tensor:
    """A batch's uint8 RGB (B, 3, H, W) as the network takes it before `normalize`: float in
    [0, 1] on `device`, channels_last (EfficientNet-Lite0's forward pass takes 0.78x the CPU
    time in it)."""
    x = images.to(device, non_blocking=True).float() / 255.0
    return x.contiguous(memory_format=torch.channels_last)


def _worker_init(_worker_id: int) -> None:
    # One thread per loader process: the training process owns the cores.
    torch.set_num_threads(1)
    cv2.setNumThreads(1)


def make_loader(
    dataset: ObjectSampleDataset, batches, workers: int, pin_memory: bool = False
) -> DataLoader:
    """A DataLoader over `batches` (a StepSampler or a list of SampleKey lists), in order;
    pin_memory: batches in page-locked memory (for asynchronous copies to a GPU)."""
    return DataLoader(
        dataset,
        batch_sampler=batches,
        num_workers=int(workers),
        collate_fn=collate,
        pin_memory=bool(pin_memory),
        worker_init_fn=_worker_init if workers > 0 else None,
        persistent_workers=False,
        prefetch_factor=2 if workers > 0 else None,
    )
