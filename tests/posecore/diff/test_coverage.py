"""Face selection in planar layout (posecore.diff.coverage) against the brute-force reference
rasterizer, in both of its candidate paths (boxes of one pixel centre, larger boxes)."""

import numpy as np
import torch

from posecore import se3
from posecore.cuboid import make_cuboid
from posecore.diff import rasterize_reference
from posecore.diff.coverage import cover, cover_planar
from posecore.diff.transforms import project

DT = torch.float64


def _scene(rng, distance, B=3, H=32, W=40):
    mesh = make_cuboid([-1.0, -0.45, -0.35], [1.0, 0.45, 0.35], 1100)
    R = se3.random_rotation(rng, B)
    t = np.c_[rng.uniform(-0.1, 0.1, (B, 2)) * distance, np.full(B, distance)]
    vc = torch.tensor(np.einsum("bij,nj->bni", R, mesh.vertices) + t[:, None], dtype=DT)
    K = torch.tensor([[45.0, 0, (W - 1) / 2], [0, 45.0, (H - 1) / 2], [0, 0, 1]], dtype=DT)
    faces = torch.tensor(mesh.faces)
    uv = project(vc, K)
    return vc, faces, K, uv[:, faces], vc[..., 2][:, faces], (H, W)


def _box_pixels(tri_uv):
    """The most pixel centres any face's bounding box holds."""
    lo, hi = torch.ceil(tri_uv.amin(-2)), torch.floor(tri_uv.amax(-2))
    return int((hi - lo + 1).clamp(min=0).prod(-1).max())


def test_cover_matches_reference_small_and_large_faces(rng):
    for distance, small in ((8.0, True), (3.0, False)):
        vc, faces, K, tri_uv, tri_z, (H, W) = _scene(rng, distance)
        assert (_box_pixels(tri_uv) == 1) == small  # both candidate paths are exercised
        B, F = tri_z.shape[:2]
        cov = cover(tri_uv, tri_z, H, W)
        face_map = torch.full((B * H * W,), -1, dtype=torch.long)
        face_map[cov.pixel] = cov.row % F
        ref = rasterize_reference(vc, faces, K, (H, W)).pix_to_face.reshape(-1)
        assert int((ref >= 0).sum()) > 100
        assert torch.all(cov.pixel[1:] > cov.pixel[:-1])  # increasing flat index
        agree = (face_map == ref).double().mean()
        assert agree >= 0.999, float(agree)
        # pixel centres and batch of each covered pixel follow from its flat index
        rem = cov.pixel % (H * W)
        torch.testing.assert_close(cov.pix, torch.stack([rem % W, rem // W], -1).to(DT))
        assert torch.equal(cov.row // F, cov.pixel // (H * W))


def test_back_face_culling_keeps_the_visible_surface(rng):
    vc, faces, K, tri_uv, tri_z, (H, W) = _scene(rng, 6.0)
    F = faces.shape[0]
    both = cover(tri_uv, tri_z, H, W)
    front = cover(tri_uv, tri_z, H, W, cull_backfaces=True)
    assert torch.equal(both.pixel, front.pixel)
    # the surviving faces are front faces: clockwise on screen (negative area, y down)
    a, b, c = tri_uv.reshape(-1, 3, 2)[front.row].unbind(1)
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert torch.all(area < 0)
    assert torch.equal(both.row % F, front.row % F)


def test_planar_layout_is_the_same_selection(rng):
    _, _, _, tri_uv, tri_z, (H, W) = _scene(rng, 8.0, B=2)
    B, F = tri_z.shape[:2]
    a = cover(tri_uv, tri_z, H, W)
    uv = tri_uv.reshape(B * F, 3, 2)
    b = cover_planar(uv[..., 0].T.contiguous(), uv[..., 1].T.contiguous(),
                     tri_z.reshape(B * F, 3).T.contiguous(), B, H, W)  # fmt: skip
    assert torch.equal(a.pixel, b.pixel) and torch.equal(a.row, b.row)


def test_nothing_covered_behind_the_camera_or_outside(rng):
    _, _, _, tri_uv, tri_z, (H, W) = _scene(rng, 8.0, B=1)
    behind = cover(tri_uv, -tri_z, H, W)
    assert behind.pixel.numel() == 0 and behind.pix.shape == (0, 2)
    outside = cover(tri_uv + 1000.0, tri_z, H, W)
    assert outside.pixel.numel() == 0
