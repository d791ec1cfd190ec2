"""User asset files decoded before use (issue #27, class 4): the one decoder of user image
files, and the folder checks of the commands that read them.

A corrupt image in a user folder must never reach a render or a copy as black, grey, magenta
or empty pixels: `c2f synth` (HDRIs, backdrops, textures: `synth.assets.check_user_assets`),
`c2f augment --textures` and `c2f occlude --occluders` decode every file of such a folder
whole, before anything is written, and refuse the first that does not decode, naming the key
or argument and the file (ValueError; the commands make it exit 2). Refused rather than
skipped: every consumer draws from the folder's fixed, sorted file list (synth workers rebuild
it), so a file found bad later would change the draws or leave holes.

bpy-free, no numpy at import (synth.assets imports it); each decoder is imported on use.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = [
    "check_cutout_files",
    "check_image_files",
    "image_files",
    "unreadable_cutout",
    "unreadable_image",
]

#: What a texture folder (posecore.textures.TextureSource.from_path: its IMAGE_SUFFIXES, not
#: imported, since it loads numpy and OpenCV) and a backdrop folder read.
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def image_files(folder: str | Path, suffixes: tuple[str, ...] = IMAGE_SUFFIXES) -> list[Path]:
    """The files under `folder` (recursive) whose suffix is one of `suffixes` (case-blind),
    sorted by relative path: the list TextureSource and the backdrop sampler draw from."""
    root = Path(folder)
    files = [p for p in root.rglob("*") if p.suffix.lower() in suffixes and p.is_file()]
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def unreadable_image(path: str | Path) -> str | None:
    """Why the image file at `path` cannot be decoded whole, or None when it can: .png / .jpg
    through Pillow (a truncated file included: Pillow refuses it where OpenCV fills the
    missing rows with grey), .hdr through OpenCV, .exr through OpenEXR (every channel read).
    Blender would load an undecodable file as a magenta placeholder."""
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

            log = cv2.utils.logging  # type: ignore[attr-defined]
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
            if im.width < 1 or im.height < 1:
                return "cannot decode (an image without pixels)"
        return None
    except Exception as exc:  # noqa: BLE001 - each decoder raises its own types
        return f"cannot decode ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})"


def check_image_files(key: str, files: Iterable[str | Path]) -> None:
    """Every file decodes whole (`unreadable_image`); ValueError `<key>: <file>: <why>; fix or
    remove the file` for the first that does not."""
    for f in files:
        why = unreadable_image(f)
        if why is not None:
            raise ValueError(f"{key}: {f}: {why}; fix or remove the file")


def unreadable_cutout(path: str | Path) -> str | None:
    """Why the occluder cut-out file at `path` cannot be decoded whole, or None: through
    Pillow (`unreadable_image`, truncation included) and through OpenCV, which
    datasets.cutouts.FolderCutouts reads it with. (A PNG that decodes but has no alpha
    channel is no corrupt file: FolderCutouts skips it with a warning naming it.)"""
    why = unreadable_image(path)
    if why is not None:
        return why
    import cv2

    if cv2.imread(str(path), cv2.IMREAD_UNCHANGED) is None:
        return "cannot decode (OpenCV)"
    return None


def check_cutout_files(files: Iterable[str | Path]) -> None:
    """Every file is a usable cut-out file (`unreadable_cutout`); ValueError `<file>: <why>;
    fix or remove the file` for the first that is not (the caller prefixes its argument)."""
    for f in files:
        why = unreadable_cutout(f)
        if why is not None:
            raise ValueError(f"{f}: {why}; fix or remove the file")
