"""Training samples over posecore datasets: index, on-the-fly augmentation, labels, batching.

A sample is one labelled object of one image. Per sample, all in the training canvas (H, W):

* image: the RGB image fitted into the canvas (resized to fit, the rest padded), then
  augmented: with `augment.object_size`, the target first brought to that apparent size (the
  longer side of its projected cuboid's box, in canvas pixels); scale augmentation with
  texture padding (docs/method.md section 3: content scaled by
  1 / s about the object, distance d' = d s), random 2D translation, horizontal flip (the
  mirrored pose of posecore.imageops.hflip: projecting the cuboid with it is the vertex
  re-indexing by the mirror map); then, each with its own probability (all off by default):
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
  silhouette or full mask, dilated by one cell), data.background_samples of them.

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
"""

from __future__ import annotations

import math
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from posecore import imageops, records
from posecore.diff import Fragments, rasterize, transform_points, vertex_visibility
from posecore.imageops import LabelledImage
from posecore.textures import TextureSource, procedural_texture
from train.backbones import FEATURE_STRIDE
from train.config import AugmentConfig, DataConfig

__all__ = [
    "DataError",
    "ObjectRef",
    "SampleKey",
    "SourceIndex",
    "StepSampler",
    "TrainIndex",
    "ObjectSampleDataset",
    "build_index",
    "collate",
    "add_noise",
    "blur",
    "color_jitter",
    "grayscale",
    "jpeg_roundtrip",
    "make_loader",
    "make_texture_source",
    "photometric",
    "validation_keys",
]


#: object_size never rescales a sample by more than this factor either way
OBJECT_SIZE_LIMIT = 4.0


class DataError(ValueError):
    """The training data cannot be used (no dataset, no labelled object, ...)."""


class SampleError(Exception):
    """One sample cannot be made (unreadable file, malformed label): it is skipped."""


@dataclass(frozen=True)
class ObjectRef:
    """One labelled object: scene folder, image id, index in scene_gt (gt_id), category."""

    scene: str
    im_id: int
    gt_id: int
    category: str


@dataclass
class SourceIndex:
    """One dataset folder's usable objects.

    Attributes:
        scale: factor from this dataset's length unit to the category cuboid's (the first
            dataset that defines the category); poses' translations are multiplied by it.
    """

    name: str
    path: Path
    weight: float
    info: records.DatasetInfo
    train: list[ObjectRef] = field(default_factory=list)
    val: list[ObjectRef] = field(default_factory=list)
    scale: dict[str, float] = field(default_factory=dict)


@dataclass
class TrainIndex:
    """All sources and the cuboid (lower (3,), upper (3,)) of every trained category."""

    sources: list[SourceIndex]
    cuboids: dict[str, tuple[list[float], list[float]]]
    length_unit: str

    @property
    def categories(self) -> list[str]:
        return sorted(self.cuboids)


@dataclass(frozen=True)
class SampleKey:
    """What a DataLoader asks the dataset for: object `index` of source `source` (of the
    dataset's part, train or val), made with generator seed `seed`."""

    source: int
    index: int
    seed: int


# --------------------------------------------------------------------------- index


def _category_of(obj: records.ObjectRecord, info: records.DatasetInfo) -> str:
    if obj.c2f is not None and obj.c2f.category:
        return obj.c2f.category
    return info.category_of(obj.obj_id)


def _held_out(seed: int, scene: str, im_id: int, share: float) -> bool:
    """Deterministic per-image hold-out draw (an image is wholly train or wholly val)."""
    h = zlib.crc32(f"{seed}:{scene}:{im_id}".encode())
    return h / 2**32 < share


def _scan_split(
    src: SourceIndex, split: str, wanted: set[str] | None, roles: list[str]
) -> list[ObjectRef]:
    refs: list[ObjectRef] = []
    try:
        scenes = records.list_scenes(src.path, split)
    except records.RecordError:
        return refs
    for scene in scenes:
        try:
            frames = records.read_scene_labels(scene)
        except records.RecordError as exc:
            warnings.warn(f"skipping scene {scene}: {exc}", stacklevel=3)
            continue
        for fr in frames:
            for gt_id, obj in enumerate(fr.objects):
                if obj.cam_from_obj is None or obj.cam_from_obj[2, 3] <= 0:
                    continue
                role = obj.c2f.role if obj.c2f is not None else "target"
                if role not in roles:
                    continue
                try:
                    cat = _category_of(obj, src.info)
                except records.RecordError as exc:
                    warnings.warn(f"skipping {scene} im {fr.im_id} gt {gt_id}: {exc}", stacklevel=3)
                    continue
                if cat not in src.info.categories:
                    warnings.warn(
                        f"skipping {scene} im {fr.im_id} gt {gt_id}: category {cat!r} is not "
                        f"in {src.path / 'dataset.json'}",
                        stacklevel=3,
                    )
                    continue
                if wanted is not None and cat not in wanted:
                    continue
                if obj.info is not None and obj.info.px_count_visib == 0:
                    continue
                refs.append(ObjectRef(str(scene), fr.im_id, gt_id, cat))
    return refs


def build_index(cfg: DataConfig, seed: int = 0) -> TrainIndex:
    """Scan every source's train (and val) split for usable objects.

    Raises DataError: no source; a source without dataset.json; a requested category with
    no labelled object in any source; no usable object at all.
    """
    if not cfg.sources:
        raise DataError("data.sources: no dataset given (use --data DIR)")
    sources: list[SourceIndex] = []
    for s in cfg.sources:
        path = Path(s.path)
        if not (path / "dataset.json").is_file():
            raise DataError(f"--data {path}: no dataset.json (not a dataset folder)")
        try:
            info = records.read_dataset_info(path)
        except records.RecordError as exc:
            raise DataError(f"--data {path}: {exc}") from None
        sources.append(SourceIndex(s.name or path.name, path, s.weight, info))
    wanted = set(cfg.categories) if cfg.categories else None
    if wanted:
        for c in sorted(wanted):
            if not any(c in src.info.categories for src in sources):
                raise DataError(
                    f"data.categories: {c!r} is not a category of any dataset "
                    f"({', '.join(str(s.path) for s in sources)})"
                )
    any_val_split = False
    for src in sources:
        src.train = _scan_split(src, cfg.split, wanted, cfg.roles)
        val = _scan_split(src, cfg.val_split, wanted, cfg.roles) if cfg.val_split else []
        if val:
            any_val_split = True
        src.val = val
    if not any_val_split and cfg.val_holdout > 0:
        for src in sources:
            keep = [r for r in src.train if not _held_out(seed, r.scene, r.im_id, cfg.val_holdout)]
            src.val = [r for r in src.train if _held_out(seed, r.scene, r.im_id, cfg.val_holdout)]
            # A tiny dataset keeps at least one training object.
            src.train = keep if keep else src.train
    found: dict[str, int] = {}
    for src in sources:
        for r in src.train:
            found[r.category] = found.get(r.category, 0) + 1
    where = ", ".join(f"{s.path}/{cfg.split}" for s in sources)
    if wanted:
        missing = sorted(c for c in wanted if c not in found)
        if missing:
            raise DataError(
                f"data.categories: no labelled object of {missing} (role in {cfg.roles}) in {where}"
            )
    if not found:
        raise DataError(f"no labelled object (role in {cfg.roles}) to train on in {where}")
    # Canonical cuboid per category: the first source (in --data order) that has objects of it.
    cuboids: dict[str, tuple[list[float], list[float]]] = {}
    unit = ""
    for src in sources:
        cats = {r.category for r in src.train}
        for cat in sorted(cats):
            ci = src.info.categories[cat]
            if cat not in cuboids:
                cuboids[cat] = (list(ci.cuboid_lower), list(ci.cuboid_upper))
                unit = unit or src.info.length_unit
                src.scale[cat] = 1.0
                continue
            ref = np.subtract(cuboids[cat][1], cuboids[cat][0])
            ext = np.subtract(ci.cuboid_upper, ci.cuboid_lower)
            ratio = ref / ext
            scale = float(np.exp(np.log(ratio).mean()))
            if np.abs(ratio / scale - 1).max() > 0.05:
                warnings.warn(
                    f"{src.path}: the {cat!r} cuboid {ext.round(3).tolist()} is not a uniform "
                    f"scaling of the first dataset's {ref.round(3).tolist()}; using scale "
                    f"{scale:.4g}",
                    stacklevel=2,
                )
            src.scale[cat] = scale
    # Sources with no object of any trained category get no samples.
    sources = [s for s in sources if s.train]
    return TrainIndex(sources, cuboids, unit)


# --------------------------------------------------------------------------- sampling


class StepSampler(Sampler[list[SampleKey]]):
    """Batches of SampleKeys for optimiser steps [start_step, end_step), `accumulate` batches
    per step, this rank's share. Each batch is drawn from its own generator seeded with
    (seed, step, micro-batch, rank): the order does not depend on where a run was resumed.

    The source of each sample is drawn with the sources' weights; the object uniformly in it.
    """

    def __init__(
        self,
        index: TrainIndex,
        batch_size: int,
        accumulate: int,
        start_step: int,
        end_step: int,
        seed: int,
        rank: int = 0,
    ) -> None:
        self.sizes = np.array([len(s.train) for s in index.sources])
        w = np.array([s.weight for s in index.sources], float)
        self.p = w / w.sum()
        self.batch_size, self.accumulate = int(batch_size), int(accumulate)
        self.start_step, self.end_step = int(start_step), int(end_step)
        self.seed, self.rank = int(seed), int(rank)

    def __len__(self) -> int:
        return max(0, self.end_step - self.start_step) * self.accumulate

    def batch(self, step: int, micro: int) -> list[SampleKey]:
        rng = np.random.default_rng([self.seed, 1, step, micro, self.rank])
        src = rng.choice(len(self.p), size=self.batch_size, p=self.p)
        keys = []
        for s in src:
            idx = int(rng.integers(0, self.sizes[s]))
            keys.append(SampleKey(int(s), idx, int(rng.integers(0, 2**63 - 1))))
        return keys

    def __iter__(self) -> Iterator[list[SampleKey]]:
        for step in range(self.start_step, self.end_step):
            for micro in range(self.accumulate):
                yield self.batch(step, micro)


def validation_keys(index: TrainIndex, max_images: int, seed: int) -> list[SampleKey]:
    """A fixed list of validation samples: up to max_images, spread over the sources in
    proportion to their weights (keys into each source's `val` list)."""
    pool = [(si, i) for si, s in enumerate(index.sources) for i in range(len(s.val))]
    if not pool:
        return []
    rng = np.random.default_rng([seed, 2])
    order = rng.permutation(len(pool))[:max_images]
    return [SampleKey(pool[j][0], pool[j][1], int(seed)) for j in sorted(order)]


# --------------------------------------------------------------------------- augmentation


def color_jitter(
    rgb: np.ndarray,
    rng: np.random.Generator,
    brightness: float,
    contrast: float,
    saturation: float,
    hue: float,
) -> np.ndarray:
    """Random brightness, contrast, saturation (factors in [1 - x, 1 + x]) and hue shift (in
    [-x, x] turns), in that order, on RGB uint8 (H, W, 3) -> RGB uint8 (H, W, 3)."""
    img = rgb.astype(np.float32)
    if brightness > 0:
        img *= rng.uniform(1 - brightness, 1 + brightness)
    if contrast > 0:
        grey = (img @ np.array([0.299, 0.587, 0.114], np.float32)).mean()
        img = grey + (img - grey) * rng.uniform(1 - contrast, 1 + contrast)
    if saturation > 0:
        grey = (img @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
        img = grey + (img - grey) * rng.uniform(1 - saturation, 1 + saturation)
    img = np.clip(img, 0, 255)
    if hue > 0:
        hsv = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2HSV_FULL)
        shift = int(round(rng.uniform(-hue, hue) * 256))
        hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + shift) % 256).astype(np.uint8)
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)
    return (img + 0.5).astype(np.uint8)


# Photometric ops: RGB uint8 (H, W, 3) -> RGB uint8 (H, W, 3), same shape; they change pixel
# values only, never the geometry, so K, poses, masks and vertex labels stay exact.


def grayscale(rgb: np.ndarray) -> np.ndarray:
    """Luma Y = 0.299 R + 0.587 G + 0.114 B (OpenCV's, rounded) in all three channels."""
    y = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    return np.repeat(y[:, :, None], 3, axis=2)


def blur(rgb: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of standard deviation `sigma` pixels (> 0; kernel about 6 sigma wide,
    borders reflected), per channel."""
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma: expected a number > 0, got {sigma!r}")
    return cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), sigmaX=float(sigma))


def add_noise(rgb: np.ndarray, rng: np.random.Generator, std: float) -> np.ndarray:
    """Sensor noise: independent Gaussian noise of standard deviation `std` in 0-255 pixel
    units per pixel and channel, rounded and clipped to [0, 255]."""
    if not (math.isfinite(std) and std >= 0):
        raise ValueError(f"std: expected a number >= 0, got {std!r}")
    noise = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(std)
    return np.clip(rgb.astype(np.float32) + noise + 0.5, 0, 255).astype(np.uint8)


def jpeg_roundtrip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """Encode as JPEG at `quality` (1-100, OpenCV's encoder, 4:2:0 chroma) and decode again:
    blocking, ringing and chroma bleeding as in compressed photos. Deterministic."""
    q = int(quality)
    if q != quality or not 1 <= q <= 100:
        raise ValueError(f"quality: expected an integer in [1, 100], got {quality!r}")
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, q])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def photometric(rgb: np.ndarray, rng: np.random.Generator, a: AugmentConfig) -> np.ndarray:
    """The camera-like ops of `a` in the order light meets a sensor: grayscale (grayscale_p),
    blur (blur_p, sigma uniform in blur_sigma), sensor noise (noise_p, std uniform in
    noise_std), JPEG (jpeg_p, quality uniform in jpeg_quality). RGB uint8 (H, W, 3) in and
    out. An op with probability 0 draws nothing from `rng` (defaults keep the stream)."""
    if a.grayscale_p > 0 and rng.uniform() < a.grayscale_p:
        rgb = grayscale(rgb)
    if a.blur_p > 0 and rng.uniform() < a.blur_p:
        rgb = blur(rgb, float(rng.uniform(a.blur_sigma[0], a.blur_sigma[1])))
    if a.noise_p > 0 and rng.uniform() < a.noise_p:
        rgb = add_noise(rgb, rng, float(rng.uniform(a.noise_std[0], a.noise_std[1])))
    if a.jpeg_p > 0 and rng.uniform() < a.jpeg_p:
        lo, hi = a.jpeg_quality
        rgb = jpeg_roundtrip(rgb, int(rng.integers(int(lo), int(hi) + 1)))
    return rgb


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
            rgb = records.read_rgb(records.find_rgb(scene, ref.im_id))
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
            masks.append(_read_optional_mask(records.mask_path(scene, ref.im_id, g), (H, W)))
            visib.append(
                _read_optional_mask(records.mask_path(scene, ref.im_id, g, visible=True), (H, W))
                if g == ref.gt_id
                else None
            )
        labels: list[np.ndarray | None] = list(poses)
        if foreground:
            labels.append(None)
            masks.append(self._foreground(scene, ref, frame, (H, W), visib[0], masks[0]))
            visib.append(None)
        return LabelledImage(rgb, frame.camera.K, labels, masks, visib)

    @staticmethod
    def _foreground(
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
                m = _read_optional_mask(records.mask_path(scene, ref.im_id, g, visible=True), shape)
                if m is None:
                    m = _read_optional_mask(records.mask_path(scene, ref.im_id, g), shape)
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
        (`_side_streams`: background, erasing, photometric). Order: geometry, background,
        erasing, colour jitter, photometric. category: the target's, for `object_size`."""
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
        full = img.masks[0] if img.masks else None
        visib = img.masks_visib[0] if img.masks_visib else None
        ref_box = None
        for m in (full, visib):
            if m is not None and m.any():
                ys, xs = np.nonzero(m)
                x0, y0 = int(xs.min()), int(ys.min())
                ref_box = (x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1)
                break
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
        bg_uv = np.zeros((n_bg, 2), np.float32)
        bg_valid = np.zeros(n_bg, bool)
        gw = W // s
        bg_uv[: pick.size, 0] = (pick % gw) * s + (s - 1) / 2.0  # cell centre, pixel units
        bg_uv[: pick.size, 1] = (pick // gw) * s + (s - 1) / 2.0
        bg_valid[: pick.size] = True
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


def _side_ops(a: AugmentConfig) -> bool:
    """Whether any op that draws from the side streams is on."""
    probs = (a.background_p, a.erase_p, a.grayscale_p, a.blur_p, a.noise_p, a.jpeg_p)
    return any(p > 0 for p in probs)


def _side_streams(rng: np.random.Generator) -> tuple[np.random.Generator, ...]:
    """(background, erasing, photometric) generators: `rng`'s bit generator jumped by 1, 2 and
    3 x 2^128 draws (PCG64.jumped), independent of each other and of `rng`, which is left
    untouched; deterministic functions of `rng`'s state."""
    bits: Any = rng.bit_generator  # PCG64 for default_rng; jumped() is not on BitGenerator
    return tuple(np.random.Generator(bits.jumped(k)) for k in (1, 2, 3))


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
        return _category_of(obj, info)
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
    object no longer visible) are dropped.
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
    return {
        "image": torch.stack([s["image"] for s in samples]),
        "category": torch.tensor([s["category"] for s in samples], dtype=torch.long),
        "K": torch.stack([s["K"] for s in samples]),
        "cam_from_obj": torch.stack([s["cam_from_obj"] for s in samples]),
        "uv": uv,
        "visible": visible,
        "bg_uv": torch.stack([s["bg_uv"] for s in samples]),
        "bg_valid": torch.stack([s["bg_valid"] for s in samples]),
    }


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
