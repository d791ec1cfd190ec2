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
  project onto the transformed object only approximately: up to perspective effects (the
  object's depth extent relative to d, times |1 - 1/s|) and the change of its viewing ray.
  Both grow with the object's distance from the scaling centre, since its pixel offset is
  multiplied by 1/s: good for the object the op is about, not for objects far from it (an
  enlarged copy can throw a neighbour's label far outside the image while its pixels leave).
* `zoom` (and `scale_augment(..., exact=True)`): the same pixels as `scale_translate`, read as
  a change of camera instead: K' = A K for the pixel map A, every pose kept. Every label of
  every object stays exact; the copy's K differs from the source's (focal divided by s, so an
  object looks about as large as it would at distance d * s under the original K).

Pixels follow posecore.conventions: integer (u, v) is a pixel centre. Masks move with the same
exact geometry: `crop`, `pad` and `hflip` copy mask pixels; `resize` and the scene-changing
transforms resample by coverage (the share of an output pixel's footprint that the mask
covers, with the filter used for RGB, over one half), which follows the true silhouette
more closely than nearest-neighbour sampling (about half the boundary error when shrinking).
Visible masks stay disjoint (a pixel goes to the visible mask covering most of it) and inside
their object's full mask. A resampled mask knows its silhouette only to half a source pixel
(1 / (2 s) output pixels); `mask_fidelity` estimates what that leaves of its agreement with
the true silhouette.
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
    "erase_boxes",
    "hflip",
    "hflip_vertex_labels",
    "labelled_foreground",
    "mask_fidelity",
    "origin_pixel",
    "pad",
    "random_boxes",
    "random_translate",
    "replace_background",
    "resize",
    "scale_about",
    "scale_augment",
    "scale_translate",
    "stratified_uniform",
    "zoom",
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


def _warp_content(
    img: LabelledImage, s: float, src: np.ndarray, dst: np.ndarray, texture
) -> tuple[np.ndarray, MaskList | None, MaskList | None]:
    """(rgb, masks, masks_visib) of `img` under the pixel map u' = dst + (u - src) / s on the
    same canvas (see `scale_translate`)."""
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
    rgb = np.ascontiguousarray(np.where(covered[..., None], warped, tex))
    masks, masks_visib = _resample_masks(img, lambda m: warp(m, cv2.BORDER_CONSTANT))
    return rgb, masks, masks_visib


def scale_translate(img: LabelledImage, s: float, src_uv, dst_uv, texture) -> LabelledImage:
    """Scale the image content by 1/s and move source pixel `src_uv` to `dst_uv`.

    A pixel u maps to u' = dst + (u - src) / s (s > 1 shrinks the content: the scene seen from
    s times farther away; s < 1 enlarges it). The canvas size and K are kept; pixels whose
    pre-image lies outside the image are taken from `texture` (H, W, 3) uint8, masks are False
    there. Each labelled object is moved through its viewpoint under the real K:
    (px, py) -> dst + ((px, py) - src) / s, distance -> distance * s, angles kept, so
    ||t'|| = s ||t|| exactly. Unlabelled objects keep None (their masks move with the image).
    The labels are approximate (module docstring), the more so the farther an object is from
    `src_uv`; `zoom` gives the same pixels with exact labels.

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
    rgb, masks, masks_visib = _warp_content(img, s, src, dst, texture)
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
    return LabelledImage(rgb, img.K.copy(), poses, masks, masks_visib)


def zoom(img: LabelledImage, s: float, src_uv, dst_uv, texture) -> LabelledImage:
    """The pixels of `scale_translate(img, s, src_uv, dst_uv, texture)` with exact labels.

    The pixel map u' = dst + (u - src) / s is taken as a change of camera: K' = A K with
    A = [[1/s, 0, dst_u - src_u / s], [0, 1/s, dst_v - src_v / s], [0, 0, 1]], i.e.
    fx' = fx / s, fy' = fy / s, (cx', cy') = dst + ((cx, cy) - src) / s, and every pose (and
    None) is kept. Guaranteed: a point that projects to u under (K, pose) projects to
    dst + (u - src) / s under (K', pose), for every object, whatever its distance, depth extent
    or place in the image (an object looks about as large as it would at distance d * s
    under the original K). Masks are resampled as by `scale_translate`.

    Args:
        s: distance factor, > 0 (s < 1 enlarges the content).
        src_uv, dst_uv: (2,) pixels (u, v).
        texture: (H, W, 3) uint8 fill for the uncovered pixels.
    """
    s = check_positive(s, "s")
    src = as_array(src_uv, "src_uv", (2,))
    dst = as_array(dst_uv, "dst_uv", (2,))
    rgb, masks, masks_visib = _warp_content(img, s, src, dst, texture)
    A = np.array(
        [[1.0 / s, 0.0, dst[0] - src[0] / s], [0.0, 1.0 / s, dst[1] - src[1] / s], [0, 0, 1]]
    )
    return LabelledImage(rgb, A @ img.K, list(img.cam_from_obj), masks, masks_visib)


def mask_fidelity(mask, s: float) -> float:
    """Estimated IoU, in [0, 1], between a mask resampled with distance factor s (by
    `scale_translate` or `zoom`) and the true silhouette sampled at the output's pixel centres
    (as a renderer, or c2f check's rasterizer, would); 1.0 for an empty mask.

    The source mask placed each boundary of the silhouette only to within half a source pixel,
    i.e. 1 / (2 s) output pixels; with the true boundary anywhere in that band, the resampled
    boundary sits rho = 1 / (4 s) pixels off on average, and a pixel centre lies in between (a
    pixel comes out wrong) along about rho of each unit of boundary. With P the boundary length
    (pixel edges between mask and non-mask; the image border cuts the silhouette exactly and
    does not count) and A the area, the estimate is (A - P rho) / (A + P rho) (0 when P rho >=
    A): as if every wrong pixel were wrong on both sides, which is what an unlucky phase does
    (a whole row off at two opposite edges). High for large compact masks; low for thin parts
    (a chair's legs), slivers and small objects, whose pixels are mostly boundary, and the
    lower the more the copy enlarges (s < 1).
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"mask: expected shape (H, W), got {m.shape}")
    s = check_positive(s, "s")
    area = int(m.sum())
    if area == 0:
        return 1.0
    rho = 0.25 / s
    perimeter = int((m[:, 1:] != m[:, :-1]).sum() + (m[1:, :] != m[:-1, :]).sum())
    return max(0.0, (area - perimeter * rho) / (area + perimeter * rho))


def scale_about(img: LabelledImage, s: float, center_uv, texture) -> LabelledImage:
    """The paper's scale augmentation (docs/method.md section 3): shrink (s > 1) or enlarge (s < 1)
    the content by 1/s about pixel `center_uv`, keep the canvas, fill uncovered pixels from
    `texture` (H, W, 3) uint8; every object's distance becomes d * s (see `scale_translate`).
    """
    return scale_translate(img, s, center_uv, center_uv, texture)


def scale_augment(
    img: LabelledImage,
    target_index: int,
    distance: float,
    texture,
    center: bool = True,
    exact: bool = False,
) -> LabelledImage:
    """Put object `target_index` at `distance` (length units, under this image's K).

    s = distance / ||t|| of the target. With `center` the target's origin pixel moves to the
    canvas centre ((W - 1) / 2, (H - 1) / 2) (object-centred copies, as the reference trains
    on); otherwise the content is scaled about the target's origin pixel. All other objects
    move with the image. Usable on the fly in training data loaders.

    Without `exact` (`scale_translate`) K is kept and the poses move (the target's distance
    becomes `distance`; labels approximate, other objects' the more the farther they are from
    the target). With `exact` (`zoom`) the same pixels come with K' = A K and the poses kept:
    every label exact, the target seen as at `distance` under the original K.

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
    return (zoom if exact else scale_translate)(img, s, src, dst, texture)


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


# --------------------------------------------------------------------------- occlusion and
# background (the pixels change, the geometry does not: K, poses and full masks are kept)


def labelled_foreground(img: LabelledImage) -> np.ndarray | None:
    """(H, W) bool: the pixels of the labelled objects (cam_from_obj not None), the union of
    their visible masks (an object's full mask where it has no visible mask, a superset of its
    visible pixels). None when a labelled object has neither mask (its pixels are unknown).
    Unlabelled objects (pose None) are not foreground, whatever masks they carry."""
    out = np.zeros((img.height, img.width), bool)
    for i, T in enumerate(img.cam_from_obj):
        if T is None:
            continue
        m = img.masks_visib[i] if img.masks_visib is not None else None
        if m is None and img.masks is not None:
            m = img.masks[i]
        if m is None:
            return None
        out |= m
    return out


def replace_background(img: LabelledImage, background, keep=None) -> LabelledImage:
    """Composite the labelled objects onto `background`: a pixel keeps its value in `img.rgb`
    when it belongs to a labelled object (`labelled_foreground`) or to `keep`, and takes
    `background`'s otherwise.

    Everything else stays exact and unchanged: K, every pose, every full and visible mask. A
    kept pixel is bit-identical; a replaced pixel showed no labelled object, so no labelled
    object's visible mask covers it; an object's occluded parts stay occluded, now by the
    background. Pixels of unlabelled objects (pose None, e.g. occluders without labels) are
    background here: they are replaced, and their masks, returned as they were, then describe
    pixels that no longer show them.

    Args:
        img: the image; rgb (H, W, 3) uint8.
        background: (H, W, 3) uint8, e.g. `TextureSource.sample(rng, H, W)`.
        keep: optional (H, W) bool, more pixels to keep (e.g. labelled objects' pixels that
            `img` does not carry as masks). Without it a labelled object with no mask at all
            is an error (its pixels would be replaced).
    """
    bg = _check_texture(background, img.height, img.width, "background")
    fg = labelled_foreground(img)
    if keep is not None:
        k = np.asarray(keep, dtype=bool)
        if k.shape != (img.height, img.width):
            raise ValueError(f"keep: expected shape ({img.height}, {img.width}), got {k.shape}")
        fg = k if fg is None else fg | k
    elif fg is None:
        raise ValueError(
            "replace_background: a labelled object has neither a visible nor a full mask, so "
            "its pixels are unknown (pass keep=...)"
        )
    rgb = np.where(fg[..., None], img.rgb, bg)
    return dataclasses.replace(img, rgb=np.ascontiguousarray(rgb))


def random_boxes(
    rng: np.random.Generator,
    height: int,
    width: int,
    count: int,
    area: tuple[float, float] | list[float],
    within: tuple[int, int, int, int] | None = None,
    aspect: tuple[float, float] = (0.3, 3.3),
) -> list[tuple[int, int, int, int]]:
    """`count` random rectangles (x0, y0, w, h), whole pixels, inside a (height, width) image.

    Each has an area of a share uniform in `area` [lo, hi] of the reference box `within`
    (x0, y0, w, h; default the whole image), an aspect ratio w / h log-uniform in `aspect`, and
    its centre uniform in the reference box; a rectangle is shrunk to fit the image and then
    shifted (never cut) to lie inside it. Random erasing's parameters (Zhong et al. 2020).
    """
    count = _check_int(count, "count")
    lo, hi = float(area[0]), float(area[1])
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"area: expected shares 0 < lo <= hi, got {list(area)}")
    bx, by, bw, bh = within if within is not None else (0, 0, width, height)
    ref_area = max(1, bw * bh)
    boxes = []
    for _ in range(count):
        share = rng.uniform(lo, hi)
        r = math.exp(rng.uniform(math.log(aspect[0]), math.log(aspect[1])))
        w = int(np.clip(round(math.sqrt(share * ref_area * r)), 1, width))
        h = int(np.clip(round(math.sqrt(share * ref_area / r)), 1, height))
        cx, cy = rng.uniform(bx, bx + bw), rng.uniform(by, by + bh)
        x0 = int(np.clip(round(cx - w / 2), 0, width - w))
        y0 = int(np.clip(round(cy - h / 2), 0, height - h))
        boxes.append((x0, y0, w, h))
    return boxes


def erase_boxes(img: LabelledImage, boxes, fills) -> LabelledImage:
    """Random erasing as occlusion: paint each rectangle with its fill and remove its pixels
    from every visible mask, as a real occluder in front of everything would.

    Exact: K, poses and full (amodal) masks are unchanged; each visible mask loses exactly the
    pixels of the rectangles and nothing else (it stays inside its full mask, masks stay
    disjoint); pixels outside the rectangles are bit-identical. Objects without a visible mask
    keep None (give one, e.g. all True, first when labels need the erased pixels).

    Args:
        img: the image; rgb (H, W, 3) uint8.
        boxes: rectangles (x0, y0, w, h), whole pixels, inside the image (`random_boxes`).
        fills: one (h, w, 3) uint8 patch per rectangle (noise, a texture crop, ...).
    """
    boxes = list(boxes)
    fills = list(fills)
    if len(fills) != len(boxes):
        raise ValueError(f"fills: expected one per box ({len(boxes)}), got {len(fills)}")
    H, W = img.height, img.width
    rgb = img.rgb.copy()
    erased = np.zeros((H, W), bool)
    for i, (box, fill) in enumerate(zip(boxes, fills, strict=True)):
        x0, y0, w, h = (_check_int(v, f"boxes[{i}]") for v in box)
        if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > W or y0 + h > H:
            raise ValueError(f"boxes[{i}]: expected a non-empty box inside {W} x {H}, got {box}")
        rgb[y0 : y0 + h, x0 : x0 + w] = _check_texture(fill, h, w, f"fills[{i}]")
        erased[y0 : y0 + h, x0 : x0 + w] = True
    vis = img.masks_visib
    if vis is not None:
        vis = [None if m is None else m & ~erased for m in vis]
    return dataclasses.replace(img, rgb=rgb, masks_visib=vis)
