"""Image-space label transforms: resize, crop, pad, flip, scale and shift an image together with
its camera, object poses and masks, keeping every label exact.

A `LabelledImage` is one RGB image, its intrinsics K (3, 3), one `cam_from_obj` (4, 4) per
object (metres; None for an unlabelled object) and optional per-object masks. Each function
returns a new `LabelledImage`; inputs are never modified.

Two kinds of transform:

* K-changing (`resize`, `crop`, `pad`, `hflip`): the camera changes, the 3D scene does not;
  poses are unchanged (except for the mirror of `hflip`) and K follows the pixel grid exactly
  (posecore.camera.Intrinsics; pixel centres u' = (u + 0.5) * s - 0.5 under resizing).
* Scene-changing (`scale_translate`, `scale_about`, `scale_augment`, `random_translate`): K and
  the canvas stay; the image content is scaled by 1/s and shifted, uncovered pixels are filled
  from a texture, and each object is moved so that it looks the same relative to its own
  viewing ray: through the PASCAL3D+ viewpoint under the real K (posecore.pascal3d, docs/method.md
  sections 3 and 7) the origin pixel (px, py) moves with the content, the distance becomes
  d' = d * s exactly and the angles (azimuth, elevation, theta) are kept. The labels then
  project onto the transformed object up to perspective effects (the object's depth extent
  relative to d, times |1 - 1/s|).

Pixels follow posecore.conventions: integer (u, v) is a pixel centre. Masks move with the same
exact geometry: `crop`, `pad` and `hflip` copy mask pixels; `resize` and the scene-changing
transforms resample by coverage (the share of an output pixel's footprint that the mask
covers, with the filter used for RGB, over one half), which follows the true silhouette
more closely than nearest-neighbour sampling (about half the boundary error when shrinking).
Visible masks stay disjoint (a pixel goes to the visible mask covering most of it) and inside
their object's full mask.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from posecore import pascal3d
from posecore.camera import Intrinsics
from posecore.checks import as_array, check_positive

__all__ = [
    "LabelledImage",
    "crop",
    "hflip",
    "hflip_vertex_labels",
    "origin_pixel",
    "pad",
    "random_translate",
    "resize",
    "scale_about",
    "scale_augment",
    "scale_translate",
    "stratified_uniform",
]

MaskList = list[np.ndarray | None]


@dataclass(frozen=True)
class LabelledImage:
    """One image with its camera and per-object labels.

    Attributes:
        rgb: (H, W, 3) uint8 image.
        K: (3, 3) float64 intrinsics of this image (pixels).
        cam_from_obj: one (4, 4) float64 pose per object (metres), None when unlabelled.
        masks: None, or one full (amodal) silhouette (H, W) bool per object (None entries for
            objects without a mask).
        masks_visib: None, or one visible mask (H, W) bool per object (None entries allowed).
    """

    rgb: np.ndarray
    K: np.ndarray
    cam_from_obj: list[np.ndarray | None]
    masks: MaskList | None = None
    masks_visib: MaskList | None = None

    def __post_init__(self) -> None:
        rgb = as_array(self.rgb, "rgb", (None, None, 3), dtype=None)
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb: expected dtype uint8, got {rgb.dtype}")
        H, W = rgb.shape[:2]
        if H == 0 or W == 0:
            raise ValueError(f"rgb: expected a non-empty image, got shape {rgb.shape}")
        object.__setattr__(self, "rgb", rgb)
        object.__setattr__(self, "K", as_array(self.K, "K", (3, 3)))
        poses: list[np.ndarray | None] = []
        for i, T in enumerate(self.cam_from_obj):
            poses.append(None if T is None else as_array(T, f"cam_from_obj[{i}]", (4, 4)))
        object.__setattr__(self, "cam_from_obj", poses)
        for name in ("masks", "masks_visib"):
            masks = getattr(self, name)
            if masks is None:
                continue
            if len(masks) != len(poses):
                raise ValueError(
                    f"{name}: expected one entry per object ({len(poses)}), got {len(masks)}"
                )
            checked: MaskList = []
            for i, m in enumerate(masks):
                if m is None:
                    checked.append(None)
                    continue
                m = np.asarray(m)
                if m.shape != (H, W):
                    raise ValueError(f"{name}[{i}]: expected shape ({H}, {W}), got {m.shape}")
                checked.append(m.astype(bool, copy=False))
            object.__setattr__(self, name, checked)

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def n_objects(self) -> int:
        return len(self.cam_from_obj)


# --------------------------------------------------------------------------- helpers


def _intrinsics(img: LabelledImage) -> Intrinsics:
    return Intrinsics.from_K(img.K, img.width, img.height)


def _nearest_index(n_dst: int, scale: float, offset: float, n_src: int):
    """Source index (n_dst,) and validity of dst pixels whose pre-image is src = scale*dst+offset.

    The nearest source centre is floor(src + 0.5); it is inside the image iff the pre-image
    lies in the source's extent [-0.5, n_src - 0.5).
    """
    src = scale * np.arange(n_dst, dtype=np.float64) + offset
    idx = np.floor(src + 0.5).astype(np.int64)
    valid = (idx >= 0) & (idx < n_src)
    return np.clip(idx, 0, n_src - 1), valid


def _map_masks(
    masks: MaskList | None, rows: tuple[np.ndarray, np.ndarray], cols: tuple[np.ndarray, np.ndarray]
) -> MaskList | None:
    """Masks by exact pixel indexing (integer shifts: crop, pad)."""
    if masks is None:
        return None
    (ri, rv), (ci, cv) = rows, cols
    keep = rv[:, None] & cv[None, :]
    return [None if m is None else m[ri[:, None], ci[None, :]] & keep for m in masks]


def _resample_masks(
    img: LabelledImage, coverage: Callable[[np.ndarray], np.ndarray]
) -> tuple[MaskList | None, MaskList | None]:
    """Full and visible masks through `coverage` (float32 (H, W) in [0, 1] -> (H', W')).

    A full mask keeps the pixels covered more than half. A visible pixel goes to the visible
    mask covering it most, if more than half (so disjoint masks stay disjoint), and only
    inside the object's new full mask.
    """
    full: MaskList | None = None
    if img.masks is not None:
        full = [None if m is None else coverage(m.astype(np.float32)) > 0.5 for m in img.masks]
    if img.masks_visib is None:
        return full, None
    covs = [None if m is None else coverage(m.astype(np.float32)) for m in img.masks_visib]
    present = [c for c in covs if c is not None]
    winner = np.argmax(np.stack(present), axis=0) if present else None
    vis: MaskList = []
    k = 0
    for i, c in enumerate(covs):
        if c is None:
            vis.append(None)
            continue
        v = (c > 0.5) & (winner == k)
        k += 1
        f = full[i] if full is not None else None
        vis.append(v & f if f is not None else v)
    return full, vis


def _check_texture(texture, height: int, width: int, name: str = "texture") -> np.ndarray:
    tex = as_array(texture, name, (height, width, 3), dtype=None)
    if tex.dtype != np.uint8:
        raise ValueError(f"{name}: expected dtype uint8, got {tex.dtype}")
    return tex


def _check_int(value, name: str, positive: bool = False) -> int:
    if isinstance(value, bool) or int(value) != value or (positive and value <= 0):
        want = "a positive integer" if positive else "an integer"
        raise ValueError(f"{name}: expected {want}, got {value!r}")
    return int(value)


def origin_pixel(cam_from_obj, K) -> np.ndarray:
    """(2,) pixel of the object origin: K t / t_z for cam_from_obj (4, 4), K (3, 3)."""
    T = as_array(cam_from_obj, "cam_from_obj", (4, 4))
    K = as_array(K, "K", (3, 3))
    if T[2, 3] <= 0:
        raise ValueError(
            f"cam_from_obj: expected the object in front of the camera, got t = {T[:3, 3]}"
        )
    uvw = K @ T[:3, 3]
    return uvw[:2] / uvw[2]


# --------------------------------------------------------------------------- K-changing


def resize(img: LabelledImage, width: int, height: int) -> LabelledImage:
    """Resize the whole image to (width, height) pixels; K follows, poses are unchanged.

    RGB uses area averaging when shrinking and bilinear interpolation otherwise (both map
    pixel centres as u' = (u + 0.5) * sx - 0.5, as `Intrinsics.resized` does).
    """
    width = _check_int(width, "width", positive=True)
    height = _check_int(height, "height", positive=True)
    K = _intrinsics(img).resized(width, height).K
    shrink = width < img.width or height < img.height
    interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    rgb = cv2.resize(img.rgb, (width, height), interpolation=interp)
    masks, masks_visib = _resample_masks(
        img, lambda m: cv2.resize(m, (width, height), interpolation=interp)
    )
    return LabelledImage(rgb, K, list(img.cam_from_obj), masks, masks_visib)


def crop(img: LabelledImage, x0: int, y0: int, width: int, height: int, fill=None) -> LabelledImage:
    """The (width, height) window whose top-left pixel is (x0, y0) of `img`.

    The window may extend beyond the image (negative offsets included): those pixels are
    zeros, or taken from `fill` (height, width, 3) uint8, an image of the window's size;
    masks are False there. K: cx' = cx - x0, cy' = cy - y0; poses are unchanged.
    """
    x0, y0 = _check_int(x0, "x0"), _check_int(y0, "y0")
    width = _check_int(width, "width", positive=True)
    height = _check_int(height, "height", positive=True)
    if fill is None:
        rgb = np.zeros((height, width, 3), np.uint8)
    else:
        rgb = _check_texture(fill, height, width, "fill").copy()
    xa, ya = max(x0, 0), max(y0, 0)
    xb, yb = min(x0 + width, img.width), min(y0 + height, img.height)
    if xa < xb and ya < yb:
        rgb[ya - y0 : yb - y0, xa - x0 : xb - x0] = img.rgb[ya:yb, xa:xb]
    rows = _nearest_index(height, 1.0, float(y0), img.height)
    cols = _nearest_index(width, 1.0, float(x0), img.width)
    K = _intrinsics(img).cropped(x0, y0, width, height).K
    return LabelledImage(
        rgb,
        K,
        list(img.cam_from_obj),
        _map_masks(img.masks, rows, cols),
        _map_masks(img.masks_visib, rows, cols),
    )


def pad(
    img: LabelledImage, left: int, top: int, right: int, bottom: int, fill=None
) -> LabelledImage:
    """Add borders of the given widths (pixels, >= 0); `fill` as in `crop` (the padded size)."""
    for name, v in (("left", left), ("top", top), ("right", right), ("bottom", bottom)):
        if _check_int(v, name) < 0:
            raise ValueError(f"{name}: expected an integer >= 0, got {v!r}")
    return crop(img, -left, -top, img.width + left + right, img.height + top + bottom, fill=fill)


_MIRROR_X = np.diag([-1.0, 1.0, 1.0])


def hflip(img: LabelledImage) -> LabelledImage:
    """Mirror the image left-right: u' = W - 1 - u.

    K' has cx' = W - 1 - cx (fx, fy, cy unchanged). Each pose becomes that of the MIRRORED
    object, the object reflected about its own x = 0 plane (the category frame's left-right
    plane, posecore.conventions): R' = F R M, t' = F t with F = M = diag(-1, 1, 1). A point X
    of the mirrored object, i.e. the original's point M X, lands on the flipped pixel of where
    M X was seen: K' (R' X + t') ~ flip(K (R M X + t)). This is the exact label of the flipped
    image when the category is left-right symmetric about x = 0 (cars, chairs, ...); for an
    asymmetric object it is the label of its mirror image. The pose stays a proper rotation.

    Vertex-indexed labels (e.g. per-vertex pixels of the neural mesh computed before the flip)
    re-index with `hflip_vertex_labels` and posecore.cuboid.mirror_vertex_map(mesh, axis=0).
    """
    W = img.width
    K = img.K.copy()
    K[0, 2] = (W - 1) - K[0, 2]
    K[0, 1] = -K[0, 1]  # a skewed K stays consistent under the flip of u
    poses: list[np.ndarray | None] = []
    for T in img.cam_from_obj:
        if T is None:
            poses.append(None)
            continue
        T2 = np.eye(4)
        T2[:3, :3] = _MIRROR_X @ T[:3, :3] @ _MIRROR_X
        T2[:3, 3] = _MIRROR_X @ T[:3, 3]
        poses.append(T2)

    def flip(masks: MaskList | None) -> MaskList | None:
        if masks is None:
            return None
        return [None if m is None else np.ascontiguousarray(m[:, ::-1]) for m in masks]

    return LabelledImage(
        np.ascontiguousarray(img.rgb[:, ::-1]), K, poses, flip(img.masks), flip(img.masks_visib)
    )


def hflip_vertex_labels(uv, visible, width: int, vertex_map) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex labels of the flipped image from those of the original.

    Under `hflip`, vertex i of the mirrored object is the original's vertex vertex_map[i]
    (posecore.cuboid.mirror_vertex_map(mesh, axis=0)), seen at the flipped pixel.

    Args:
        uv: (V, 2) pixel of each vertex in the original image.
        visible: (V,) bool visibility of each vertex in the original image.
        width: the image width W (pixels).
        vertex_map: (V,) int mirror vertex index.

    Returns:
        (uv' (V, 2), visible' (V,)) with uv'[i] = (W - 1 - u[m[i]], v[m[i]]).
    """
    uv = as_array(uv, "uv", (None, 2))
    vis = np.asarray(visible, dtype=bool)
    if vis.shape != (uv.shape[0],):
        raise ValueError(f"visible: expected shape ({uv.shape[0]},), got {vis.shape}")
    m = np.asarray(vertex_map)
    if m.shape != (uv.shape[0],) or m.dtype.kind not in "iu":
        raise ValueError(
            f"vertex_map: expected integers of shape ({uv.shape[0]},), got {m.dtype} {m.shape}"
        )
    if m.size and (m.min() < 0 or m.max() >= uv.shape[0]):
        raise ValueError(f"vertex_map: expected indices in [0, {uv.shape[0] - 1}]")
    width = _check_int(width, "width", positive=True)
    out = uv[m].copy()
    out[:, 0] = (width - 1) - out[:, 0]
    return out, vis[m].copy()


# --------------------------------------------------------------------------- scene-changing


def scale_translate(img: LabelledImage, s: float, src_uv, dst_uv, texture) -> LabelledImage:
    """Scale the image content by 1/s and move source pixel `src_uv` to `dst_uv`.

    A pixel u maps to u' = dst + (u - src) / s (s > 1 shrinks the content: the scene seen from
    s times farther away; s < 1 enlarges it). The canvas size and K are kept; pixels whose
    pre-image lies outside the image are taken from `texture` (H, W, 3) uint8, masks are False
    there. Each labelled object is moved through its viewpoint under the real K:
    (px, py) -> dst + ((px, py) - src) / s, distance -> distance * s, angles kept, so
    ||t'|| = s ||t|| exactly. Unlabelled objects keep None (their masks move with the image).

    RGB and mask coverage are resampled bilinearly after a Gaussian anti-alias blur of sigma
    (s - 1) / 2 when shrinking (scikit-image's rescale convention); see the module docstring
    for masks.

    Args:
        s: distance factor, > 0.
        src_uv, dst_uv: (2,) pixels (u, v).
        texture: (H, W, 3) uint8 fill, usually `TextureSource.sample(rng, H, W)`.
    """
    s = check_positive(s, "s")
    src = as_array(src_uv, "src_uv", (2,))
    dst = as_array(dst_uv, "dst_uv", (2,))
    H, W = img.height, img.width
    tex = _check_texture(texture, H, W)
    # Inverse map (dst pixel -> source pixel): u = src + s (u' - dst).
    off = src - s * dst
    M_inv = np.array([[s, 0.0, off[0]], [0.0, s, off[1]]])
    sigma = (s - 1.0) / 2.0 if s > 1.0 else 0.0  # anti-alias blur when shrinking

    def warp(image: np.ndarray, border: int) -> np.ndarray:
        if sigma > 0:
            image = cv2.GaussianBlur(image, (0, 0), sigmaX=sigma)
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        return cv2.warpAffine(image, M_inv, (W, H), flags=flags, borderMode=border)

    warped = warp(img.rgb, cv2.BORDER_REPLICATE)
    rows = _nearest_index(H, s, float(off[1]), H)
    cols = _nearest_index(W, s, float(off[0]), W)
    covered = rows[1][:, None] & cols[1][None, :]
    rgb = np.where(covered[..., None], warped, tex)
    poses: list[np.ndarray | None] = []
    for T in img.cam_from_obj:
        if T is None:
            poses.append(None)
            continue
        vp = pascal3d.from_cam_from_obj(T, img.K)
        vp2 = dataclasses.replace(
            vp,
            px=float(dst[0] + (vp.px - src[0]) / s),
            py=float(dst[1] + (vp.py - src[1]) / s),
            distance=vp.distance * s,
        )
        poses.append(pascal3d.to_cam_from_obj(vp2, img.K))
    masks, masks_visib = _resample_masks(img, lambda m: warp(m, cv2.BORDER_CONSTANT))
    return LabelledImage(np.ascontiguousarray(rgb), img.K.copy(), poses, masks, masks_visib)


def scale_about(img: LabelledImage, s: float, center_uv, texture) -> LabelledImage:
    """The paper's scale augmentation (docs/method.md section 3): shrink (s > 1) or enlarge (s < 1)
    the content by 1/s about pixel `center_uv`, keep the canvas, fill uncovered pixels from
    `texture` (H, W, 3) uint8; every object's distance becomes d * s (see `scale_translate`).
    """
    return scale_translate(img, s, center_uv, center_uv, texture)


def scale_augment(
    img: LabelledImage, target_index: int, distance: float, texture, center: bool = True
) -> LabelledImage:
    """Put object `target_index` at `distance` (length units, under this image's K).

    s = distance / ||t|| of the target. With `center` the target's origin pixel moves to the
    canvas centre ((W - 1) / 2, (H - 1) / 2) (object-centred copies, as the reference trains
    on); otherwise the content is scaled about the target's origin pixel. All other objects
    move with the image. Usable on the fly in training data loaders.

    Args:
        target_index: index of a labelled object.
        distance: target distance, > 0.
        texture: (H, W, 3) uint8 fill.
    """
    n = img.n_objects
    if (
        isinstance(target_index, bool)
        or int(target_index) != target_index
        or not (0 <= target_index < n)
    ):
        raise ValueError(
            f"target_index: expected an object index in [0, {n - 1}], got {target_index!r}"
        )
    T = img.cam_from_obj[int(target_index)]
    if T is None:
        raise ValueError(f"target_index: object {target_index} is unlabelled (cam_from_obj None)")
    distance = check_positive(distance, "distance")
    s = distance / float(np.linalg.norm(T[:3, 3]))
    src = origin_pixel(T, img.K)
    dst = np.array([(img.width - 1) / 2.0, (img.height - 1) / 2.0]) if center else src
    return scale_translate(img, s, src, dst, texture)


def random_translate(
    img: LabelledImage, rng: np.random.Generator, texture, max_shift: float = 0.5
) -> LabelledImage:
    """Shift the content by a random whole-pixel offset of up to +-max_shift of the image size
    per axis (docs/method.md section 3: +-50%), filling from `texture` (H, W, 3) uint8.

    Labels move through the viewpoint (s = 1): (px, py) shifts, distance and angles kept.
    """
    if not math.isfinite(max_shift) or not 0.0 <= max_shift <= 1.0:
        raise ValueError(f"max_shift: expected a value in [0, 1], got {max_shift!r}")
    du = int(round(rng.uniform(-max_shift, max_shift) * img.width))
    dv = int(round(rng.uniform(-max_shift, max_shift) * img.height))
    return scale_translate(img, 1.0, (0.0, 0.0), (float(du), float(dv)), texture)


def stratified_uniform(rng: np.random.Generator, lo: float, hi: float, n: int) -> np.ndarray:
    """(n,) one uniform draw in each of n equal bins of [lo, hi], in bin order.

    The reference's distance sampling for scale augmentation (docs/method.md section 3).
    """
    n = _check_int(n, "n", positive=True)
    if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
        raise ValueError(f"lo, hi: expected finite lo < hi, got {lo!r}, {hi!r}")
    width = (hi - lo) / n
    return lo + width * (np.arange(n) + rng.uniform(0.0, 1.0, n))
