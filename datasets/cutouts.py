"""Occluder cut-outs for `c2f occlude` (datasets.occlude_2d): an RGB patch and its mask, cropped
to the mask, drawn at random from a folder of RGBA PNG images (`FolderCutouts`, alpha > 127 =
the occluder) or from a dataset's own objects with their exact visible masks
(`DatasetCutouts`). Loaded on demand into a small cache; too small ones are skipped. Every
file of a folder is decoded when the pool is made (datasets.user_assets.check_cutout_files):
an undecodable one is refused naming it; one without alpha is skipped with a warning. A draw
for one image excludes cut-outs from that image and, where the pool allows, of the categories
its objects have (`_Exclude`); `NoCutout` when none is left.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from datasets.derive import c2f_or_default
from datasets.user_assets import check_cutout_files
from posecore import records
from posecore.records import DatasetInfo

__all__ = ["Cutout", "DatasetCutouts", "FolderCutouts", "NoCutout"]


@dataclass(frozen=True)
class Cutout:
    """An occluder: rgb (h, w, 3) uint8 and its mask (h, w) bool, cropped to the mask."""

    rgb: np.ndarray
    mask: np.ndarray
    name: str

    @property
    def pixels(self) -> int:
        return int(self.mask.sum())


def _crop_to_mask(rgb: np.ndarray, mask: np.ndarray, name: str) -> Cutout | None:
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    return Cutout(
        np.ascontiguousarray(rgb[y0:y1, x0:x1]), np.ascontiguousarray(mask[y0:y1, x0:x1]), name
    )


@dataclass(frozen=True)
class _Exclude:
    """What a cut-out for one image must not be: from that image (split, scene_id, im_id),
    or of the categories its objects have."""

    image: tuple
    categories: frozenset[str]


class NoCutout(ValueError):
    """No usable cut-out is left for an image (all unreadable, too small, or from the image
    itself): that image's scene fails, the run goes on."""


class _LazyCutouts:
    """Cut-outs loaded on demand (small LRU cache); unusable ones are skipped."""

    def __init__(self, n: int, description: str, min_pixels: int, cache_size: int = 64):
        self._n = n
        self.description = description
        self.min_pixels = int(min_pixels)
        self._cache: OrderedDict[int, Cutout] = OrderedDict()
        self._cache_size = cache_size
        self._bad: set[int] = set()
        self._allowed_cache: dict[frozenset[str], np.ndarray | None] = {}

    def __len__(self) -> int:
        return self._n

    def _load(self, index: int) -> Cutout | None:
        raise NotImplementedError

    def _image_of(self, index: int) -> tuple | None:
        """The image an item is cut from (to exclude), None when not from the dataset."""
        return None

    def get(self, index: int) -> Cutout | None:
        if index in self._bad:
            return None
        cut = self._cache.get(index)
        if cut is not None:
            self._cache.move_to_end(index)
            return cut
        try:
            cut = self._load(index)
        except (records.RecordError, OSError, ValueError) as exc:
            warnings.warn(f"{self.description}: skipping occluder {index}: {exc}", stacklevel=2)
            cut = None
        if cut is None or cut.pixels < self.min_pixels:
            self._bad.add(index)
            return None
        self._cache[index] = cut
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return cut

    def _category_of(self, index: int) -> str | None:
        """The category of the object an item shows, None when unknown."""
        return None

    def _allowed(self, categories: frozenset[str]) -> np.ndarray | None:
        """Indices of items of none of `categories` (None: no such restriction possible)."""
        if not categories:
            return None
        if categories not in self._allowed_cache:
            idx = [i for i in range(self._n) if self._category_of(i) not in categories]
            self._allowed_cache[categories] = np.array(idx) if idx else None
        return self._allowed_cache[categories]

    def sample(self, rng: np.random.Generator, exclude: _Exclude | None = None) -> Cutout:
        """A random usable cut-out, not cut from the excluded image and, where the pool
        allows, of none of the excluded categories (a pasted object of a labelled category
        would be an unlabelled instance of it)."""
        allowed = self._allowed(exclude.categories) if exclude is not None else None
        for _ in range(200):
            index = int(rng.integers(0, self._n) if allowed is None else rng.choice(allowed))
            if exclude is not None and self._image_of(index) == exclude.image:
                continue
            cut = self.get(index)
            if cut is not None:
                return cut
            if len(self._bad) >= self._n:
                break
        if allowed is not None:  # the other categories' cut-outs are unusable: any will do
            return self.sample(rng, _Exclude(exclude.image, frozenset()) if exclude else None)
        raise NoCutout(f"{self.description}: no usable occluder cut-out for this image")

    def check_usable(self) -> None:
        for i in range(self._n):
            if self.get(i) is not None:
                return
        raise ValueError(
            f"{self.description}: no usable occluder (RGBA with >= {self.min_pixels} opaque pixels)"
        )


class FolderCutouts(_LazyCutouts):
    """RGBA PNG images under a folder (recursive); alpha > 127 marks the occluder."""

    def __init__(self, path: str | Path, min_pixels: int = 64) -> None:
        root = Path(path)
        if not root.is_dir():
            raise ValueError(f"occluder folder {root} does not exist or is not a folder")
        self._files = sorted(
            (p for p in root.rglob("*") if p.suffix.lower() == ".png" and p.is_file()),
            key=lambda p: p.relative_to(root).as_posix(),
        )
        if not self._files:
            raise ValueError(f"occluder folder {root} holds no .png image")
        # Every file decoded now, before anything is written: a corrupt one is refused by
        # name (issue #27, class 4) rather than found bad mid-run.
        check_cutout_files(self._files)
        super().__init__(len(self._files), str(root), min_pixels)
        self.check_usable()

    def _load(self, index: int) -> Cutout | None:
        path = self._files[index]
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            warnings.warn(f"{self.description}: skipping unreadable {path.name}", stacklevel=3)
            return None
        if img.ndim != 3 or img.shape[2] != 4:
            warnings.warn(f"{self.description}: skipping {path.name}: no alpha", stacklevel=3)
            return None
        if img.dtype == np.uint16:
            img = (img.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
        rgb = cv2.cvtColor(np.ascontiguousarray(img[:, :, :3]), cv2.COLOR_BGR2RGB)
        return _crop_to_mask(rgb, img[:, :, 3] > 127, path.name)


class DatasetCutouts(_LazyCutouts):
    """Objects of the dataset cut out with their exact visible masks."""

    def __init__(
        self, root: str | Path, splits: list[str], info: DatasetInfo, min_pixels: int = 64
    ) -> None:
        self._items: list[tuple[str, Path, int, int]] = []
        self._categories: list[str] = []
        root = Path(root)
        for split in splits:
            for scene in records.list_scenes(root, split):
                try:
                    frames = records.read_scene_labels(scene)
                except records.RecordError as exc:
                    warnings.warn(f"occluders: skipping scene {scene}: {exc}", stacklevel=2)
                    continue
                for fr in frames:
                    for gt_id, o in enumerate(fr.objects):
                        if o.info is not None and o.info.px_count_visib < min_pixels:
                            continue
                        if records.mask_path(scene, fr.im_id, gt_id, visible=True).is_file():
                            self._items.append((split, scene, fr.im_id, gt_id))
                            self._categories.append(c2f_or_default(o, info).category)
        if not self._items:
            raise ValueError(
                f"{root} has no visible masks to cut occluders from (pass --occluders)"
            )
        if len({(split, scene, im_id) for split, scene, im_id, _ in self._items}) < 2:
            # An image never gets cut-outs of its own objects, so one image is not enough.
            raise ValueError(
                f"{root} has visible masks in one image only; cut-outs come from the other "
                "images (pass --occluders)"
            )
        super().__init__(len(self._items), f"occluders cut from {root}", min_pixels)

    def _image_of(self, index: int) -> tuple:
        split, scene, im_id, _ = self._items[index]
        return (split, int(scene.name), im_id)

    def _category_of(self, index: int) -> str | None:
        return self._categories[index]

    def _load(self, index: int) -> Cutout | None:
        split, scene, im_id, gt_id = self._items[index]
        rgb = records.read_rgb(records.find_rgb(scene, im_id))
        mask = records.read_mask(records.mask_path(scene, im_id, gt_id, visible=True))
        if mask.shape != rgb.shape[:2]:
            return None
        return _crop_to_mask(rgb, mask, f"{split}/{scene.name}/{im_id}_{gt_id}")
