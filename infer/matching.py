"""The one matching of estimates to labelled targets, shared by `c2f eval` (infer.evaluate: its
accuracies), `c2f calibrate` (the labels it fits) and the reliability report (infer.reliability).

In each image and category, estimates taken best first claim the nearest unclaimed target by
ADD when that ADD is below a gate (the category's diameter, the cuboid's diagonal): an estimate
far from every target (on an occluder, the background) or second on a target (a duplicate)
claims nothing.

The 2D rule of `c2f eval`'s confusions (pixel_owner_claims): an estimate's region in the image is
its cuboid's silhouette (cuboid_silhouette: the projected ADD keypoints' convex hull); the
image's pixels belong to the object visible there (owner_map: the visible masks, or without them
the targets' silhouettes painted far to near). An estimate lies on the object owning most of its
silhouette's pixels in the image, when that object owns at least MIN_PIXEL_SHARE of them. It is
needed because the 3D gate misses objects of a different size: a car estimate fitted to a
bus's pixels sits nearer the camera than the bus by about the ratio of their sizes (15 m for a
bus at 30 m), beyond the bus's gate (its 12.7 m diagonal), though it covers the bus's pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

from posecore import metrics
from posecore.camera import project
from posecore.cuboid import diagonal

__all__ = [
    "MIN_PIXEL_SHARE",
    "cuboid_silhouette",
    "detection_labels",
    "frame_labels",
    "match_to_targets",
    "owner_map",
    "pixel_owner_claims",
]

#: The share of an estimate's silhouette (its pixels inside the image) that one object's
#: visible pixels must hold for the estimate to lie on that object (a majority: then no other
#: object can hold as much).
MIN_PIXEL_SHARE = 0.5
#: Keypoints nearer the camera than this (metres, planar z) make a silhouette undefined (the
#: projection of a point at or behind the camera); such an estimate lies on no pixel.
MIN_DEPTH = 1e-6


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


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (M, 2) of points (N, 2), counter-clockwise in (u, v); empty (0, 2) when
    it has no area (fewer than 3 points, or all on a line). OpenCV picks the hull's points
    (cv2.convexHull on float32); their float64 coordinates are kept."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) < 3:
        return np.zeros((0, 2))
    idx = cv2.convexHull(pts.astype(np.float32), returnPoints=False)
    hull = pts[np.asarray(idx).reshape(-1)]
    u, v = hull[:, 0], hull[:, 1]
    area2 = float(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1)))  # 2 x signed area
    if len(hull) < 3 or abs(area2) <= 1e-12 * max(1.0, float(np.abs(hull).max()) ** 2):
        return np.zeros((0, 2))
    return hull if area2 > 0 else hull[::-1]


def cuboid_silhouette(cam_from_obj, K, keypoints, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: the pixel centres (integer (u, v), posecore.conventions) inside or on the
    convex hull of the keypoints (N, 3), object frame, projected by cam_from_obj (4, 4) and K
    (3, 3): the cuboid's silhouette for its 26 ADD keypoints. All False when a keypoint is not in
    front of the camera (z < MIN_DEPTH) or the hull is degenerate (zero area)."""
    h, w = shape
    out = np.zeros((h, w), bool)
    T = np.asarray(cam_from_obj, float)
    cam = np.asarray(keypoints, float) @ T[:3, :3].T + T[:3, 3]
    if not np.isfinite(cam).all() or (cam[:, 2] < MIN_DEPTH).any():
        return out
    hull = _hull(project(cam, K))
    if len(hull) < 3:
        return out
    u0, v0 = max(0, int(np.ceil(hull[:, 0].min()))), max(0, int(np.ceil(hull[:, 1].min())))
    u1, v1 = (
        min(w - 1, int(np.floor(hull[:, 0].max()))),
        min(h - 1, int(np.floor(hull[:, 1].max()))),
    )
    if u0 > u1 or v0 > v1:
        return out  # wholly outside the image
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1, dtype=float), np.arange(v0, v1 + 1, dtype=float))
    inside = np.ones(uu.shape, bool)
    a, b = hull, np.roll(hull, -1, axis=0)
    # a point is inside a counter-clockwise hull when it is left of (or on) every edge; the
    # tolerance keeps pixel centres exactly on an edge, whatever the rounding of the hull
    scale = 1e-9 * max(1.0, float(np.abs(hull).max()) ** 2)
    for (ax, ay), (bx, by) in zip(a, b, strict=True):
        inside &= (bx - ax) * (vv - ay) - (by - ay) * (uu - ax) >= -scale
    out[v0 : v1 + 1, u0 : u1 + 1] = inside
    return out


def owner_map(masks: dict[int, np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """(H, W) int: at each pixel the key of masks (object id -> (H, W) bool visible pixels)
    covering it, -1 where none does. Visible masks do not overlap; where given ones do (painted
    silhouettes), the later key in the dict's order wins, so pass them far to near."""
    out = np.full(shape, -1, dtype=np.int64)
    for key, m in masks.items():
        out[np.asarray(m, bool)] = key
    return out


def pixel_owner_claims(
    silhouettes: list[np.ndarray], owner: np.ndarray, claimable: set[int],
    min_share: float = MIN_PIXEL_SHARE,
) -> list[tuple[int, float] | None]:  # fmt: skip
    """The 2D rule of the module docstring, estimates in the given order (best first): each
    silhouette (H, W) bool lies on the owner (owner_map) holding most of its pixels, when that
    owner holds at least min_share of them; it claims that object when the object is in
    `claimable` and not yet claimed by an earlier silhouette. Returns, per silhouette,
    (object id, its share of the silhouette's pixels) or None: no pixel in the image, no
    majority owner, or an owner that is not claimable (an object of the estimate's own
    category, an occluder) or already claimed."""
    free = set(claimable)
    out: list[tuple[int, float] | None] = []
    for sil in silhouettes:
        ids = owner[np.asarray(sil, bool)]
        if ids.size == 0:
            out.append(None)
            continue
        keys, counts = np.unique(ids, return_counts=True)
        best = int(np.argmax(np.where(keys >= 0, counts, -1)))
        key, share = int(keys[best]), float(counts[best] / ids.size)
        if key < 0 or share < min_share or key not in free:
            out.append(None)
            continue
        free.discard(key)
        out.append((key, share))
    return out
