"""A fitted calibration (`c2f calibrate`, infer.calibrate): the file, its features, and the
probability it gives an estimate; found and loaded for the predictor (infer.predictor).

A module apart from the command so that the predictor, which applies a calibration, and
`c2f calibrate`, which runs the predictor to fit one, do not import each other.

The file (docs/design.md "Predictions and metrics"):

    {schema: "c2f-calibration/1", features: [evidence_cells, mean_margin, log_cells],
     mean (3), std (3), weights (3), intercept, fitted_on: {...}}
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from posecore import records

FEATURES = ("evidence_cells", "mean_margin", "log_cells")
SCHEMA = "c2f-calibration/1"


def features(extra: dict) -> np.ndarray:
    """(3,) FEATURES of one estimate from its Estimate.extra (evidence_explained,
    silhouette_cells)."""
    cells = max(float(extra["silhouette_cells"]), 1.0)
    ev = float(extra["evidence_explained"])
    return np.array([ev / 100.0, ev / cells, math.log(cells)])


@dataclass
class Calibration:
    """A fitted logistic model: probability = sigmoid(w . (x - mean) / std + b)."""

    mean: list[float]
    std: list[float]
    weights: list[float]
    intercept: float
    fitted_on: dict
    features: tuple[str, ...] = FEATURES
    schema: str = SCHEMA

    def probability(self, extra: dict) -> float:
        """The probability that the estimate with this Estimate.extra is a real object."""
        z = (features(extra) - np.asarray(self.mean)) / np.asarray(self.std)
        logit = float(z @ np.asarray(self.weights)) + self.intercept
        return float(1.0 / (1.0 + math.exp(-logit)))

    def to_json(self) -> dict:
        d = asdict(self)
        d["features"] = list(self.features)
        return d

    @staticmethod
    def read(path: str | Path) -> Calibration:
        """A calibration file; RecordError naming the file and the field at fault."""
        data = records.read_json(path)
        where = str(path)
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            got = data.get("schema") if isinstance(data, dict) else type(data).__name__
            raise records.RecordError(f"{where}.schema: expected {SCHEMA!r}, got {got!r}")
        if tuple(data.get("features", ())) != FEATURES:
            raise records.RecordError(
                f"{where}.features: expected {list(FEATURES)}, got {data.get('features')!r}"
            )
        for key in ("mean", "std", "weights"):
            v = data.get(key)
            ok = isinstance(v, list) and len(v) == len(FEATURES)
            ok = ok and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
            if not ok or (key == "std" and min(v) <= 0):
                raise records.RecordError(
                    f"{where}.{key}: expected {len(FEATURES)} finite numbers"
                    f"{' > 0' if key == 'std' else ''}, got {v!r}"
                )
        b = data.get("intercept")
        if not isinstance(b, int | float) or not math.isfinite(b):
            raise records.RecordError(f"{where}.intercept: expected a finite number, got {b!r}")
        return Calibration(data["mean"], data["std"], data["weights"], float(b),
                           data.get("fitted_on", {}))  # fmt: skip


def default_path(checkpoint: str | Path) -> Path:
    """Where `c2f calibrate` writes, and `c2f infer` looks for, a checkpoint's calibration."""
    p = Path(checkpoint)
    return p.with_name(p.stem + ".calibration.json")


def calibration_path(checkpoint: str | Path, calibration: str | None) -> Path | None:
    """The calibration file that config `calibration` means for this checkpoint: '' = the file
    beside the checkpoint (`default_path`) when present, else None; None = none; a path must
    exist (ValueError naming `calibration`)."""
    if calibration is None:
        return None
    if calibration == "":
        path = default_path(checkpoint)
        return path if path.is_file() else None
    path = Path(calibration)
    if not path.is_file():
        raise ValueError(f"calibration: {path} not found (c2f calibrate writes one)")
    return path


def load_calibration(
    checkpoint: str | Path, calibration: str | None
) -> tuple[Calibration | None, Path | None]:
    """(Calibration or None, its path or None) for config `calibration` (`calibration_path`);
    RecordError names a malformed file."""
    path = calibration_path(checkpoint, calibration)
    return (None, None) if path is None else (Calibration.read(path), path)
