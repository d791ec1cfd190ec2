"""Pixel-value augmentations of training images: colour jitter and the camera-like ops
(grayscale, Gaussian blur, sensor noise, JPEG round trip) that `photometric` applies with
augment's probabilities.

Each is RGB uint8 (H, W, 3) -> RGB uint8 (H, W, 3), same shape, and changes pixel values only,
never the geometry, so K, poses, masks and vertex labels stay exact. Used by
`train.data.ObjectSampleDataset`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from train.config import AugmentConfig

__all__ = ["add_noise", "blur", "color_jitter", "grayscale", "jpeg_roundtrip", "photometric"]


def color_jitter(
    rgb: np.ndarray,
    rng: np.random.Generator,
    brightness: float,
    contrast: float,
    saturation: float,
    hue: float,
) -> np.ndarray:
    """Random brightness, contrast, saturation (factors in [1 - x, 1 + x]) and hue shift (in
    [-x, x] turns), in that order, on RGB uint8 (H, W, 3) -> RGB uint8 (H, W, 3)."""
    img = rgb.astype(np.float32)
    if brightness > 0:
        img *= rng.uniform(1 - brightness, 1 + brightness)
    if contrast > 0:
        grey = (img @ np.array([0.299, 0.587, 0.114], np.float32)).mean()
        img = grey + (img - grey) * rng.uniform(1 - contrast, 1 + contrast)
    if saturation > 0:
        grey = (img @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
        img = grey + (img - grey) * rng.uniform(1 - saturation, 1 + saturation)
    img = np.clip(img, 0, 255)
    if hue > 0:
        hsv = cv2.cvtColor(img.astype(np.uint8), cv2.COLOR_RGB2HSV_FULL)
        shift = int(round(rng.uniform(-hue, hue) * 256))
        hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + shift) % 256).astype(np.uint8)
        return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)
    return (img + 0.5).astype(np.uint8)


# Photometric ops: RGB uint8 (H, W, 3) -> RGB uint8 (H, W, 3), same shape; they change pixel
# values only, never the geometry, so K, poses, masks and vertex labels stay exact.


def grayscale(rgb: np.ndarray) -> np.ndarray:
    """Luma Y = 0.299 R + 0.587 G + 0.114 B (OpenCV's, rounded) in all three channels."""
    y = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    return np.repeat(y[:, :, None], 3, axis=2)


def blur(rgb: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of standard deviation `sigma` pixels (> 0; kernel about 6 sigma wide,
    borders reflected), per channel."""
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma: expected a number > 0, got {sigma!r}")
    return cv2.GaussianBlur(np.ascontiguousarray(rgb), (0, 0), sigmaX=float(sigma))


def add_noise(rgb: np.ndarray, rng: np.random.Generator, std: float) -> np.ndarray:
    """Sensor noise: independent Gaussian noise of standard deviation `std` in 0-255 pixel
    units per pixel and channel, rounded and clipped to [0, 255]."""
    if not (math.isfinite(std) and std >= 0):
        raise ValueError(f"std: expected a number >= 0, got {std!r}")
    noise = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(std)
    return np.clip(rgb.astype(np.float32) + noise + 0.5, 0, 255).astype(np.uint8)


def jpeg_roundtrip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """Encode as JPEG at `quality` (1-100, OpenCV's encoder, 4:2:0 chroma) and decode again:
    blocking, ringing and chroma bleeding as in compressed photos. Deterministic."""
    q = int(quality)
    if q != quality or not 1 <= q <= 100:
        raise ValueError(f"quality: expected an integer in [1, 100], got {quality!r}")
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, q])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def photometric(rgb: np.ndarray, rng: np.random.Generator, a: AugmentConfig) -> np.ndarray:
    """The camera-like ops of `a` in the order light meets a sensor: grayscale (grayscale_p),
    blur (blur_p, sigma uniform in blur_sigma), sensor noise (noise_p, std uniform in
    noise_std), JPEG (jpeg_p, quality uniform in jpeg_quality). RGB uint8 (H, W, 3) in and
    out. An op with probability 0 draws nothing from `rng` (defaults keep the stream)."""
    if a.grayscale_p > 0 and rng.uniform() < a.grayscale_p:
        rgb = grayscale(rgb)
    if a.blur_p > 0 and rng.uniform() < a.blur_p:
        rgb = blur(rgb, float(rng.uniform(a.blur_sigma[0], a.blur_sigma[1])))
    if a.noise_p > 0 and rng.uniform() < a.noise_p:
        rgb = add_noise(rgb, rng, float(rng.uniform(a.noise_std[0], a.noise_std[1])))
    if a.jpeg_p > 0 and rng.uniform() < a.jpeg_p:
        lo, hi = a.jpeg_quality
        rgb = jpeg_roundtrip(rgb, int(rng.integers(int(lo), int(hi) + 1)))
    return rgb
