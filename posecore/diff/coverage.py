"""Which face covers each pixel, as a compact list of the covered pixels: the face selection
of the fast rasterizer (`posecore.diff.rasterizer.rasterize`) and of the refinement's
render-and-compare loss (`infer.refine`).

Per face, only the pixel centres of its 2D bounding box are candidates (faces of a
~1100-vertex cuboid cover a pixel or two of a stride-8 feature map); the nearest depth per
pixel is a scatter-min; the winner is a second scatter-min over candidate numbers at that
depth. Candidates are numbered in (batch, face) order and a face has at most one candidate per
pixel, so the lowest candidate number is the lowest face index (exact ties). The face tables
are read in planar layout (3 rows of B * F, one per face vertex) and the work is a fixed,
small number of tensor ops: at these sizes a step costs its number of ops, not its arithmetic
(docs/performance.md, Inference). The same arithmetic as before element for element, so the
face maps are bit-identical to the earlier (B, F, 3, 2) implementation.

Frames: screen (u, v) pixels with pixel centres at integers (posecore.conventions); depths
are camera z (length units).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

#: Faces with any vertex closer than this (camera z, length units) are culled.
DEFAULT_Z_NEAR = 1e-4

# the two other vertices of each vertex of a triangle, in cyclic order
_NEXT = (1, 2, 0)
_PREV = (2, 0, 1)


def _edge(a: torch.Tensor, b: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """Twice the signed area of triangle (a, b, p); (*, 2) inputs -> (*)."""
    return (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        p[..., 0] - a[..., 0]
    )


@dataclass(frozen=True)
class Coverage:
    """The covered pixels of a batch of B images of H x W, in increasing flat-index order.

    Attributes:
        pixel: (N,) int64 flat index b * H * W + v * W + u of each covered pixel.
        row: (N,) int64 the winning face as a row b * F + f of the (B * F) face tables.
        pix: (N, 2) the pixel centre (u, v), in the tables' dtype.
    """

    pixel: torch.Tensor
    row: torch.Tensor
    pix: torch.Tensor


def cover(
    tri_uv: torch.Tensor,
    tri_z: torch.Tensor,
    H: int,
    W: int,
    z_near: float = DEFAULT_Z_NEAR,
    cull_backfaces: bool = False,
) -> Coverage:
    """The nearest face at every pixel centre (no gradients).

    Args:
        tri_uv: (B, F, 3, 2) projected face vertices (pixels); tri_z: (B, F, 3) their camera z.
        H, W: the image size. z_near: faces with a vertex at z <= z_near are dropped.
        cull_backfaces: also drop faces that project clockwise in the y-down image, i.e. seen
            from behind for outward counter-clockwise meshes (posecore.cuboid).
    """
    B, F = tri_z.shape[:2]
    with torch.no_grad():
        uv = tri_uv.detach().reshape(B * F, 3, 2).permute(2, 1, 0)  # (2, 3, B F)
        z = tri_z.detach().reshape(B * F, 3).T
        return cover_planar(uv[0].contiguous(), uv[1].contiguous(), z.contiguous(), B, H, W,
                            z_near, cull_backfaces)  # fmt: skip


def cover_planar(
    u: torch.Tensor,
    v: torch.Tensor,
    z: torch.Tensor,
    B: int,
    H: int,
    W: int,
    z_near: float = DEFAULT_Z_NEAR,
    cull_backfaces: bool = False,
) -> Coverage:
    """`cover` of face tables in planar layout: u, v, z (3, B * F) contiguous, row i holding
    vertex i of every face (b * F + f). Every op then reads contiguous rows (a strided min over
    the (B, F, 3, 2) layout cost 5-50x more at these sizes). One host read (the number of
    candidates). Bit-identical to the reference formulas (posecore.diff.rasterizer's)."""
    with torch.no_grad():
        return _cover(u, v, z, B, H, W, z_near, cull_backfaces)


def _cover(u, v, z, B, H, W, z_near, cull_backfaces) -> Coverage:
    dt, dev = u.dtype, u.device
    F = u.shape[1] // B
    u0, u1, u2 = u
    v0, v1, v2 = v
    # twice the signed area, as _edge(a, b, c): > 0 for counter-clockwise on screen (y down)
    area = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
    valid = torch.minimum(torch.minimum(z[0], z[1]), z[2]) > z_near
    if cull_backfaces:
        # Outward CCW faces (right-handed object frame) project clockwise in the y-down image
        # when seen from outside; they are front faces. Drop the others (and the degenerate
        # and non-finite ones: area in (-inf, -1e-12)).
        valid &= (area < -1e-12) & (area > -torch.inf)
    else:
        valid &= (area.abs() > 1e-12) & torch.isfinite(area)
    # the pixel centres of each face's box: [lo, hi] per axis, clamped to the image
    lo_u = torch.ceil(torch.minimum(torch.minimum(u0, u1), u2)).clamp(min=0).clamp(max=W)
    hi_u = torch.floor(torch.maximum(torch.maximum(u0, u1), u2)).clamp(max=W - 1).clamp(min=-1)
    lo_v = torch.ceil(torch.minimum(torch.minimum(v0, v1), v2)).clamp(min=0).clamp(max=H)
    hi_v = torch.floor(torch.maximum(torch.maximum(v0, v1), v2)).clamp(max=H - 1).clamp(min=-1)
    valid &= (hi_u >= lo_u) & (hi_v >= lo_v)
    bw = (hi_u - lo_u).long() + 1
    counts = torch.where(valid, bw * ((hi_v - lo_v).long() + 1), 0)
    total, most = torch.stack([counts.sum(), counts.max()]).tolist()
    if total == 0:
        long = torch.zeros(0, dtype=torch.long, device=dev)
        return Coverage(long, long, torch.zeros(0, 2, dtype=dt, device=dev))
    if most == 1:
        # the usual case at feature-map resolution: a face box holds at most one pixel centre
        owner = torch.nonzero(counts, as_tuple=True)[0]
        pu = lo_u.index_select(0, owner).long()
        pv = lo_v.index_select(0, owner).long()
    else:
        owner = torch.repeat_interleave(counts, output_size=total)  # rows, in order
        start = torch.cumsum(counts, 0) - counts
        local = torch.arange(total, device=dev) - start.index_select(0, owner)
        w = bw.index_select(0, owner)
        pu = lo_u.index_select(0, owner).long() + local % w
        pv = lo_v.index_select(0, owner).long() + local // w
    pu_f, pv_f = pu.to(dt), pv.to(dt)
    cu, cv, cz = u.index_select(1, owner), v.index_select(1, owner), z.index_select(1, owner)
    carea = area.index_select(0, owner)
    # screen barycentrics lam_i = E_i / area, E_i = _edge(v_{i+1}, v_{i+2}, p), and the depth
    # 1 / sum(lam_i / z_i): element for element the arithmetic of rasterizer._screen_barycentrics
    # and _perspective_correct (the sum over 3 in the same order), so the same face wins
    nu, nv = cu[list(_NEXT)], cv[list(_NEXT)]
    ru, rv = cu[list(_PREV)], cv[list(_PREV)]
    lam = ((ru - nu) * (pv_f - nv) - (rv - nv) * (pu_f - nu)) / carea
    inside = torch.minimum(torch.minimum(lam[0], lam[1]), lam[2]) >= 0
    w3 = lam / cz
    depth = 1.0 / ((w3[0] + w3[1]) + w3[2])
    pid = (owner // F) * (H * W) + pv * W + pu
    depth = torch.where(inside, depth, torch.inf)
    zbuf = torch.full((B * H * W,), torch.inf, dtype=dt, device=dev)
    zbuf = zbuf.scatter_reduce(0, pid, depth, reduce="amin")
    win = inside & (depth == zbuf.index_select(0, pid))
    n = owner.shape[0]
    number = torch.where(win, torch.arange(n, device=dev), n)
    best = torch.full((B * H * W,), n, dtype=torch.long, device=dev)
    best = best.scatter_reduce(0, pid, number, reduce="amin")
    pixel = torch.nonzero(best < n, as_tuple=True)[0]
    k = best.index_select(0, pixel)  # the winning candidate of each covered pixel
    pix = torch.stack([pu_f.index_select(0, k), pv_f.index_select(0, k)], -1)
    return Coverage(pixel, owner.index_select(0, k), pix)
