"""The annotation record of PASCAL3D+ and ObjectNet3D, as released: one MATLAB `record` per
image (.mat), read by `load_record` into a `RawRecord` whose values are still the file's
(viewpoint in degrees; px, py and bbox 1-based MATLAB pixels). The conversion to our frames
and units is datasets.importers.pascal3d's; the fields are listed in its docstring.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from datasets.importers.common import json_scalar

__all__ = ["AnnotationError", "RawObject", "RawRecord", "load_record"]


class AnnotationError(ValueError):
    """A .mat annotation is unreadable or misses a field; the message names file and field."""


@dataclass(frozen=True)
class RawObject:
    """One object of a record, as in the file (viewpoint in degrees, px, py and bbox 1-based)."""

    index: int
    category: str
    cad_index: int | None
    bbox: list[float] | None
    truncated: bool | None
    occluded: bool | None
    difficult: bool | None
    viewpoint: dict[str, Any] | None


@dataclass(frozen=True)
class RawRecord:
    """One annotation file: image file name, size from the record, objects."""

    path: Path
    filename: str
    width: int | None
    height: int | None
    objects: tuple[RawObject, ...]


def _has(struct: Any, name: str) -> bool:
    return name in getattr(struct, "_fieldnames", ())


def _get(struct: Any, name: str, where: str) -> Any:
    if not _has(struct, name):
        raise AnnotationError(f"{where}.{name}: missing field")
    return getattr(struct, name)


def _empty(value: Any) -> bool:
    return isinstance(value, np.ndarray) and value.size == 0


def _as_list(value: Any) -> list:
    """A struct or struct array (squeezed by loadmat) as a list of structs."""
    if isinstance(value, np.ndarray):
        return list(value.ravel())
    return [value]


def _number(value: Any) -> float | None:
    v = json_scalar(value)
    if isinstance(v, list) and len(v) == 1:
        v = v[0]
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def _flag(value: Any) -> bool | None:
    v = _number(value)
    return None if v is None else bool(v)


def load_record(path: str | os.PathLike) -> RawRecord:
    """Read a PASCAL3D+ / ObjectNet3D annotation file.

    Raises:
        AnnotationError: naming the file and the missing or malformed field.
    """
    path = Path(path)
    try:
        mat = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except FileNotFoundError:
        raise AnnotationError(f"{path}: file not found") from None
    except Exception as exc:  # scipy raises many types on corrupt files
        raise AnnotationError(f"{path}: cannot read .mat ({type(exc).__name__}: {exc})") from None
    if "record" not in mat:
        raise AnnotationError(f"{path}: no 'record' variable (has {sorted(mat)[:8]})")
    rec = mat["record"]
    if isinstance(rec, np.ndarray) and rec.size == 1:
        rec = rec.item()
    w = f"{path}: record"
    filename = json_scalar(_get(rec, "filename", w))
    if not isinstance(filename, str) or not filename:
        raise AnnotationError(f"{w}.filename: expected a file name, got {filename!r}")
    if _has(rec, "size"):
        size = rec.size
        width, height = (_number(_get(size, k, f"{w}.size")) for k in ("width", "height"))
    elif _has(rec, "imgsize"):  # ObjectNet3D: [width height depth]
        dims = json_scalar(rec.imgsize)
        if not isinstance(dims, list) or len(dims) < 2:
            raise AnnotationError(f"{w}.imgsize: expected [width height depth], got {dims!r}")
        width, height = float(dims[0]), float(dims[1])
    else:
        raise AnnotationError(f"{w}.size: missing field")
    raw_objects = _get(rec, "objects", w)
    objects = []
    for i, o in enumerate([] if _empty(raw_objects) else _as_list(raw_objects)):
        ow = f"{w}.objects({i + 1})"
        cls = json_scalar(_get(o, "class", ow))
        if not isinstance(cls, str) or not cls:
            raise AnnotationError(f"{ow}.class: expected a category name, got {cls!r}")
        vp = o.viewpoint if _has(o, "viewpoint") else None
        viewpoint = None
        if vp is not None and not _empty(vp):
            if not hasattr(vp, "_fieldnames"):
                raise AnnotationError(f"{ow}.viewpoint: expected a struct, got {type(vp).__name__}")
            viewpoint = {k: json_scalar(getattr(vp, k)) for k in vp._fieldnames}
        bbox = json_scalar(o.bbox) if _has(o, "bbox") else None
        if bbox is not None and not (isinstance(bbox, list) and len(bbox) == 4):
            raise AnnotationError(f"{ow}.bbox: expected [x1 y1 x2 y2], got {bbox!r:.60}")
        cad = _number(o.cad_index) if _has(o, "cad_index") else None
        objects.append(
            RawObject(
                index=i,
                category=cls,
                cad_index=int(cad) if cad is not None and cad >= 1 else None,
                bbox=bbox,
                truncated=_flag(o.truncated) if _has(o, "truncated") else None,
                occluded=_flag(o.occluded) if _has(o, "occluded") else None,
                difficult=_flag(o.difficult) if _has(o, "difficult") else None,
                viewpoint=viewpoint,
            )
        )
    return RawRecord(
        path=path,
        filename=filename,
        width=int(width) if width else None,
        height=int(height) if height else None,
        objects=tuple(objects),
    )
