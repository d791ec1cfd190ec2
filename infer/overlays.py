"""Pictures of predictions: cuboid wireframes and axes over the image (beside the ground truth
when known), the per-pixel object score map, and the multi-object assignment."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from posecore import camera, records

#: the 12 edges of a box as index pairs into its 8 corners (x fastest)
_EDGES = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
]
#: estimates whose calibrated probability is below this are drawn as unconfident
CONFIDENT = 0.5
_UNSURE = (170, 170, 170)
_PALETTE = [(230, 25, 75), (60, 180, 75), (255, 225, 25), (0, 130, 200), (245, 130, 48),
            (145, 30, 180), (70, 240, 240), (240, 50, 230)]  # fmt: skip


def draw_cuboid(
    rgb: np.ndarray, cam_from_obj, K, lower, upper, color, axes: bool = True, thickness: int = 2
) -> None:
    """Draw the cuboid [lower, upper] (object frame) at pose cam_from_obj (4, 4) on rgb (in
    place); axes x red, y green, z blue from the object origin, half the cuboid's size."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    corners = np.array([[(lo, hi)[i & 1][0], (lo, hi)[(i >> 1) & 1][1], (lo, hi)[(i >> 2) & 1][2]]
                        for i in range(8)])  # fmt: skip
    T = np.asarray(cam_from_obj, float)
    pc = corners @ T[:3, :3].T + T[:3, 3]
    if np.any(pc[:, 2] <= 1e-6):
        return
    uv = camera.project(pc, K)
    for a, b in _EDGES:
        cv2.line(rgb, tuple(np.round(uv[a]).astype(int)), tuple(np.round(uv[b]).astype(int)),
                 color, thickness, cv2.LINE_AA)  # fmt: skip
    if axes:
        L = 0.5 * float(np.max(hi - lo))
        pts = np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]]) @ T[:3, :3].T + T[:3, 3]
        if np.all(pts[:, 2] > 1e-6):
            q = np.round(camera.project(pts, K)).astype(int)
            for k, c in enumerate([(255, 0, 0), (0, 255, 0), (0, 0, 255)], start=1):
                cv2.line(rgb, tuple(q[0]), tuple(q[k]), c, 2, cv2.LINE_AA)


def _heat(values: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    v = np.nan_to_num(values, nan=0.0)
    lo, hi = np.percentile(v, 1), np.percentile(v, 99)
    u8 = np.clip(255 * (v - lo) / max(hi - lo, 1e-6), 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(u8, cv2.COLORMAP_VIRIDIS)[..., ::-1]
    return cv2.resize(img, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)


def _to_image(map_hw: np.ndarray, prep, out_size: tuple[int, int]) -> np.ndarray:
    """A feature-map-sized picture cropped to the image part of the canvas, resized to it."""
    stride = 8
    H, W = out_size
    left, top = prep.offset
    big = cv2.resize(map_hw, (map_hw.shape[1] * stride, map_hw.shape[0] * stride),
                     interpolation=cv2.INTER_NEAREST)  # fmt: skip
    w, h = round(W * prep.scale), round(H * prep.scale)
    crop = big[top : top + h, left : left + w]
    return cv2.resize(crop, (W, H), interpolation=cv2.INTER_NEAREST)


def write_overlay(
    path: str | Path,
    rgb: np.ndarray,
    K: np.ndarray,
    estimates,
    cuboids: dict[str, tuple],
    prep,
    models,
    gt: list[tuple[str, np.ndarray]] | None = None,
) -> None:
    """One PNG: [predictions | ground truth] over the image, then [score map | assignment].
    An estimate with a calibrated probability (extra["probability"]) under CONFIDENT is drawn
    thin and grey, without axes, and every probability is printed beside the score."""
    H, W = rgb.shape[:2]
    pred = rgb.copy()
    for i, e in enumerate(estimates):
        lo, hi = cuboids[e.category]
        p = e.extra.get("probability")
        sure = p is None or p >= CONFIDENT
        color = _PALETTE[i % len(_PALETTE)] if sure else _UNSURE
        draw_cuboid(pred, e.cam_from_obj, K, lo, hi, color, axes=sure, thickness=2 if sure else 1)
        T = e.cam_from_obj
        uv = camera.project(T[None, :3, 3], K)[0] if T[2, 3] > 0 else (5.0, 15.0)
        label_at = (int(uv[0]) + 4, int(uv[1]) - 4)
        text = f"{e.category} {e.score:.0f}" + ("" if p is None else f" p{p:.2f}")
        font = cv2.FONT_HERSHEY_SIMPLEX
        cv2.putText(pred, text, label_at, font, 0.45, color, 1, cv2.LINE_AA)
    truth = rgb.copy()
    for cat, T in gt or []:
        if cat in cuboids:
            draw_cuboid(truth, T, K, *cuboids[cat], (255, 255, 255))
    # Object evidence per pixel: the best vertex score over clutter, max over categories.
    fmap = prep.feature_map
    C, h, w = fmap.shape
    f = fmap.reshape(C, -1)
    evidence = np.max(np.stack([
        ((m.vertex_features @ f).max(0).values - m.clutter @ f).numpy() for m in models
    ]), axis=0).reshape(h, w)  # fmt: skip
    score_img = _heat(_to_image(evidence.astype(np.float32), prep, (H, W)), (H, W))
    assign = np.zeros((h, w, 3), np.uint8)
    for i, e in enumerate(estimates):
        assign[e.mask] = _PALETTE[i % len(_PALETTE)]
    assign_img = (0.5 * _to_image(assign, prep, (H, W)) + 0.5 * rgb).astype(np.uint8)
    top_row = np.hstack([pred, truth])
    bottom = np.hstack([score_img, assign_img])
    records.write_rgb(path, np.vstack([top_row, bottom]))
