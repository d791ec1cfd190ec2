"""Per-image files: RGB (PNG or JPEG), masks (0/255 PNG), depth as a float32 EXR in metres
and as BOP's 16-bit PNG.

`write_depth` writes both depth files: the EXR and, beside it, BOP's 16-bit PNG with a
per-image depth_scale (`depth_scale_for`) recorded in the PNG itself (a tEXt chunk, which
BOP readers ignore, read back by `depth_png_scale`). Writes are atomic.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.records.files import RecordError, atomic_write_bytes

__all__ = [
    "DEPTH_PNG_MAX",
    "DEPTH_SCALE_KEY",
    "MIN_DEPTH_SCALE",
    "depth_png_scale",
    "depth_png_values",
    "depth_scale_for",
    "read_depth",
    "read_depth_png",
    "read_mask",
    "read_rgb",
    "write_depth",
    "write_depth_png",
    "write_exr_channels",
    "write_mask",
    "write_rgb",
]


def _encode(path: Path, image: np.ndarray) -> bytes:
    ext = path.suffix.lower()
    if ext not in (".png", ".jpg", ".jpeg"):
        raise ValueError(f"path: expected a .png or .jpg file name, got {path.name}")
    ok, buf = cv2.imencode(ext, image)
    if not ok:
        raise ValueError(f"{path}: cv2 could not encode an image of shape {image.shape}")
    return buf.tobytes()


def write_rgb(path: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write an RGB uint8 image (H, W, 3) as PNG or JPEG (by extension), atomically."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb: expected uint8 (H, W, 3), got {rgb.dtype} {rgb.shape}")
    atomic_write_bytes(path, _encode(Path(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)))


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read an image as RGB uint8 (H, W, 3); grey images are expanded, 16-bit scaled to 8."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"{path}: file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordError(f"{path}: cannot decode image")
    if img.dtype == np.uint16:
        img = (img.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise RecordError(f"{path}: unsupported pixel type {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_mask(path: str | os.PathLike, mask: np.ndarray) -> None:
    """Write a boolean mask (H, W) as a 0/255 PNG, atomically."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask: expected shape (H, W), got {mask.shape}")
    atomic_write_bytes(path, _encode(Path(path), np.where(mask, 255, 0).astype(np.uint8)))


def read_mask(path: str | os.PathLike, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a mask PNG as bool (H, W) (pixels > 127); optionally check its (H, W) shape."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"{path}: file not found")
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise RecordError(f"{path}: cannot decode mask")
    if shape is not None and m.shape != tuple(shape):
        raise RecordError(f"{path}: expected mask of shape {tuple(shape)}, got {m.shape}")
    return m > 127


#: BOP depth PNGs hold uint16 values: millimetres = value * depth_scale, 0 = no depth.
DEPTH_PNG_MAX = 65535


#: The finest depth_scale written (mm per PNG unit), BOP's finest (T-LESS, YCB-V, ...).
MIN_DEPTH_SCALE = 0.1


#: The PNG tEXt keyword under which write_depth_png records a PNG's depth_scale.
DEPTH_SCALE_KEY = "c2f depth_scale"


def depth_scale_for(depth: np.ndarray) -> float:
    """The depth_scale (millimetres per PNG unit) of an image's BOP depth PNG: the smallest
    of 0.1, 0.2, 0.5, 1, 2, 5, 10, ... at which its largest depth fits in 16 bits (0.1 up to
    6.5 m, 0.2 to 13.1 m, 0.5 to 32.7 m, 1 to 65.5 m, 2 to 131 m, ...). `depth`: (H, W)
    metres, finite, >= 0."""
    depth = np.asarray(depth, dtype=np.float64)
    if not np.all(np.isfinite(depth)):
        raise ValueError("depth: expected finite values")
    need = (float(depth.max()) if depth.size else 0.0) / METRES_PER_BOP_UNIT / DEPTH_PNG_MAX
    exponent = math.floor(math.log10(MIN_DEPTH_SCALE))
    while True:
        for mantissa in (1, 2, 5):
            scale = float(f"{mantissa}e{exponent}")  # the exact decimal, e.g. 0.2 not 0.2000..1
            if scale >= MIN_DEPTH_SCALE and scale >= need:
                return scale
        exponent += 1


def depth_png_values(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    """BOP depth PNG values (H, W) uint16 of planar depth (H, W) in metres: the nearest
    integer to millimetres / depth_scale, at least 1 where there is a surface (so that 0
    keeps meaning no depth), 0 where depth is 0. ValueError when a depth does not fit."""
    if not (math.isfinite(depth_scale) and depth_scale > 0):
        raise ValueError(f"depth_scale: expected a number > 0, got {depth_scale!r}")
    mm = np.asarray(depth, dtype=np.float64) / METRES_PER_BOP_UNIT
    values = np.where(mm > 0, np.maximum(np.rint(mm / depth_scale), 1.0), 0.0)
    if values.size and values.max() > DEPTH_PNG_MAX:
        raise ValueError(
            f"depth: {mm.max():.6g} mm does not fit a 16-bit PNG at depth_scale {depth_scale}"
        )
    return values.astype(np.uint16)


def _png_chunks(data: bytes) -> Iterator[tuple[bytes, bytes]]:
    """(type, content) of each chunk of PNG bytes, up to the first IDAT (not included)."""
    i = 8
    while i + 8 <= len(data):
        n = int.from_bytes(data[i : i + 4], "big")
        kind = data[i + 4 : i + 8]
        if kind in (b"IDAT", b"IEND"):
            return
        yield kind, data[i + 8 : i + 8 + n]
        i += 12 + n


def write_depth_png(
    path: str | os.PathLike, depth: np.ndarray, depth_scale: float | None = None
) -> float:
    """Write planar depth (H, W) in metres (0 = no surface) as BOP's 16-bit depth PNG,
    atomically: value = millimetres / depth_scale (depth_png_values). `depth_scale` None:
    depth_scale_for(depth). The scale is also recorded in the PNG (a tEXt chunk
    DEPTH_SCALE_KEY, read by depth_png_scale; image readers ignore it). Returns it."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected shape (H, W), got {depth.shape}")
    if not np.all(np.isfinite(depth)) or np.any(depth < 0):
        raise ValueError("depth: expected finite values >= 0 (0 = no surface)")
    scale = depth_scale_for(depth) if depth_scale is None else float(depth_scale)
    png = _encode(Path(path), depth_png_values(depth, scale))
    # A tEXt chunk right after IHDR (the first chunk): keyword, NUL, text; CRC over type+data.
    text = DEPTH_SCALE_KEY.encode("latin-1") + b"\0" + repr(scale).encode("ascii")
    chunk = b"tEXt" + text
    chunk = len(text).to_bytes(4, "big") + chunk + zlib.crc32(chunk).to_bytes(4, "big")
    ihdr_end = 8 + 12 + int.from_bytes(png[8:12], "big")
    atomic_write_bytes(path, png[:ihdr_end] + chunk + png[ihdr_end:])
    return scale


def depth_png_scale(path: str | os.PathLike) -> float | None:
    """The depth_scale that write_depth_png recorded in a depth PNG; None when the file does
    not exist or records none (a PNG written by another tool)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4096)  # the chunk follows IHDR: within the first hundred bytes
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise RecordError(f"{path}: cannot read ({exc})") from exc
    if not head.startswith(b"\x89PNG\r\n\x1a\n"):
        return None
    key = DEPTH_SCALE_KEY.encode("latin-1") + b"\0"
    for kind, content in _png_chunks(head):
        if kind == b"tEXt" and content.startswith(key):
            try:
                scale = float(content[len(key) :].decode("ascii"))
            except (UnicodeDecodeError, ValueError):
                return None
            return scale if math.isfinite(scale) and scale > 0 else None
    return None


def read_depth_png(path: str | os.PathLike) -> np.ndarray:
    """Read a BOP depth PNG's raw values (H, W) uint16 (millimetres = value * depth_scale of
    the image in scene_camera.json; 0 = no depth); RecordError unless 16-bit single-channel."""
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"{path}: file not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordError(f"{path}: cannot decode depth PNG")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise RecordError(
            f"{path}: expected a 16-bit single-channel depth PNG (BOP), got {img.dtype} "
            f"{'x'.join(str(n) for n in img.shape)}"
        )
    return img


def write_depth(path: str | os.PathLike, depth: np.ndarray) -> float:
    """Write planar depth (H, W) in metres (0 = no surface) twice: as a float32 EXR channel
    'Z' at `path` (a .exr name, exact) and as BOP's 16-bit depth PNG beside it (the same name
    with .png; write_depth_png at depth_scale_for(depth)). Returns the PNG's depth_scale,
    which write_scene_labels writes into scene_camera.json for that image."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected shape (H, W), got {depth.shape}")
    if not np.all(np.isfinite(depth)) or np.any(depth < 0):
        raise ValueError("depth: expected finite values >= 0 (0 = no surface)")
    path = Path(path)
    write_exr_channels(path, {"Z": depth})
    return write_depth_png(path.with_suffix(".png"), depth)


def write_exr_channels(path: str | os.PathLike, channels: dict[str, np.ndarray]) -> None:
    """Write float32 planes (H, W) as the named channels of a ZIP-compressed scanline EXR at
    `path` (a .exr name), atomically. The depth EXR and the label maps
    (posecore.records.label_maps) are written by it."""
    import OpenEXR  # local: only EXR I/O needs it

    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise ValueError(f"path: expected a .exr file name, got {path.name}")
    planes = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".exr", dir=path.parent)
    os.close(fd)
    try:
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        with OpenEXR.File(header, planes) as f:
            f.write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Read planar depth (H, W) float32 metres from an EXR.

    Accepts our single-channel 'Z' files and Blender's multi-part files (channel
    'ViewLayer.Depth.Z'); Blender's background value (>= 1e9) becomes 0.
    """
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise RecordError(f"{path}: file not found")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            for part in f.parts:
                for name, channel in part.channels.items():
                    if name == "Z" or name.endswith("Depth.Z"):
                        depth = np.array(channel.pixels, dtype=np.float32)
                        depth[~np.isfinite(depth) | (depth >= 1e9)] = 0.0
                        return depth
            names = [n for p in f.parts for n in p.channels]
    except RuntimeError as exc:
        raise RecordError(f"{path}: cannot read EXR ({exc})") from None
    raise RecordError(f"{path}: no depth channel ('Z' or '*.Depth.Z'), channels {names}")
