"""Read and write the dataset format (docs/design.md, "Dataset format").

    DATASET/dataset.json                         DatasetInfo
    DATASET/models/obj_XXXXXX.ply, models_info.json   (BOP, millimetres)
    DATASET/<split>/<scene_id:06d>/
        rgb/<im_id:06d>.png|jpg, depth/<im_id:06d>.exr (float32 metres, planar Z, 0 = none)
        depth/<im_id:06d>.png   (BOP: uint16, millimetres = value * depth_scale, 0 = none)
        mask/<im_id:06d>_<gt_id:06d>.png, mask_visib/<im_id:06d>_<gt_id:06d>.png   (0/255)
        scene_camera.json, scene_gt.json, scene_gt_info.json   (BOP)
        scene_gt_c2f.json                          (ours, per gt, see C2FInfo)

dataset.json's optional `files` (DatasetInfo.files) declares which of rgb, depth, depth_png,
mask and mask_visib every image has; without it (older datasets) only the rgb is promised.

`write_depth` writes both depth files: the EXR and, beside it, BOP's 16-bit PNG with a
per-image depth_scale (`depth_scale_for`) recorded in the PNG itself (a tEXt chunk, which
BOP readers ignore); `write_scene_labels` writes that scale into scene_camera.json, so the
PNG and its depth_scale always agree whatever CameraRecord.depth_scale the caller passed.

In memory everything is in metres (code units); BOP's millimetres exist only in the files.
Every write is atomic (temporary file in the same folder, then os.replace), and a whole scene
can be written atomically with `scene_transaction`. Every read validates and raises
RecordError naming the file and the field at fault.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import trimesh
from scipy.spatial.distance import pdist

from posecore.conventions import METRES_PER_BOP_UNIT
from posecore.metrics import SYMMETRIES
from posecore.pascal3d import Viewpoint

SCHEMA_VERSION = 1
#: distractor: a free object of another category placed by the generator (labelled, not a target)
ROLES = ("target", "occluder", "distractor")


class RecordError(ValueError):
    """A dataset file is missing, unreadable or malformed; the message names file and field."""


# --------------------------------------------------------------------------- atomic writes


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically: a reader sees the old file or the new, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def finite_or_none(obj: Any) -> Any:
    """`obj` with every NaN or infinite float (in nested dicts and lists) replaced by None, so
    that it is valid JSON (atomic_write_json refuses non-finite numbers)."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented JSON atomically (NaN and infinities are refused)."""
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False)
    atomic_write_bytes(path, (text + "\n").encode("utf-8"))


def read_json(path: str | os.PathLike) -> Any:
    """Parse a JSON file; RecordError names the file and the line of a syntax error."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordError(f"{path}: cannot read ({exc})") from exc
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordError(
            f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
        ) from None


@contextlib.contextmanager
def scene_transaction(scene_dir: str | os.PathLike) -> Iterator[Path]:
    """Write a whole scene folder atomically.

    Yields a temporary folder beside `scene_dir`; when the block ends without an exception it
    replaces `scene_dir` (an older copy is removed only after the new one is complete). On an
    exception the temporary folder is deleted and `scene_dir` is left untouched.
    """
    scene_dir = Path(scene_dir)
    scene_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{scene_dir.name}.", suffix=".tmp", dir=scene_dir.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if scene_dir.exists():
        old = scene_dir.with_name(f".{scene_dir.name}.old-{os.getpid()}")
        os.replace(scene_dir, old)
    os.replace(tmp, scene_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------- images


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
    import OpenEXR  # local: only depth I/O needs it

    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected shape (H, W), got {depth.shape}")
    if not np.all(np.isfinite(depth)) or np.any(depth < 0):
        raise ValueError("depth: expected finite values >= 0 (0 = no surface)")
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise ValueError(f"path: expected a .exr file name, got {path.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".exr", dir=path.parent)
    os.close(fd)
    try:
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        with OpenEXR.File(header, {"Z": np.ascontiguousarray(depth)}) as f:
            f.write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return write_depth_png(path.with_suffix(".png"), depth)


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


# --------------------------------------------------------------------------- dataset.json


@dataclass
class CategoryInfo:
    """A category of a dataset: its cuboid bounds in the object frame (length units)."""

    cuboid_lower: list[float]
    cuboid_upper: list[float]
    up_axis: str = "+z"
    front_axis: str = "-y"
    symmetry: str = "none"  # one of posecore.metrics.SYMMETRIES ("none", "z2", "zinf")


@dataclass
class ModelInfo:
    """Which category and instance a BOP obj_id is."""

    category: str
    instance: str


#: The per-image files a dataset can declare in dataset.json's `files`, in this order: the
#: image, its depth EXR, its BOP depth PNG, and per object its full (amodal) and its visible
#: mask.
IMAGE_FILES = ("rgb", "depth", "depth_png", "mask", "mask_visib")
#: What an image with labels and both masks but no depth has (`files` of such datasets).
RGB_AND_MASKS = ("rgb", "mask", "mask_visib")


@dataclass
class DatasetInfo:
    """The content of dataset.json.

    files: the per-image files that EVERY image of the dataset has (a subset of IMAGE_FILES,
    in that order, with "rgb"): "depth" = depth/<im_id>.exr, "depth_png" = depth/<im_id>.png
    (BOP, uint16, scaled by scene_camera.json's depth_scale), "mask" / "mask_visib" = one mask
    per object of the image. A kind not listed may exist for some images or none. None = not
    declared (a dataset.json written before the field existed, or by a writer that does not
    say): only the rgb is promised, exactly as for `("rgb",)`. Written to dataset.json only
    when declared, so older readers see the file they know.
    """

    name: str
    length_unit: str = "m"
    categories: dict[str, CategoryInfo] = field(default_factory=dict)
    models: dict[int, ModelInfo] = field(default_factory=dict)
    generator: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    files: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if self.files is not None:
            self.files = check_files(self.files, "files")

    def category_of(self, obj_id: int) -> str:
        try:
            return self.models[int(obj_id)].category
        except KeyError:
            raise RecordError(f"dataset.json: models has no obj_id {obj_id}") from None


def check_files(files: Any, where: str) -> tuple[str, ...]:
    """A `files` declaration as a tuple in IMAGE_FILES order; ValueError (naming `where`)
    unless it is a list of distinct IMAGE_FILES names including "rgb"."""
    if isinstance(files, str) or not isinstance(files, list | tuple):
        raise ValueError(f"{where}: expected a list of {list(IMAGE_FILES)}, got {files!r:.60}")
    unknown = [f for f in files if f not in IMAGE_FILES]
    if unknown or len(set(files)) != len(files) or "rgb" not in files:
        raise ValueError(
            f"{where}: expected distinct names of {list(IMAGE_FILES)} including 'rgb', "
            f"got {list(files)!r:.80}"
        )
    return tuple(f for f in IMAGE_FILES if f in files)


def derived_files(
    source: tuple[str, ...] | None, written: tuple[str, ...]
) -> tuple[str, ...] | None:
    """The `files` of a dataset derived from one declaring `source`, by a command that writes
    the kinds `written` wherever the source has them: their intersection; None (undeclared)
    when the source declared nothing, since then nothing more than the rgb is known."""
    if source is None:
        return None
    return tuple(f for f in IMAGE_FILES if f in source and f in written)


def write_dataset_info(root: str | os.PathLike, info: DatasetInfo) -> None:
    """Write DATASET/dataset.json atomically (`files` only when declared)."""
    for name, cat in info.categories.items():
        lo, hi = np.asarray(cat.cuboid_lower, float), np.asarray(cat.cuboid_upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
            raise ValueError(f"categories[{name!r}]: expected cuboid_lower < cuboid_upper (3,)")
        if cat.symmetry not in SYMMETRIES:
            raise ValueError(f"categories[{name!r}].symmetry: expected one of {SYMMETRIES}")
    data = {
        "schema_version": info.schema_version,
        "name": info.name,
        "length_unit": info.length_unit,
        "categories": {
            k: {
                "cuboid_lower": [float(x) for x in c.cuboid_lower],
                "cuboid_upper": [float(x) for x in c.cuboid_upper],
                "up_axis": c.up_axis,
                "front_axis": c.front_axis,
                "symmetry": c.symmetry,
            }
            for k, c in info.categories.items()
        },
        "models": {
            str(k): {"category": m.category, "instance": m.instance} for k, m in info.models.items()
        },
        "generator": info.generator,
    }
    if info.files is not None:
        data["files"] = list(check_files(info.files, "files"))
    atomic_write_json(Path(root) / "dataset.json", data)


def _field(data: dict, key: str, where: str, types: type | tuple[type, ...]) -> Any:
    if not isinstance(data, dict):
        raise RecordError(f"{where}: expected an object, got {type(data).__name__}")
    if key not in data:
        raise RecordError(f"{where}.{key}: missing field")
    value = data[key]
    if not isinstance(value, types) or isinstance(value, bool) and bool not in _as_tuple(types):
        raise RecordError(
            f"{where}.{key}: expected {_type_names(types)}, got {type(value).__name__}"
        )
    return value


def _as_tuple(types) -> tuple:
    return types if isinstance(types, tuple) else (types,)


def _type_names(types) -> str:
    return " or ".join(t.__name__ for t in _as_tuple(types))


def _numbers(data: dict, key: str, where: str, n: int) -> np.ndarray:
    value = _field(data, key, where, list)
    if len(value) != n or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in value
    ):
        raise RecordError(f"{where}.{key}: expected {n} numbers, got {value!r:.80}")
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise RecordError(f"{where}.{key}: expected finite numbers, got {value!r:.80}")
    return arr


def read_dataset_info(root: str | os.PathLike) -> DatasetInfo:
    """Read and validate DATASET/dataset.json."""
    path = Path(root) / "dataset.json"
    data = read_json(path)
    w = str(path)
    version = _field(data, "schema_version", w, int)
    if version != SCHEMA_VERSION:
        raise RecordError(f"{w}.schema_version: expected {SCHEMA_VERSION}, got {version}")
    cats = {}
    for name, c in _field(data, "categories", w, dict).items():
        cw = f"{w}.categories.{name}"
        cats[name] = CategoryInfo(
            cuboid_lower=_numbers(c, "cuboid_lower", cw, 3).tolist(),
            cuboid_upper=_numbers(c, "cuboid_upper", cw, 3).tolist(),
            up_axis=c.get("up_axis", "+z"),
            front_axis=c.get("front_axis", "-y"),
            symmetry=c.get("symmetry", "none"),
        )
        if cats[name].symmetry not in SYMMETRIES:
            sym = cats[name].symmetry
            raise RecordError(f"{cw}.symmetry: expected one of {SYMMETRIES}, got {sym!r:.40}")
    models = {}
    for key, m in _field(data, "models", w, dict).items():
        mw = f"{w}.models.{key}"
        try:
            obj_id = int(key)
        except ValueError:
            raise RecordError(f"{mw}: expected an integer obj_id key") from None
        cat = _field(m, "category", mw, str)
        if cat not in cats:
            raise RecordError(f"{mw}.category: {cat!r} is not in categories {sorted(cats)}")
        models[obj_id] = ModelInfo(cat, str(m.get("instance", "")))
    files = None
    if data.get("files") is not None:  # absent (datasets written before the field): undeclared
        try:
            files = check_files(data["files"], f"{w}.files")
        except ValueError as exc:
            raise RecordError(str(exc)) from None
    return DatasetInfo(
        name=_field(data, "name", w, str),
        length_unit=_field(data, "length_unit", w, str),
        categories=cats,
        models=models,
        generator=data.get("generator", {}),
        schema_version=version,
        files=files,
    )


# --------------------------------------------------------------------------- scene labels


@dataclass
class CameraRecord:
    """One image's camera. K (3, 3) in pixels; world_from_cam (4, 4) metres when known.
    depth_scale: BOP's, millimetres per depth PNG unit (write_scene_labels replaces it by the
    one a depth PNG written by write_depth records)."""

    K: np.ndarray
    depth_scale: float = 1.0
    world_from_cam: np.ndarray | None = None


@dataclass
class GTInfo:
    """BOP scene_gt_info entry (bboxes are [x, y, w, h] in pixels, -1s when empty)."""

    bbox_obj: list[int]
    bbox_visib: list[int]
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float


@dataclass
class C2FInfo:
    """Our per-object extension (scene_gt_c2f.json).

    occ_ratio: (full silhouette inside the image - visible) / full silhouette inside the image.
    trunc_ratio: share of the full silhouette outside the image. level: 0-3 or None.
    occluders: {gt_id of the occluder: pixels of this object it covers}.
    """

    category: str
    instance: str = ""
    role: str = "target"
    viewpoint: Viewpoint | None = None
    occ_ratio: float | None = None
    trunc_ratio: float | None = None
    level: int | None = None
    occluders: dict[int, int] = field(default_factory=dict)
    seed: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def bbox_of_mask(mask: np.ndarray) -> list[int]:
    """BOP bounding box [x, y, w, h] (pixels) of a boolean mask (H, W); -1s when empty."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()), int(ys.min())
    return [x0, y0, int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1]


def gt_info_from_masks(
    full: np.ndarray, visible: np.ndarray, px_count_valid: int | None = None
) -> GTInfo:
    """BOP scene_gt_info entry from a full (amodal, in-image) and a visible mask (H, W).

    px_count_valid: pixels of the full mask with valid depth; None = all of them (synthetic
    depth, or no depth at all).
    """
    n_all, n_vis = int(full.sum()), int(visible.sum())
    return GTInfo(
        bbox_obj=bbox_of_mask(full),
        bbox_visib=bbox_of_mask(visible),
        px_count_all=n_all,
        px_count_valid=n_all if px_count_valid is None else int(px_count_valid),
        px_count_visib=n_vis,
        visib_fract=float(n_vis / n_all) if n_all else 0.0,
    )


@dataclass
class ObjectRecord:
    """One annotated object of an image. cam_from_obj (4, 4) in metres (None: unlabelled)."""

    obj_id: int
    cam_from_obj: np.ndarray | None
    info: GTInfo | None = None
    c2f: C2FInfo | None = None


@dataclass
class FrameRecord:
    """One image of a scene with its camera and objects (gt_id = index in `objects`)."""

    im_id: int
    camera: CameraRecord
    objects: list[ObjectRecord] = field(default_factory=list)


def scene_dir(root: str | os.PathLike, split: str, scene_id: int) -> Path:
    return Path(root) / split / f"{int(scene_id):06d}"


def rgb_path(scene: Path, im_id: int, ext: str = ".png") -> Path:
    return Path(scene) / "rgb" / f"{int(im_id):06d}{ext}"


def find_rgb(scene: Path, im_id: int) -> Path:
    """The existing rgb file of an image (.png, .jpg or .jpeg)."""
    for ext in (".png", ".jpg", ".jpeg"):
        p = rgb_path(scene, im_id, ext)
        if p.is_file():
            return p
    raise RecordError(f"{rgb_path(scene, im_id, '.png|.jpg')}: file not found")


def depth_path(scene: Path, im_id: int) -> Path:
    return Path(scene) / "depth" / f"{int(im_id):06d}.exr"


def depth_png_path(scene: Path, im_id: int) -> Path:
    """BOP's 16-bit depth PNG of an image (written by write_depth beside the EXR)."""
    return Path(scene) / "depth" / f"{int(im_id):06d}.png"


def mask_path(scene: Path, im_id: int, gt_id: int, visible: bool = False) -> Path:
    sub = "mask_visib" if visible else "mask"
    return Path(scene) / sub / f"{int(im_id):06d}_{int(gt_id):06d}.png"


def _flt(x) -> list[float]:
    return [float(v) for v in np.ravel(x)]


def write_scene_labels(scene: str | os.PathLike, frames: list[FrameRecord]) -> None:
    """Write the four label JSON files of a scene folder (atomically each).

    Unlabelled objects (cam_from_obj None) are written to scene_gt.json without
    cam_R_m2c / cam_t_m2c; readers return them with cam_from_obj None.

    depth_scale: an image whose depth/<im_id>.png in `scene` was written by write_depth (or
    write_depth_png) gets the depth_scale recorded in that PNG, so that scene_camera.json
    decodes it; other images get their CameraRecord.depth_scale.
    """
    scene = Path(scene)
    cams: dict[str, dict] = {}
    gts: dict[str, list] = {}
    infos: dict[str, list] = {}
    c2fs: dict[str, list] = {}
    any_info = any(o.info is not None for f in frames for o in f.objects)
    any_c2f = any(o.c2f is not None for f in frames for o in f.objects)
    for fr in frames:
        key = str(int(fr.im_id))
        png_scale = depth_png_scale(depth_png_path(scene, fr.im_id))
        cam: dict[str, Any] = {
            "cam_K": _flt(fr.camera.K),
            "depth_scale": float(fr.camera.depth_scale if png_scale is None else png_scale),
        }
        if fr.camera.world_from_cam is not None:
            cam_from_world = np.linalg.inv(fr.camera.world_from_cam)
            cam["cam_R_w2c"] = _flt(cam_from_world[:3, :3])
            cam["cam_t_w2c"] = _flt(cam_from_world[:3, 3] / METRES_PER_BOP_UNIT)
        cams[key] = cam
        gts[key], infos[key], c2fs[key] = [], [], []
        for gt_id, o in enumerate(fr.objects):
            g: dict[str, Any] = {"obj_id": int(o.obj_id)}
            if o.cam_from_obj is not None:
                T = np.asarray(o.cam_from_obj, float)
                if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                    raise ValueError(
                        f"frames[im_id={fr.im_id}].objects[{gt_id}].cam_from_obj: "
                        f"expected a finite (4, 4), got {T.shape}"
                    )
                g["cam_R_m2c"] = _flt(T[:3, :3])
                g["cam_t_m2c"] = _flt(T[:3, 3] / METRES_PER_BOP_UNIT)
            gts[key].append(g)
            if any_info:
                if o.info is None:
                    raise ValueError(
                        f"frames[im_id={fr.im_id}].objects[{gt_id}].info: missing "
                        "while other objects have scene_gt_info"
                    )
                infos[key].append({k: getattr(o.info, k) for k in GTInfo.__dataclass_fields__})
            if any_c2f:
                c = o.c2f or C2FInfo(category="")
                if c.role not in ROLES:
                    raise ValueError(
                        f"frames[im_id={fr.im_id}].objects[{gt_id}].c2f.role: "
                        f"expected one of {ROLES}, got {c.role!r}"
                    )
                c2fs[key].append(
                    {
                        "category": c.category,
                        "instance": c.instance,
                        "role": c.role,
                        "viewpoint": c.viewpoint.to_dict() if c.viewpoint else None,
                        "occ_ratio": c.occ_ratio,
                        "trunc_ratio": c.trunc_ratio,
                        "level": c.level,
                        "occluders": {str(k): int(v) for k, v in c.occluders.items()},
                        "seed": c.seed,
                        **c.extra,
                    }
                )
    scene.mkdir(parents=True, exist_ok=True)
    atomic_write_json(scene / "scene_camera.json", cams)
    atomic_write_json(scene / "scene_gt.json", gts)
    if any_info:
        atomic_write_json(scene / "scene_gt_info.json", infos)
    if any_c2f:
        atomic_write_json(scene / "scene_gt_c2f.json", c2fs)


def _rotation_field(data: dict, key: str, where: str) -> np.ndarray:
    R = _numbers(data, key, where, 9).reshape(3, 3)
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > 1e-4 or np.linalg.det(R) < 0:
        raise RecordError(
            f"{where}.{key}: expected a rotation matrix, got |R^T R - I| = {err:.3g}, "
            f"det = {np.linalg.det(R):.3g}"
        )
    return R


def _opt_number(data: dict, key: str, where: str) -> float | None:
    v = data.get(key)
    if v is None:
        return None
    if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
        raise RecordError(f"{where}.{key}: expected a finite number or null, got {v!r}")
    return float(v)


def read_scene_labels(scene: str | os.PathLike) -> list[FrameRecord]:
    """Read and validate a scene's label files; frames sorted by im_id."""
    scene = Path(scene)
    cam_path, gt_path = scene / "scene_camera.json", scene / "scene_gt.json"
    info_path, c2f_path = scene / "scene_gt_info.json", scene / "scene_gt_c2f.json"
    cams = read_json(cam_path)
    gts = read_json(gt_path)
    infos = read_json(info_path) if info_path.exists() else None
    c2fs = read_json(c2f_path) if c2f_path.exists() else None
    for path, d in ((cam_path, cams), (gt_path, gts), (info_path, infos), (c2f_path, c2fs)):
        if d is not None and not isinstance(d, dict):
            raise RecordError(f"{path}: expected an object keyed by im_id, got {type(d).__name__}")
    frames = []
    for key in sorted(cams, key=lambda k: int(k) if k.isdigit() else -1):
        if not key.isdigit():
            raise RecordError(f"{cam_path}: expected integer im_id keys, got {key!r}")
        cw = f"{cam_path}[{key}]"
        c = cams[key]
        K = _numbers(c, "cam_K", cw, 9).reshape(3, 3)
        world_from_cam = None
        if isinstance(c, dict) and "cam_R_w2c" in c:
            R = _rotation_field(c, "cam_R_w2c", cw)
            t = _numbers(c, "cam_t_w2c", cw, 3) * METRES_PER_BOP_UNIT
            world_from_cam = np.eye(4)
            world_from_cam[:3, :3] = R.T
            world_from_cam[:3, 3] = -R.T @ t
        depth_scale = _opt_number(c, "depth_scale", cw)
        if depth_scale is not None and depth_scale <= 0:
            raise RecordError(f"{cw}.depth_scale: expected a number > 0, got {depth_scale}")
        camera = CameraRecord(K, 1.0 if depth_scale is None else depth_scale, world_from_cam)
        if key not in gts:
            raise RecordError(f"{gt_path}[{key}]: missing (scene_camera.json has this image)")
        objs_json = gts[key]
        if not isinstance(objs_json, list):
            raise RecordError(f"{gt_path}[{key}]: expected a list, got {type(objs_json).__name__}")
        objects = []
        for gt_id, g in enumerate(objs_json):
            gw = f"{gt_path}[{key}][{gt_id}]"
            obj_id = _field(g, "obj_id", gw, int)
            T = None
            if "cam_R_m2c" in g or "cam_t_m2c" in g:
                T = np.eye(4)
                T[:3, :3] = _rotation_field(g, "cam_R_m2c", gw)
                T[:3, 3] = _numbers(g, "cam_t_m2c", gw, 3) * METRES_PER_BOP_UNIT
            objects.append(ObjectRecord(obj_id, T))
        for path, d, attach in ((info_path, infos, _attach_info), (c2f_path, c2fs, _attach_c2f)):
            if d is None:
                continue
            entries = d.get(key)
            if not isinstance(entries, list) or len(entries) != len(objects):
                n = len(entries) if isinstance(entries, list) else entries
                raise RecordError(
                    f"{path}[{key}]: expected a list of {len(objects)} entries "
                    f"(one per scene_gt object), got {n!r:.40}"
                )
            for gt_id, e in enumerate(entries):
                attach(objects[gt_id], e, f"{path}[{key}][{gt_id}]")
        frames.append(FrameRecord(int(key), camera, objects))
    extra = set(gts) - set(cams)
    if extra:
        raise RecordError(
            f"{gt_path}: im_id(s) {sorted(extra)[:5]} have no entry in {cam_path.name}"
        )
    return frames


def _attach_info(obj: ObjectRecord, e: dict, where: str) -> None:
    obj.info = GTInfo(
        bbox_obj=[int(x) for x in _numbers(e, "bbox_obj", where, 4)],
        bbox_visib=[int(x) for x in _numbers(e, "bbox_visib", where, 4)],
        px_count_all=int(_field(e, "px_count_all", where, int)),
        px_count_valid=int(_field(e, "px_count_valid", where, int)),
        px_count_visib=int(_field(e, "px_count_visib", where, int)),
        visib_fract=float(_field(e, "visib_fract", where, (int, float))),
    )


_C2F_KEYS = {
    "category",
    "instance",
    "role",
    "viewpoint",
    "occ_ratio",
    "trunc_ratio",
    "level",
    "occluders",
    "seed",
}


def _attach_c2f(obj: ObjectRecord, e: dict, where: str) -> None:
    role = _field(e, "role", where, str)
    if role not in ROLES:
        raise RecordError(f"{where}.role: expected one of {ROLES}, got {role!r}")
    vp = e.get("viewpoint")
    if vp is not None:
        try:
            vp = Viewpoint.from_dict(vp)
        except (TypeError, ValueError) as exc:
            raise RecordError(f"{where}.viewpoint: {exc}") from None
    level = e.get("level")
    if level is not None and level not in (0, 1, 2, 3):
        raise RecordError(f"{where}.level: expected 0-3 or null, got {level!r}")
    occluders = e.get("occluders") or {}
    if not isinstance(occluders, dict):
        raise RecordError(f"{where}.occluders: expected an object, got {type(occluders).__name__}")
    obj.c2f = C2FInfo(
        category=_field(e, "category", where, str),
        instance=str(e.get("instance", "")),
        role=role,
        viewpoint=vp,
        occ_ratio=_opt_number(e, "occ_ratio", where),
        trunc_ratio=_opt_number(e, "trunc_ratio", where),
        level=level,
        occluders={int(k): int(v) for k, v in occluders.items()},
        seed=e.get("seed"),
        extra={k: v for k, v in e.items() if k not in _C2F_KEYS},
    )


def list_scenes(root: str | os.PathLike, split: str) -> list[Path]:
    """Finished scene folders of a split, sorted (temporary and hidden folders excluded)."""
    base = Path(root) / split
    if not base.is_dir():
        raise RecordError(f"{base}: split folder not found")
    return sorted(p for p in base.iterdir() if p.is_dir() and p.name.isdigit())


def write_models_info(root: str | os.PathLike, models: dict[int, dict[str, float]]) -> None:
    """Write models/models_info.json (BOP: diameter, min_x.., size_x.. in millimetres)."""
    atomic_write_json(
        Path(root) / "models" / "models_info.json",
        {str(k): {kk: float(vv) for kk, vv in v.items()} for k, v in models.items()},
    )


def model_info_from_vertices(vertices: np.ndarray) -> dict[str, float]:
    """BOP models_info entry (millimetres) of a model's vertices (N, 3) in metres."""
    v = np.asarray(vertices, float) / METRES_PER_BOP_UNIT
    lo, hi = v.min(0), v.max(0)
    # The diameter (largest pairwise distance) is attained between convex-hull vertices.
    hull = trimesh.convex.hull_points(v) if len(v) > 4 else v
    d = float(pdist(hull).max()) if len(hull) > 1 else 0.0
    info = {"diameter": float(d)}
    for i, ax in enumerate("xyz"):
        info[f"min_{ax}"] = float(lo[i])
        info[f"size_{ax}"] = float(hi[i] - lo[i])
    return info


def model_path(root: str | os.PathLike, obj_id: int) -> Path:
    return Path(root) / "models" / f"obj_{int(obj_id):06d}.ply"


def write_model(
    root: str | os.PathLike, obj_id: int, vertices: np.ndarray, faces: np.ndarray
) -> None:
    """Write a model PLY in BOP millimetres, atomically. vertices (N, 3) metres, faces (F, 3)."""
    mesh = trimesh.Trimesh(np.asarray(vertices, float) / METRES_PER_BOP_UNIT, faces, process=False)
    data = mesh.export(file_type="ply")  # binary PLY: bytes
    assert isinstance(data, bytes)
    atomic_write_bytes(model_path(root, obj_id), data)


#: DATASET/<this>: the lock file of a dataset's shared header files (see dataset_lock)
DATASET_LOCK = ".c2f-dataset.lock"


@contextlib.contextmanager
def dataset_lock(root: str | os.PathLike) -> Iterator[None]:
    """Hold the exclusive lock of a dataset's shared files (dataset.json, models/): flock on
    DATASET/.c2f-dataset.lock, taken by every process that read-modify-writes them (c2f
    synth's header and its workers, on every shard and host of a job array; on a network file
    system it needs working flock, as NFS v4 has). Blocks until free; released at the end of
    the block or when the process dies. The writers of those files hold it, so a temporary of
    their atomic writes found while it is held was left by a killed writer: it is removed."""
    import fcntl  # POSIX only, as is c2f synth

    root = Path(root)
    fd = os.open(root / DATASET_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        for p in [*root.glob(".dataset.json.*.tmp"), *(root / "models").glob(".*.tmp")]:
            with contextlib.suppress(OSError):
                p.unlink()
        yield
    finally:
        os.close(fd)  # releases the lock


def register_models(
    root: str | os.PathLike, models: dict[int, tuple[ModelInfo, np.ndarray, np.ndarray]]
) -> None:
    """Add models to an existing dataset: {obj_id: (ModelInfo, vertices (N, 3) metres, faces
    (F, 3))} become models/obj_<id>.ply, models_info.json entries and dataset.json `models`
    entries, written in that order (atomically each) in one read-modify-write under
    dataset_lock, so processes registering into one dataset at once lose nothing. An obj_id
    already there is written again (a deterministic writer gives the same content). Both JSON
    files are written sorted by obj_id: the result does not depend on the order of calls."""
    if not models:
        return
    root = Path(root)
    with dataset_lock(root):
        info = read_dataset_info(root)
        path = root / "models" / "models_info.json"
        table = read_json(path) if path.is_file() else {}
        if not isinstance(table, dict) or not all(str(k).isdigit() for k in table):
            raise RecordError(f"{path}: expected an object keyed by obj_id")
        for obj_id, (model, vertices, faces) in sorted(models.items()):
            if model.category not in info.categories:
                raise ValueError(f"models[{obj_id}].category: {model.category!r} not in dataset")
            write_model(root, obj_id, vertices, faces)
            table[str(int(obj_id))] = model_info_from_vertices(vertices)
            info.models[int(obj_id)] = model
        write_models_info(root, {int(k): table[k] for k in sorted(table, key=int)})
        info.models = dict(sorted(info.models.items()))
        write_dataset_info(root, info)
