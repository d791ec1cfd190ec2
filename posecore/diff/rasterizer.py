"""A z-buffered triangle rasterizer with differentiable perspective-correct barycentrics.

Two implementations with one contract (`Fragments`):

* `rasterize`: the fast path. Per face, only the pixels of its 2D bounding box are tested
  (faces of a ~1100-vertex cuboid cover a few pixels of a stride-8 feature map); the nearest
  depth per pixel is a scatter-min; the winning face is a second scatter-min at that depth
  (lowest face index wins exact ties): posecore.diff.coverage. Batched over poses: all
  proposals of an image render in one call.
* `rasterize_reference`: brute force over every (pixel, face) pair by ray casting in camera
  space (solve for the ray's barycentric coordinates on each triangle). Slow and obviously
  correct; tests compare the two, outputs and gradients.

Both pick the face index map without gradients, then recompute the barycentrics of each covered
pixel differentiably from the vertex positions, so gradients reach the pose (what PyTorch3D
does with blur radius 0). Pixels are sampled at integer (u, v) = pixel centres (OpenCV,
posecore.conventions). Faces with any vertex at z <= z_near are culled.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from posecore.diff.checks import check_tensor
from posecore.diff.coverage import DEFAULT_Z_NEAR, _edge, cover
from posecore.diff.transforms import project

__all__ = ["DEFAULT_Z_NEAR", "Fragments", "check_inputs", "rasterize", "rasterize_reference"]


@dataclass(frozen=True)
class Fragments:
    """The output of a rasterizer.

    Attributes:
        pix_to_face: (B, H, W) int64 face index covering each pixel centre, -1 where empty.
        zbuf: (B, H, W) planar camera depth of the surface, 0 where empty; differentiable.
        bary: (B, H, W, 3) perspective-correct barycentric weights of the face's three vertices
            (they sum to 1), 0 where empty; differentiable w.r.t. the vertices.
        faces: (F, 3) int64 the mesh's faces (vertex indices), for shading.
    """

    pix_to_face: torch.Tensor
    zbuf: torch.Tensor
    bary: torch.Tensor
    faces: torch.Tensor

    @property
    def mask(self) -> torch.Tensor:
        """(B, H, W) bool: pixels covered by the mesh."""
        return self.pix_to_face >= 0


def check_inputs(verts_cam, faces, K, image_size):
    """The rasterizer's input checks (ValueError naming the argument): (faces as int64,
    K as (B, 3, 3), (H, W)); for callers that check once and then run a loop of steps."""
    return _check_inputs(verts_cam, faces, K, image_size)


def _check_inputs(verts_cam, faces, K, image_size):
    check_tensor(verts_cam, "verts_cam", (None, None, 3))
    B, V = verts_cam.shape[:2]
    if not isinstance(faces, torch.Tensor) or faces.ndim != 2 or faces.shape[1] != 3:
        shape = tuple(faces.shape) if isinstance(faces, torch.Tensor) else type(faces).__name__
        raise ValueError(f"faces: expected shape (F, 3), got {shape}")
    if faces.shape[0] == 0:
        raise ValueError("faces: expected at least one face, got (0, 3)")
    if faces.is_floating_point():
        raise ValueError(f"faces: expected an integer tensor, got {faces.dtype}")
    lo, hi = torch.stack(torch.aminmax(faces)).tolist()  # one host read (a GPU waits once)
    if lo < 0 or hi >= V:
        raise ValueError(f"faces: expected vertex indices in [0, {V - 1}], got [{lo}, {hi}]")
    if isinstance(K, torch.Tensor) and K.ndim == 2:
        check_tensor(K, "K", (3, 3))
        K = K.expand(B, 3, 3)
    check_tensor(K, "K", (B, 3, 3))
    if len(image_size) != 2 or any(int(s) != s or s <= 0 for s in image_size):
        raise ValueError(f"image_size: expected (H, W) positive integers, got {image_size!r}")
    return faces.long(), K, (int(image_size[0]), int(image_size[1]))


def _screen_barycentrics(tri_uv: torch.Tensor, pix: torch.Tensor) -> torch.Tensor:
    """Screen-space barycentrics (N, 3) of pixels (N, 2) in triangles (N, 3, 2); either winding."""
    a, b, c = tri_uv.unbind(-2)
    area = _edge(a, b, c)
    w0 = _edge(b, c, pix) / area
    w1 = _edge(c, a, pix) / area
    w2 = _edge(a, b, pix) / area
    return torch.stack([w0, w1, w2], dim=-1)


def _perspective_correct(lam: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """From screen barycentrics (N, 3) and vertex depths (N, 3): (3D barycentrics, depth).

    1/z is affine in screen space, so depth = 1 / sum(lam_i / z_i) and the 3D weights are
    (lam_i / z_i) * depth.
    """
    w = lam / z
    inv_depth = w.sum(-1, keepdim=True)
    return w / inv_depth, 1.0 / inv_depth[..., 0]


def _fragments_from_faces(pix_to_face, tri_uv_all, tri_z_all, faces, H, W) -> Fragments:
    """Differentiable barycentrics and depth of the covered pixels of a face index map.

    tri_uv_all (B, F, 3, 2), tri_z_all (B, F, 3) carry the gradients from the vertices.
    """
    B = pix_to_face.shape[0]
    flat = pix_to_face.reshape(-1)
    idx = torch.nonzero(flat >= 0, as_tuple=True)[0]
    b = idx // (H * W)
    rem = idx % (H * W)
    pix = torch.stack([rem % W, rem // W], dim=-1).to(tri_uv_all.dtype)
    bf = b * tri_z_all.shape[1] + flat[idx]  # row of (batch, face) in the flattened tables
    # index_select rather than advanced indexing: its backward is index_add (fast on CPU).
    tri_uv = tri_uv_all.reshape(-1, 3, 2).index_select(0, bf)
    tri_z = tri_z_all.reshape(-1, 3).index_select(0, bf)
    lam = _screen_barycentrics(tri_uv, pix)
    bary, depth = _perspective_correct(lam, tri_z)
    dtype, dev = tri_uv_all.dtype, tri_uv_all.device
    bary_full = torch.zeros(B * H * W, 3, dtype=dtype, device=dev).index_copy(0, idx, bary)
    z_full = torch.zeros(B * H * W, dtype=dtype, device=dev).index_copy(0, idx, depth)
    return Fragments(
        pix_to_face=pix_to_face,
        zbuf=z_full.reshape(B, H, W),
        bary=bary_full.reshape(B, H, W, 3),
        faces=faces,
    )


def rasterize(
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    image_size: tuple[int, int],
    z_near: float = DEFAULT_Z_NEAR,
    cull_backfaces: bool = False,
) -> Fragments:
    """Rasterize a batch of posed copies of one mesh.

    Args:
        verts_cam: (B, V, 3) vertices in each camera's frame (OpenCV axes, length units).
        faces: (F, 3) integer vertex indices.
        K: (B, 3, 3) or (3, 3) intrinsics of the target image (pixels).
        image_size: (H, W) of the target image.
        z_near: faces with a vertex at camera z <= z_near are culled.
        cull_backfaces: also drop faces whose projected winding is clockwise (seen from behind,
            for outward counter-clockwise meshes such as posecore.cuboid). For a closed mesh
            this changes nothing visible and halves the work.

    Returns:
        Fragments with pix_to_face, zbuf and bary of shape (B, H, W[, 3]).
    """
    faces, K, (H, W) = _check_inputs(verts_cam, faces, K, image_size)
    uv = project(verts_cam, K)  # (B, V, 2)
    tri_uv = uv[:, faces]  # (B, F, 3, 2), differentiable
    tri_z = verts_cam[..., 2][:, faces]  # (B, F, 3)
    with torch.no_grad():
        pix_to_face = _select_faces(tri_uv.detach(), tri_z.detach(), H, W, z_near, cull_backfaces)
    return _fragments_from_faces(pix_to_face, tri_uv, tri_z, faces, H, W)


def _select_faces(tri_uv, tri_z, H, W, z_near, cull_backfaces) -> torch.Tensor:
    """The face index map (B, H, W), -1 where empty (posecore.diff.coverage.cover)."""
    B, F = tri_z.shape[:2]
    cov = cover(tri_uv, tri_z, H, W, z_near, cull_backfaces)
    pix_to_face = torch.full((B * H * W,), -1, dtype=torch.long, device=tri_uv.device)
    return pix_to_face.index_copy(0, cov.pixel, cov.row % F).reshape(B, H, W)


def rasterize_reference(
    verts_cam: torch.Tensor,
    faces: torch.Tensor,
    K: torch.Tensor,
    image_size: tuple[int, int],
    z_near: float = DEFAULT_Z_NEAR,
    chunk: int = 64,
) -> Fragments:
    """Brute-force ray-casting rasterizer with the contract of `rasterize` (no backface culling).

    For every pixel centre p the camera ray r = K^-1 (u, v, 1) meets the plane of triangle
    (V0, V1, V2) at s r = sum b_i V_i with sum b_i = 1, so c = [V0 V1 V2]^-1 r, b = c / sum(c)
    and depth s r_z = 1 / sum(c). The pixel is inside when every b_i >= 0; the nearest face
    wins, the lowest face index on exact ties. Every (pixel, face) pair is evaluated.
    """
    faces, K, (H, W) = _check_inputs(verts_cam, faces, K, image_size)
    B, F = verts_cam.shape[0], faces.shape[0]
    dtype, dev = verts_cam.dtype, verts_cam.device
    vv, uu = torch.meshgrid(
        torch.arange(H, dtype=dtype, device=dev),
        torch.arange(W, dtype=dtype, device=dev),
        indexing="ij",
    )
    pix_h = torch.stack([uu, vv, torch.ones_like(uu)], -1).reshape(-1, 3)  # (P, 3)
    rays = torch.einsum("bij,pj->bpi", torch.linalg.inv(K), pix_h)  # (B, P, 3), r_z = 1
    tri = verts_cam[:, faces]  # (B, F, 3 vertices, 3 coords)
    M = tri.transpose(-1, -2)  # columns are the vertices
    with torch.no_grad():
        best_z = torch.full((B, H * W), float("inf"), dtype=dtype, device=dev)
        best_f = torch.full((B, H * W), -1, dtype=torch.long, device=dev)
        det = torch.linalg.det(M.detach())
        ok_face = (tri[..., 2].detach() > z_near).all(-1) & (det.abs() > 1e-12)
        Minv = torch.linalg.inv(
            torch.where(ok_face[..., None, None], M.detach(), torch.eye(3, dtype=dtype, device=dev))
        )
        for f0 in range(0, F, chunk):
            f1 = min(F, f0 + chunk)
            c = torch.einsum("bfij,bpj->bfpi", Minv[:, f0:f1], rays)  # (B, f, P, 3)
            s = c.sum(-1)
            depth = 1.0 / s
            inside = (c * s[..., None] >= 0).all(-1) & (s > 0) & ok_face[:, f0:f1, None]
            depth = torch.where(inside, depth, torch.full_like(depth, float("inf")))
            z_chunk, arg = depth.min(dim=1)  # first minimum = lowest face index in the chunk
            better = z_chunk < best_z
            best_z = torch.where(better, z_chunk, best_z)
            best_f = torch.where(better, arg + f0, best_f)
    pix_to_face = best_f.reshape(B, H, W)
    # Differentiable barycentrics by solving the 3x3 system again for the winning pairs.
    flat = pix_to_face.reshape(-1)
    idx = torch.nonzero(flat >= 0, as_tuple=True)[0]
    b = idx // (H * W)
    f = flat[idx]
    c = torch.linalg.solve(M[b, f], rays.reshape(-1, 3)[idx])  # (N, 3)
    s = c.sum(-1, keepdim=True)
    bary = c / s
    depth = 1.0 / s[:, 0]
    bary_full = torch.zeros(B * H * W, 3, dtype=dtype, device=dev).index_copy(0, idx, bary)
    z_full = torch.zeros(B * H * W, dtype=dtype, device=dev).index_copy(0, idx, depth)
    return Fragments(pix_to_face, z_full.reshape(B, H, W), bary_full.reshape(B, H, W, 3), faces)
