"""Texture sources: random image patches that fill the canvas around augmented images.

The paper's scale augmentation (docs/method.md section 3) pads resized images with
textures from the Describable Textures Dataset (DTD). A `TextureSource` is a list of lazily
loaded RGB images with a small cache; `sample(rng, height, width)` returns a random crop of a
random one at a random scale, flipped and turned by a random multiple of 90 degrees.

Two sources:

* `TextureSource.from_path(folder)`: every .jpg / .jpeg / .png under a folder, recursively (the
  DTD release keeps them as `images/<class>/*.jpg`; any folder works).
* `TextureSource.builtin()`: offline, no download: the photos and textures that scikit-image
  ships inside its wheel (`skimage.data`: brick, grass, gravel, astronaut, coffee, ...) plus
  procedural textures generated in numpy (multi-octave value noise, stripes, checkers, blobs
  with random colours).

Sampling is deterministic for a given generator state and the same set of files.
"""

from __future__ import annotations

import math
import os
import warnings
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np

__all__ = ["IMAGE_SUFFIXES", "TextureSource", "procedural_texture"]

#: File name endings a folder source reads (case-insensitive).
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")

#: skimage.data images that ship inside the scikit-image wheel (checked offline on 0.26).
#: Images that need a pooch download in a given version fail to load and are skipped.
_SKIMAGE_IMAGES = (
    "brick",
    "grass",
    "gravel",
    "camera",
    "coins",
    "moon",
    "page",
    "text",
    "clock",
    "astronaut",
    "chelsea",
    "coffee",
    "rocket",
    "hubble_deep_field",
    "immunohistochemistry",
    "colorwheel",
    "retina",
    "stereo_motorcycle",
)

_PROCEDURAL_KINDS = ("noise", "stripes", "checkers", "blobs")
_PROCEDURAL_SIZE = 256


def _as_rgb_uint8(image: np.ndarray) -> np.ndarray:
    """Grey (H, W), RGB or RGBA (H, W, 3|4), any integer/float/bool range -> RGB uint8."""
    img = np.asarray(image)
    if img.dtype == np.bool_:
        img = img.astype(np.uint8) * 255
    elif img.dtype == np.uint16:
        img = (img.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    elif img.dtype.kind == "f":
        img = np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
    elif img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        return np.ascontiguousarray(img[:, :, :3])
    raise ValueError(f"image: expected (H, W), (H, W, 3) or (H, W, 4), got {img.shape}")


def _read_image_file(path: Path) -> np.ndarray | None:
    """RGB uint8 (H, W, 3) of an image file, or None when it cannot be decoded."""
    data = np.fromfile(str(path), dtype=np.uint8)  # fromfile + imdecode: any path characters
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None or img.size == 0:
        return None
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _random_colours(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) float32 random colours in [0, 255], spread in hue and brightness."""
    hsv = np.stack(
        [rng.uniform(0, 180, n), rng.uniform(40, 255, n), rng.uniform(40, 255, n)], axis=1
    ).astype(np.float32)
    rgb = cv2.cvtColor(hsv.astype(np.uint8)[None], cv2.COLOR_HSV2RGB)[0]
    return rgb.astype(np.float32)


def _value_noise(rng: np.random.Generator, size: int, octaves: int) -> np.ndarray:
    """(size, size) float32 multi-octave value noise in [0, 1]."""
    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    cells = int(rng.integers(2, 6))
    for _ in range(octaves):
        grid = rng.random((cells + 1, cells + 1)).astype(np.float32)
        out += amp * cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
        total += amp
        amp *= 0.5
        cells *= 2
    out /= total
    lo, hi = float(out.min()), float(out.max())
    return (out - lo) / max(hi - lo, 1e-6)


def procedural_texture(index: int, size: int = _PROCEDURAL_SIZE) -> np.ndarray:
    """The `index`-th procedural texture: RGB uint8 (size, size, 3), fixed for a given index.

    Kinds cycle through value noise mapped on a random colour ramp, soft stripes, checkers
    and random blobs, each with a light noise overlay so no patch is perfectly flat.
    """
    if int(index) != index or index < 0:
        raise ValueError(f"index: expected an integer >= 0, got {index!r}")
    rng = np.random.default_rng([0x7E87, int(index)])
    kind = _PROCEDURAL_KINDS[int(index) % len(_PROCEDURAL_KINDS)]
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    if kind == "noise":
        t = _value_noise(rng, size, octaves=int(rng.integers(3, 6)))
        cols = _random_colours(rng, 3)
        # Piecewise-linear colour ramp through three random colours.
        a = np.clip(t * 2.0, 0.0, 1.0)[..., None]
        b = np.clip(t * 2.0 - 1.0, 0.0, 1.0)[..., None]
        img = (1 - a) * cols[0] + a * ((1 - b) * cols[1] + b * cols[2])
    elif kind == "stripes":
        angle = rng.uniform(0, math.pi)
        period = rng.uniform(6, 48)
        phase = (xx * math.cos(angle) + yy * math.sin(angle)) * (2 * math.pi / period)
        t = (0.5 + 0.5 * np.sin(phase))[..., None]
        sharp = rng.uniform(1.0, 6.0)  # from sinusoidal to nearly square stripes
        t = 1.0 / (1.0 + np.exp(-sharp * 4.0 * (t - 0.5)))
        cols = _random_colours(rng, 2)
        img = (1 - t) * cols[0] + t * cols[1]
    elif kind == "checkers":
        cell = rng.uniform(8, 48)
        t = ((np.floor(xx / cell) + np.floor(yy / cell)) % 2)[..., None]
        cols = _random_colours(rng, 2)
        img = (1 - t) * cols[0] + t * cols[1]
    else:  # blobs
        cols = _random_colours(rng, 6)
        img = np.empty((size, size, 3), np.float32)
        img[:] = cols[0]
        for _ in range(int(rng.integers(10, 40))):
            centre = (int(rng.integers(0, size)), int(rng.integers(0, size)))
            axes = (int(rng.integers(4, size // 4)), int(rng.integers(4, size // 4)))
            colour = tuple(float(c) for c in cols[int(rng.integers(1, len(cols)))])
            cv2.ellipse(img, centre, axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
    grain = (_value_noise(rng, size, octaves=2)[..., None] - 0.5) * rng.uniform(10, 50)
    return np.clip(img + grain, 0, 255).astype(np.uint8)


def _skimage_loader(name: str) -> Callable[[], np.ndarray | None]:
    def load() -> np.ndarray | None:
        import skimage.data  # lazy: only the built-in source needs scikit-image

        try:
            img = getattr(skimage.data, name)()
        except Exception:  # a missing or download-only image is skipped
            return None
        if isinstance(img, tuple):  # stereo pairs: the left view
            img = img[0]
        return _as_rgb_uint8(img)

    return load


class TextureSource:
    """A set of lazily loaded texture images to sample fill patches from.

    Build with `from_path` or `builtin`; the constructor takes (name, loader) pairs where each
    loader returns an RGB uint8 (H, W, 3) image or None when the image cannot be read.

    Args:
        entries: (name, loader) pairs, in a fixed order (sampling indexes into it).
        description: what the source is, for messages (e.g. the folder).
        cache_size: decoded images kept in memory (least recently used dropped first).
    """

    def __init__(
        self,
        entries: Sequence[tuple[str, Callable[[], np.ndarray | None]]],
        description: str,
        cache_size: int = 16,
    ) -> None:
        if not entries:
            raise ValueError(f"{description}: no texture images")
        if int(cache_size) != cache_size or cache_size < 1:
            raise ValueError(f"cache_size: expected an integer >= 1, got {cache_size!r}")
        self._entries = list(entries)
        self.description = description
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cache_size = int(cache_size)
        self._bad: set[int] = set()

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_path(cls, path: str | os.PathLike, cache_size: int = 16) -> TextureSource:
        """Every .jpg / .jpeg / .png under `path` (recursive, sorted by relative path).

        Works on the DTD release (`dtd/` or `dtd/images/`, classes as sub-folders) and on any
        folder of images. Raises ValueError naming the folder when it does not exist, holds
        no image file, or none of its images decodes (the first readable one is loaded now;
        the rest lazily, an unreadable one is then skipped with a warning).
        """
        root = Path(path)
        if not root.is_dir():
            raise ValueError(f"texture folder {root} does not exist or is not a folder")
        files = sorted(
            (p for p in root.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
            key=lambda p: p.relative_to(root).as_posix(),
        )
        if not files:
            raise ValueError(f"texture folder {root} holds no .jpg, .jpeg or .png image")
        entries = [(p.relative_to(root).as_posix(), _file_loader(p)) for p in files]
        source = cls(entries, description=str(root), cache_size=cache_size)
        source._first_readable()
        return source

    @classmethod
    def builtin(cls, n_procedural: int = 24, cache_size: int = 16) -> TextureSource:
        """The offline set: scikit-image's bundled photos and textures + procedural ones.

        Args:
            n_procedural: how many procedural textures (`procedural_texture(0..n-1)`).
        """
        if int(n_procedural) != n_procedural or n_procedural < 0:
            raise ValueError(f"n_procedural: expected an integer >= 0, got {n_procedural!r}")
        entries: list[tuple[str, Callable[[], np.ndarray | None]]] = [
            (f"skimage:{name}", _skimage_loader(name)) for name in _SKIMAGE_IMAGES
        ]
        entries += [(f"procedural:{i}", _procedural_loader(i)) for i in range(n_procedural)]
        source = cls(entries, description="built-in textures", cache_size=cache_size)
        source._first_readable()
        return source

    # ------------------------------------------------------------------ access

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def names(self) -> list[str]:
        """Names of the textures (relative paths, `skimage:NAME` or `procedural:I`)."""
        return [name for name, _ in self._entries]

    def get(self, index: int) -> np.ndarray | None:
        """The decoded texture `index` (RGB uint8 (H, W, 3)), or None if it cannot be read."""
        if index in self._bad:
            return None
        img = self._cache.get(index)
        if img is not None:
            self._cache.move_to_end(index)
            return img
        name, loader = self._entries[index]
        try:
            img = loader()
        except Exception as exc:  # one bad file must not stop a long run
            warnings.warn(f"{self.description}: skipping {name}: {exc}", stacklevel=2)
            img = None
        if img is None or img.ndim != 3 or min(img.shape[:2]) < 2:
            if img is None:
                warnings.warn(f"{self.description}: skipping unreadable {name}", stacklevel=2)
            self._bad.add(index)
            return None
        self._cache[index] = img
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return img

    def _first_readable(self) -> None:
        for i in range(len(self._entries)):
            if self.get(i) is not None:
                return
        raise ValueError(f"no readable texture image in {self.description}")

    # ------------------------------------------------------------------ sampling

    def sample(self, rng: np.random.Generator, height: int, width: int) -> np.ndarray:
        """A random texture patch, RGB uint8 (height, width, 3).

        Draws a texture uniformly, a quarter turn k in {0..3} and a horizontal flip, then a
        crop of the (turned) texture resized onto the patch. The zoom z (patch pixels per
        texture pixel) is log-uniform between z_fit (the whole texture just covers the patch)
        and max(1, 2 z_fit) (native resolution, or twice z_fit for textures smaller than the
        patch), so both coarse and fine renditions of each texture occur. Unreadable textures
        are skipped (with a warning, once).
        """
        for name, v in (("height", height), ("width", width)):
            if int(v) != v or v <= 0:
                raise ValueError(f"{name}: expected a positive integer, got {v!r}")
        height, width = int(height), int(width)
        n = len(self._entries)
        if len(self._bad) >= n:
            raise ValueError(f"no readable texture image in {self.description}")
        while True:
            index = int(rng.integers(0, n))
            img = self.get(index)
            if img is not None:
                break
            if len(self._bad) >= n:
                raise ValueError(f"no readable texture image in {self.description}")
        k = int(rng.integers(0, 4))
        flip = bool(rng.integers(0, 2))
        if k:
            img = np.rot90(img, k)
        th, tw = img.shape[:2]
        z_fit = max(height / th, width / tw)
        z_max = max(1.0, 2.0 * z_fit)
        z = float(np.exp(rng.uniform(math.log(z_fit), math.log(z_max))))
        # The texture window (in texture pixels) that the patch covers, at most the texture.
        cw, ch = min(tw, width / z), min(th, height / z)
        x0 = float(rng.uniform(0.0, tw - cw))
        y0 = float(rng.uniform(0.0, th - ch))
        xa, ya = int(math.floor(x0)), int(math.floor(y0))
        xb, yb = min(tw, int(math.ceil(x0 + cw))), min(th, int(math.ceil(y0 + ch)))
        crop = img[ya:yb, xa:xb]
        interp = cv2.INTER_AREA if crop.shape[1] > width else cv2.INTER_LINEAR
        patch = cv2.resize(np.ascontiguousarray(crop), (width, height), interpolation=interp)
        if flip:
            patch = patch[:, ::-1]
        return np.ascontiguousarray(patch)


def _procedural_loader(index: int) -> Callable[[], np.ndarray | None]:
    return lambda: procedural_texture(index)


def _file_loader(path: Path) -> Callable[[], np.ndarray | None]:
    return lambda: _read_image_file(path)
