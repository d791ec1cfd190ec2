"""The labels a derived copy may keep (issue #27, class 7): `c2f check`'s own projection test,
run on a copy's object before the copy is written.

A derived dataset (`c2f augment`'s zoomed copies) must pass `c2f check`, so an object keeps
its pose label in a copy only where check would accept that label against the copy's full
mask; `c2f augment` asks where its own estimate (mask fidelity) cannot judge: on empty masks.
Check's test is `datasets.check._Checker._check_projection` (the one definition: the object's
model, or without one its category cuboid, rasterized at the pose under the copy's K; IoU
with the full mask >= check's threshold, or cuboid coverage); `ProjectionTest` runs that very
method on a checker of the source dataset, whose models/ and dataset.json the copy shares
(models/ hard-linked, the same obj_ids and categories), and reads its verdict.

Its one case that matters in practice: a silhouette that the resampling moved off the canvas
(an empty full mask) while the model still reaches into the frame (a few pixels of a label
that was exact to a source pixel, enlarged 10x): IoU 0, the label is dropped. A neighbour
moved wholly off the canvas projects nowhere in the frame either: check scores the empty
projection against the empty mask as 1.0, and the label is kept (it is exact).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.check import (
    MIN_CUBOID_COVERAGE_APPROXIMATE,
    MIN_IOU,
    MIN_IOU_APPROXIMATE,
    _Checker,
)
from datasets.provenance import generator_chain
from posecore.records import C2FInfo, DatasetInfo, ObjectRecord

__all__ = ["ProjectionTest"]


class ProjectionTest:
    """`c2f check`'s projection test of labels against full masks, for copies of the dataset
    at `root` (dataset.json `info`) that share its models/ and dataset.json."""

    def __init__(self, root: str | Path, info: DatasetInfo):
        # The thresholds `_Checker.run` picks: a derived dataset's generator chain holds its
        # source's, so an approximate-models source gives approximate-models copies.
        approximate = any(
            bool(g.get("approximate_models")) for g in generator_chain(info.generator)
        )
        self._checker = _Checker(
            Path(root), True, None, MIN_IOU_APPROXIMATE if approximate else MIN_IOU
        )
        self._checker.info = info
        if approximate:
            self._checker.min_coverage = MIN_CUBOID_COVERAGE_APPROXIMATE
        # Loads every model of models/ as check does (a defect of the source's models is
        # check's business on the source; the copy then falls back to the cuboid as check would).
        self._checker._check_models()
        self._checker.report.defects.clear()

    def passes(
        self,
        obj_id: int,
        c2f: C2FInfo | None,
        cam_from_obj: np.ndarray,
        K: np.ndarray,
        full: np.ndarray,
    ) -> bool:
        """Whether check accepts the label `cam_from_obj` (4, 4) of object `obj_id` (its
        scene_gt_c2f entry `c2f`: a legacy `scale` extra applies) under the copy's K (3, 3)
        against its full mask `full` (H, W) bool. An object check does not know (no model and
        no category in dataset.json) passes, as check passes it."""
        report = self._checker.report
        before = len(report.defects)
        obj = ObjectRecord(int(obj_id), cam_from_obj, None, c2f)
        self._checker._check_projection(Path("copy"), 0, 0, obj, K, full)
        failed = len(report.defects) > before
        del report.defects[before:]
        report.projections.clear()
        return not failed
