"""The one matching of estimates to labelled targets, shared by `c2f eval` (infer.evaluate: its
accuracies), `c2f calibrate` (the labels it fits) and the reliability report (infer.reliability).

In each image and category, estimates taken best first claim the nearest unclaimed target by
ADD when that ADD is below a gate (the category's diameter, the cuboid's diagonal): an estimate
far from every target (on an occluder, the background) or second on a target (a duplicate)
claims nothing.
"""

from __future__ import annotations

import numpy as np

from posecore import metrics
from posecore.cuboid import diagonal

__all__ = ["detection_labels", "frame_labels", "match_to_targets"]


def match_to_targets(
    pred_poses, gt_poses, keypoints, max_add: float, symmetry: str = "none"
) -> list[tuple[int, float] | None]:
    """The matching gate of the module docstring: predictions (cam_from_obj (4, 4) each, best
    confidence first) claim in turn the nearest unclaimed ground truth (cam_from_obj (4, 4)
    each) by ADD, when that ADD is below max_add (dataset units). Returns, per prediction,
    (index of the ground truth it claimed, that ADD), or None (a false positive or a
    duplicate)."""
    out: list[tuple[int, float] | None] = []
    free = list(range(len(gt_poses)))
    for T in pred_poses:
        if not free:
            out.append(None)
            continue
        gts = np.stack([gt_poses[j] for j in free])
        adds = metrics.add_error(np.broadcast_to(T, gts.shape), gts, keypoints, symmetry)
        if not (np.isfinite(adds) & (adds < max_add)).any():
            out.append(None)  # nowhere near any remaining target: a false positive
            continue
        k = int(np.nanargmin(adds))
        out.append((free.pop(k), float(adds[k])))
    return out


def detection_labels(
    estimates, targets: list[np.ndarray], keypoints: np.ndarray, symmetry: str = "none"
) -> list[int]:
    """1 for each estimate (in the given order, best first) that claims a target under the
    eval's matching gate (match_to_targets, at the category's diameter), else 0.
    estimates: objects with .cam_from_obj (4, 4); targets: cam_from_obj (4, 4) each."""
    diameter = diagonal(keypoints.min(0), keypoints.max(0))
    claims = match_to_targets([e.cam_from_obj for e in estimates], targets, keypoints, diameter,
                              symmetry)  # fmt: skip
    return [0 if j is None else 1 for j in claims]


def frame_labels(estimates, frame, info, kps: dict) -> list[tuple[str, list, list[int]]]:
    """[(category, its estimates in the given order, their detection_labels)] for one labelled
    image (records.FrameRecord `frame` of dataset `info`): each category of `kps` (name ->
    ADD keypoints) that has an estimate, against that category's targets (role "target", or
    every object of a dataset without roles)."""
    out = []
    for cat in sorted({e.category for e in estimates} & set(kps)):
        mine = [e for e in estimates if e.category == cat]
        targets = [o.cam_from_obj for o in frame.objects
                   if (o.c2f is None or o.c2f.role == "target")
                   and info.category_of(o.obj_id) == cat]  # fmt: skip
        out.append((cat, mine, detection_labels(mine, targets, kps[cat],
                                                info.categories[cat].symmetry)))  # fmt: skip
    return out
