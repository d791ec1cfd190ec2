"""Checks of the values read from JSON: each returns the value or raises RecordError naming
the file, the field (`where.key`) and what was expected."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from posecore.records.files import RecordError

__all__ = []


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
