"""What `c2f check` reports (datasets.check): each `Defect` (a file relative to the dataset
root and what is wrong with it) and the `CheckReport` of a run, with its one-line OK summary
or its defect list."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CheckReport", "Defect"]


@dataclass(frozen=True)
class Defect:
    """One problem of a dataset: the file (relative to the dataset root) and what is wrong."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass
class CheckReport:
    """The outcome of `run_check`: defects and what was looked at."""

    root: str
    defects: list[Defect] = field(default_factory=list)
    splits: int = 0
    scenes: int = 0
    images: int = 0
    objects: int = 0
    labelled: int = 0
    masks: int = 0
    #: (kind "model IoU" | "cuboid coverage", score) per projected object.
    projections: list[tuple[str, float]] = field(default_factory=list)
    #: remarks on the dataset as a whole (e.g. "no amodal masks in this dataset"), not defects.
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.defects

    def format(self) -> str:
        """The OK line, or the defect report (one defect per line)."""
        if self.ok:
            figures = []
            for kind in ("model IoU", "cuboid coverage"):
                s = [v for k, v in self.projections if k == kind]
                if s:
                    figures.append(
                        f"labels vs masks: {kind} min {min(s):.3f}, median "
                        f"{float(np.median(s)):.3f} over {len(s)} object(s)"
                    )
            tail = "; " + "; ".join(figures + self.notes) if figures or self.notes else ""
            return (
                f"c2f check {self.root}: OK ({self.splits} split(s), {self.scenes} scene(s), "
                f"{self.images} image(s), {self.objects} object(s) of which {self.labelled} "
                f"labelled, {self.masks} mask file(s){tail})"
            )
        lines = [f"c2f check {self.root}: {len(self.defects)} defect(s)"]
        lines += [f"  {d}" for d in self.defects]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)
