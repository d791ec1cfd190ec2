"""The image files a scene can draw its lighting and backdrop from: the HDRIs bundled with bpy
(found without importing it) or in a user folder, and the backdrop photos (scikit-image's
built-in ones, or a folder's), with the stable train / test halves of `backdrop_subset`.

bpy-free and light (no numpy): `synth.config` checks its `hdris` and `backdrops` folders with
these, `synth.sampler` draws from them.
"""

from __future__ import annotations

import importlib.util
import zlib
from functools import lru_cache
from pathlib import Path

__all__ = [
    "BACKDROP_SUFFIXES",
    "check_user_assets",
    "unreadable_image",
    "BUILTIN_BACKDROPS",
    "HDRI_SUFFIXES",
    "backdrop_images",
    "bundled_hdris",
    "user_hdris",
]

#: scikit-image's bundled photographs (skimage.data, no download; none shows a car) used as
#: built-in backdrops, in two disjoint halves for `backdrop_subset`
BUILTIN_BACKDROPS: dict[str, tuple[str, ...]] = {
    "train": ("astronaut", "camera", "chelsea", "coffee", "coins"),
    "test": ("clock", "hubble_deep_field", "moon", "rocket", "stereo_motorcycle"),
}
HDRI_SUFFIXES = (".exr", ".hdr")
BACKDROP_SUFFIXES = (".jpg", ".jpeg", ".png")


def bundled_hdris() -> list[str]:
    """The CC0 HDRIs shipped inside the bpy wheel (found without importing bpy)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        return []
    root = Path(spec.origin).parent
    return sorted(str(p) for p in root.glob("*/datafiles/studiolights/world/*.exr"))


@lru_cache(maxsize=16)
def user_hdris(folder: str) -> tuple[str, ...]:
    """The .exr / .hdr files under `folder` (recursive, sorted by relative path)."""
    root = Path(folder)
    files = [p for p in root.rglob("*") if p.suffix.lower() in HDRI_SUFFIXES and p.is_file()]
    return tuple(str(p) for p in sorted(files, key=lambda p: p.relative_to(root).as_posix()))


@lru_cache(maxsize=16)
def backdrop_images(source: str, subset: str = "all") -> tuple[str, ...]:
    """Backdrop images: "builtin" -> "skimage:NAME" of BUILTIN_BACKDROPS, or the .jpg / .png
    files under a folder (recursive, sorted); subset train / test: the built-in halves, or
    for a folder the files whose relative path's CRC-32 is even / odd (stable as files are
    added)."""
    if source == "builtin":
        names = BUILTIN_BACKDROPS.get(subset) or sorted(sum(BUILTIN_BACKDROPS.values(), ()))
        return tuple(f"skimage:{n}" for n in names)
    root = Path(source)
    files = sorted(
        (p for p in root.rglob("*") if p.suffix.lower() in BACKDROP_SUFFIXES and p.is_file()),
        key=lambda p: p.relative_to(root).as_posix(),
    )
    if subset != "all":
        parity = 0 if subset == "train" else 1
        files = [
            p for p in files if zlib.crc32(p.relative_to(root).as_posix().encode()) % 2 == parity
        ]
    return tuple(str(p) for p in files)


def unreadable_image(path: str | Path) -> str | None:
    """Why the image file at `path` cannot be decoded whole, or None when it can: .png / .jpg
    through Pillow (a truncated file included), .hdr through OpenCV, .exr through OpenEXR
    (every channel read). Blender would load such a file as a magenta placeholder."""
    p = Path(path)
    suffix = p.suffix.lower()
    try:
        if suffix == ".exr":
            import OpenEXR

            with OpenEXR.File(str(p), separate_channels=True) as f:
                for part in f.parts:
                    for channel in part.channels.values():
                        _ = channel.pixels
            return None
        if suffix == ".hdr":
            import cv2

            log = cv2.utils.logging
            level = log.getLogLevel()
            log.setLogLevel(log.LOG_LEVEL_SILENT)  # the message below says it in one line
            try:
                image = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            finally:
                log.setLogLevel(level)
            return "cannot decode the Radiance HDR image" if image is None else None
        from PIL import Image

        with Image.open(p) as im:
            im.load()
        return None
    except Exception as exc:  # noqa: BLE001 - each decoder raises its own types
        return f"cannot decode ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})"


def check_user_assets(hdris: str | None, backdrops: str | None) -> None:
    """Every user HDRI and backdrop file decodes, checked once in the parent before anything
    is written: ValueError naming the config key and the first file that does not (the scenes
    draw from fixed lists, so a bad file is refused, not skipped)."""
    for key, files in (
        ("hdris", user_hdris(hdris) if hdris else ()),
        ("backdrops", backdrop_images(backdrops) if backdrops and backdrops != "builtin" else ()),
    ):
        for f in files:
            why = unreadable_image(f)
            if why is not None:
                raise ValueError(f"{key}: {f}: {why}; fix or remove the file")
