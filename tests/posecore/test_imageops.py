import math

import numpy as np
import pytest
import torch

from posecore import camera, cuboid, pascal3d, se3
from posecore.diff import rasterize
from posecore.imageops import (
    LabelledImage,
    crop,
    hflip,
    hflip_vertex_labels,
    mask_fidelity,
    origin_pixel,
    pad,
    random_translate,
    resize,
    scale_about,
    scale_augment,
    scale_translate,
    stratified_uniform,
)

# A box seen from far away with a long focal, so that perspective differences between the
# scaled image and the moved object stay small (docs/method.md section 3: d' = d * s).
H, W = 144, 192
F = 4800.0
MESH = cuboid.make_cuboid([-0.5, -0.3, -0.25], [0.5, 0.3, 0.25], n_vertices=60)
FACES = torch.as_tensor(MESH.faces)
K = np.array([[F, 0.0, W / 2 - 0.3], [0.0, F * 1.01, H / 2 + 0.2], [0.0, 0.0, 1.0]])


def render(T, K_, h=H, w=W):
    """(mask (h, w) bool, zbuf (h, w)) of the box at cam_from_obj T."""
    v = MESH.vertices @ T[:3, :3].T + T[:3, 3]
    frags = rasterize(torch.as_tensor(v)[None], FACES, torch.as_tensor(K_), (h, w))
    return frags.mask[0].numpy(), frags.zbuf[0].numpy()


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


def pose(px=W / 2 + 7.0, py=H / 2 - 5.0, d=40.0, a=0.7, e=0.3, th=0.1):
    return pascal3d.to_cam_from_obj(pascal3d.Viewpoint(a, e, th, d, px, py, F), K)


def labelled(poses, rng=None):
    """An image with the boxes at `poses` (nearest in front): masks by z-buffer."""
    rng = rng or np.random.default_rng(0)
    renders = [render(T, K) for T in poses]
    depth = np.stack([np.where(m, z, np.inf) for m, z in renders])
    front = np.argmin(depth, axis=0)
    full = [m for m, _ in renders]
    vis = [m & (front == i) for i, m in enumerate(full)]
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    return LabelledImage(rgb, K, list(poses), full, vis)


def points_cam(T):
    return MESH.vertices @ T[:3, :3].T + T[:3, 3]


# --------------------------------------------------------------------------- smoke, bad input


def test_labelled_image_checks_inputs():
    T = pose()
    rgb = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ValueError, match="rgb"):
        LabelledImage(rgb.astype(np.float32), K, [T])
    with pytest.raises(ValueError, match="rgb"):
        LabelledImage(rgb[..., :2], K, [T])
    with pytest.raises(ValueError, match="K"):
        LabelledImage(rgb, np.full((3, 3), np.nan), [T])
    with pytest.raises(ValueError, match=r"cam_from_obj\[0\]"):
        LabelledImage(rgb, K, [np.eye(3)])
    with pytest.raises(ValueError, match="masks"):
        LabelledImage(rgb, K, [T], masks=[])
    with pytest.raises(ValueError, match=r"masks_visib\[0\]"):
        LabelledImage(rgb, K, [T], masks_visib=[np.zeros((H, W + 1), bool)])
    img = LabelledImage(rgb, K, [T, None])
    assert (img.height, img.width, img.n_objects) == (H, W, 2)


def test_scale_functions_check_inputs():
    img = labelled([pose()])
    tex = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ValueError, match="texture"):
        scale_about(img, 2.0, (10, 10), tex[:-1])
    with pytest.raises(ValueError, match="s"):
        scale_about(img, 0.0, (10, 10), tex)
    with pytest.raises(ValueError, match="center_uv|src_uv"):
        scale_about(img, 2.0, (10, np.inf), tex)
    with pytest.raises(ValueError, match="target_index"):
        scale_augment(LabelledImage(img.rgb, K, [None]), 0, 10.0, tex)
    with pytest.raises(ValueError, match="target_index"):
        scale_augment(img, 1, 10.0, tex)
    with pytest.raises(ValueError, match="distance"):
        scale_augment(img, 0, -1.0, tex)
    with pytest.raises(ValueError, match="width"):
        resize(img, 0, 10)
    with pytest.raises(ValueError, match="left"):
        pad(img, -1, 0, 0, 0)
    with pytest.raises(ValueError, match="fill"):
        crop(img, 0, 0, 10, 10, fill=np.zeros((9, 10, 3), np.uint8))


# --------------------------------------------------------------------------- K exactness


def test_resize_keeps_projection_exact():
    T = pose()
    img = labelled([T])
    out = resize(img, 96, 100)
    sx, sy = 96 / W, 100 / H
    uv = camera.project(points_cam(T), K)
    uv2 = camera.project(points_cam(out.cam_from_obj[0]), out.K)
    np.testing.assert_allclose(uv2[:, 0], (uv[:, 0] + 0.5) * sx - 0.5, atol=1e-9)
    np.testing.assert_allclose(uv2[:, 1], (uv[:, 1] + 0.5) * sy - 0.5, atol=1e-9)
    np.testing.assert_array_equal(out.cam_from_obj[0], T)
    assert out.rgb.shape == (100, 96, 3) and out.masks[0].shape == (100, 96)
    assert iou(render(T, out.K, 100, 96)[0], out.masks[0]) >= 0.98
    up = resize(img, 2 * W, 2 * H)
    assert iou(render(T, up.K, 2 * H, 2 * W)[0], up.masks[0]) >= 0.98


def test_crop_and_pad_keep_projection_and_pixels_exact():
    T = pose()
    img = labelled([T])
    fill = np.full((70, 90, 3), 7, np.uint8)
    out = crop(img, -10, 20, 90, 70, fill=fill)
    uv = camera.project(points_cam(T), K)
    uv2 = camera.project(points_cam(T), out.K)
    np.testing.assert_allclose(uv2, uv - [-10, 20], atol=1e-9)
    np.testing.assert_array_equal(out.rgb[:, 10:], img.rgb[20:90, 0:80])
    assert np.all(out.rgb[:, :10] == 7) and not out.masks[0][:, :10].any()
    np.testing.assert_array_equal(out.masks[0][:, 10:], img.masks[0][20:90, 0:80])
    zeros = crop(img, W - 5, H - 5, 10, 10)
    assert np.all(zeros.rgb[5:, :] == 0) and np.all(zeros.rgb[:, 5:] == 0)
    padded = pad(img, 3, 4, 5, 6)
    assert padded.rgb.shape == (H + 10, W + 8, 3)
    np.testing.assert_allclose(camera.project(points_cam(T), padded.K), uv + [3, 4], atol=1e-9)
    np.testing.assert_array_equal(padded.masks_visib[0][4:-6, 3:-5], img.masks_visib[0])
    # A crop of the padded image gives back the original exactly.
    back = crop(padded, 3, 4, W, H)
    np.testing.assert_array_equal(back.rgb, img.rgb)
    np.testing.assert_allclose(back.K, K, atol=1e-12)


# --------------------------------------------------------------------------- flip


def test_hflip_twice_is_identity():
    img = labelled([pose(), pose(px=60, d=50)])
    img = LabelledImage(img.rgb, img.K, [img.cam_from_obj[0], None], img.masks, img.masks_visib)
    back = hflip(hflip(img))
    np.testing.assert_array_equal(back.rgb, img.rgb)
    np.testing.assert_allclose(back.K, img.K, atol=1e-12)
    np.testing.assert_allclose(back.cam_from_obj[0], img.cam_from_obj[0], atol=1e-12)
    assert back.cam_from_obj[1] is None
    for a, b in zip(back.masks + back.masks_visib, img.masks + img.masks_visib, strict=True):
        np.testing.assert_array_equal(a, b)


def test_hflip_pose_projects_mirrored_points_onto_flipped_pixels():
    T = pose(a=1.1, e=0.2, th=-0.3)
    img = labelled([T])
    out = hflip(img)
    T2 = out.cam_from_obj[0]
    se3_R = T2[:3, :3]
    assert abs(np.linalg.det(se3_R) - 1) < 1e-12
    X = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    MX = X * [-1, 1, 1]
    uv = camera.project(MX @ T[:3, :3].T + T[:3, 3], K)
    uv2 = camera.project(X @ T2[:3, :3].T + T2[:3, 3], out.K)
    np.testing.assert_allclose(uv2[:, 0], (W - 1) - uv[:, 0], atol=1e-9)
    np.testing.assert_allclose(uv2[:, 1], uv[:, 1], atol=1e-9)
    # The box is left-right symmetric: rendering it at the new pose gives the flipped mask.
    assert iou(render(T2, out.K)[0], out.masks[0]) > 0.995
    np.testing.assert_array_equal(out.rgb, img.rgb[:, ::-1])


def test_hflip_vertex_labels_match_projection_at_flipped_pose():
    T = pose(a=2.0)
    out = hflip(labelled([T]))
    vmap = cuboid.mirror_vertex_map(MESH, axis=0)
    uv = camera.project(points_cam(T), K)
    vis = np.arange(len(uv)) % 3 == 0
    uv2, vis2 = hflip_vertex_labels(uv, vis, W, vmap)
    np.testing.assert_allclose(
        uv2, camera.project(points_cam(out.cam_from_obj[0]), out.K), atol=1e-6
    )
    np.testing.assert_array_equal(vis2, vis[vmap])
    with pytest.raises(ValueError, match="vertex_map"):
        hflip_vertex_labels(uv, vis, W, vmap[:-1])


# --------------------------------------------------------------------------- scale


@pytest.mark.parametrize("s", [0.5, 0.8, 1.5, 3.0])
def test_scale_about_distance_and_silhouette(s):
    T = pose()
    img = labelled([T])
    centre = origin_pixel(T, K)
    tex = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    out = scale_about(img, s, centre, tex)
    T2 = out.cam_from_obj[0]
    assert math.isclose(np.linalg.norm(T2[:3, 3]), s * np.linalg.norm(T[:3, 3]), rel_tol=1e-12)
    vp, vp2 = pascal3d.from_cam_from_obj(T, K), pascal3d.from_cam_from_obj(T2, K)
    np.testing.assert_allclose(
        [vp2.azimuth, vp2.elevation, vp2.theta], [vp.azimuth, vp.elevation, vp.theta], atol=1e-9
    )
    np.testing.assert_allclose([vp2.px, vp2.py], centre, atol=1e-9)
    np.testing.assert_array_equal(out.K, K)
    assert out.rgb.shape == img.rgb.shape
    rendered = render(T2, K)[0]
    assert iou(rendered, out.masks[0]) >= 0.98, (s, iou(rendered, out.masks[0]))
    assert (out.masks_visib[0] <= out.masks[0]).all()
    if s > 1:  # the corners are uncovered: texture
        np.testing.assert_array_equal(out.rgb[0, 0], tex[0, 0])
        np.testing.assert_array_equal(out.rgb[-1, -1], tex[-1, -1])
    else:  # everything covered by the enlarged image
        assert not np.array_equal(out.rgb, tex)


def test_scale_moves_every_object_and_keeps_visible_masks_disjoint():
    T0, T1 = pose(px=80, d=40.0), pose(px=112, py=80, d=48.0, a=2.0)
    img = labelled([T0, T1])
    assert img.masks_visib[1].sum() < img.masks[1].sum()  # partly hidden
    tex = np.zeros((H, W, 3), np.uint8)
    out = scale_augment(img, 0, 60.0, tex)
    s = 60.0 / np.linalg.norm(T0[:3, 3])
    np.testing.assert_allclose(origin_pixel(out.cam_from_obj[0], K), [(W - 1) / 2, (H - 1) / 2])
    for T, T2 in zip(img.cam_from_obj, out.cam_from_obj, strict=True):
        assert math.isclose(np.linalg.norm(T2[:3, 3]), s * np.linalg.norm(T[:3, 3]), rel_tol=1e-12)
    assert not (out.masks_visib[0] & out.masks_visib[1]).any()
    for full, vis, T2 in zip(out.masks, out.masks_visib, out.cam_from_obj, strict=True):
        assert (vis <= full).all()
        assert iou(render(T2, K)[0], full) >= 0.98


def test_scale_translate_maps_pixels_and_fills_outside():
    img = labelled([pose()])
    tex = np.full((H, W, 3), 200, np.uint8)
    out = scale_translate(img, 1.0, (0.0, 0.0), (30.0, -20.0), tex)  # integer shift: exact
    dst, src = np.s_[: H - 20, 30:], np.s_[20:, : W - 30]
    np.testing.assert_array_equal(out.rgb[dst], img.rgb[src])
    assert np.all(out.rgb[:, :30] == 200) and np.all(out.rgb[H - 20 :, :] == 200)
    np.testing.assert_array_equal(out.masks[0][dst], img.masks[0][src])


def test_random_translate_is_whole_pixels_within_half_the_image():
    T = pose()
    img = labelled([T])
    tex = np.zeros((H, W, 3), np.uint8)
    for seed in range(5):
        out = random_translate(img, np.random.default_rng(seed), tex)
        shift = origin_pixel(out.cam_from_obj[0], K) - origin_pixel(T, K)
        np.testing.assert_allclose(shift, np.round(shift), atol=1e-9)
        assert abs(shift[0]) <= W / 2 + 0.5 and abs(shift[1]) <= H / 2 + 0.5
        assert math.isclose(np.linalg.norm(out.cam_from_obj[0][:3, 3]), 40.0, rel_tol=1e-12)
        assert (
            out.masks[0].sum() == 0 or iou(render(out.cam_from_obj[0], K)[0], out.masks[0]) > 0.97
        )


def test_stratified_uniform_one_draw_per_bin():
    x = stratified_uniform(np.random.default_rng(0), 4.0, 32.0, 14)
    edges = np.linspace(4.0, 32.0, 15)
    assert np.all((x >= edges[:-1]) & (x < edges[1:]))
    np.testing.assert_array_equal(x, stratified_uniform(np.random.default_rng(0), 4.0, 32.0, 14))
    with pytest.raises(ValueError, match="lo, hi"):
        stratified_uniform(np.random.default_rng(0), 3.0, 3.0, 2)


def test_unlabelled_objects_stay_unlabelled():
    img = LabelledImage(
        np.zeros((H, W, 3), np.uint8), K, [None, se3.make_transform(np.eye(3), [0, 0, 9])]
    )
    out = scale_about(img, 2.0, (10.0, 10.0), np.zeros((H, W, 3), np.uint8))
    assert out.cam_from_obj[0] is None
    assert math.isclose(np.linalg.norm(out.cam_from_obj[1][:3, 3]), 18.0, rel_tol=1e-12)


# --------------------------------------------------------------------------- zoom (exact)

WIDE_F = 200.0
K_WIDE = np.array([[WIDE_F, 0.0, W / 2 - 0.3], [0.0, WIDE_F, H / 2 + 0.2], [0.0, 0.0, 1.0]])


def wide_scene():
    """Four boxes 5-8.6 m away under a wide-angle K (about 51 degrees across), one near the
    centre and three off it: where K-keeping labels of off-target objects fail."""
    spots = [(W / 2 + 3, H / 2 - 2, 5.0), (40.0, 40.0, 6.2), (150.0, 50.0, 7.4), (60, 110, 8.6)]
    poses = [
        pascal3d.to_cam_from_obj(pascal3d.Viewpoint(0.3 + i, 0.2, 0.1, d, u, v, WIDE_F), K_WIDE)
        for i, (u, v, d) in enumerate(spots)
    ]
    renders = [render(T, K_WIDE) for T in poses]
    depth = np.stack([np.where(m, z, np.inf) for m, z in renders])
    front = np.argmin(depth, axis=0)
    full = [m for m, _ in renders]
    vis = [m & (front == i) for i, m in enumerate(full)]
    rgb = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    return LabelledImage(rgb, K_WIDE, poses, full, vis)


@pytest.mark.parametrize("s", [0.4, 0.6, 1.3])
def test_zoom_keeps_every_label_exact(s):
    img = wide_scene()
    tex = np.zeros((H, W, 3), np.uint8)
    src = origin_pixel(img.cam_from_obj[0], img.K)
    dst = np.array([(W - 1) / 2, (H - 1) / 2])
    out = scale_augment(img, 0, s * np.linalg.norm(img.cam_from_obj[0][:3, 3]), tex, exact=True)
    # The same pixels as the K-keeping op; the camera zoomed, the poses kept.
    approx = scale_translate(img, s, src, dst, tex)
    np.testing.assert_array_equal(out.rgb, approx.rgb)
    for m, n in zip(out.masks, approx.masks, strict=True):
        np.testing.assert_array_equal(m, n)
    np.testing.assert_allclose(out.K[[0, 1], [0, 1]], img.K[[0, 1], [0, 1]] / s)
    for T0, T1 in zip(img.cam_from_obj, out.cam_from_obj, strict=True):
        np.testing.assert_array_equal(T0, T1)
    for i, T in enumerate(img.cam_from_obj):
        # Every point of every object lands where the pixel map sends it.
        p = points_cam(T)
        uv0 = (p @ img.K.T)[:, :2] / p[:, 2:]
        uv1 = (p @ out.K.T)[:, :2] / p[:, 2:]
        np.testing.assert_allclose(uv1, dst + (uv0 - src) / s, atol=1e-9)
        proj, _ = render(T, out.K)
        if not out.masks[i].any():  # zoomed out of the canvas, with its label
            assert not proj.any()
            continue
        assert iou(proj, out.masks[i]) >= 0.9, (i, iou(proj, out.masks[i]))
        moved = iou(render(approx.cam_from_obj[i], approx.K)[0], approx.masks[i])
        if s == 0.4 and i == 2:  # K kept, poses moved: an off-centre object misses its pixels
            assert moved < 0.5


def test_mask_fidelity():
    box = np.zeros((100, 100), bool)
    box[20:80, 10:90] = True
    assert mask_fidelity(np.zeros((5, 5), bool), 0.1) == 1.0
    # Large and compact: fine at any moderate scale; worse the more the copy enlarges.
    assert mask_fidelity(box, 2.0) > mask_fidelity(box, 1.0) > mask_fidelity(box, 0.5) > 0.9
    # Thin or small: mostly boundary.
    leg = np.zeros((100, 100), bool)
    leg[10:90, 50:52] = True
    assert mask_fidelity(leg, 1.0) < 0.7 and mask_fidelity(leg, 0.2) == 0.0
    small = np.zeros((100, 100), bool)
    small[40:46, 40:52] = True
    assert mask_fidelity(small, 1.0) < 0.9 < mask_fidelity(small, 4.0)
    # The image border cuts a mask exactly: no boundary there.
    full = np.ones((30, 30), bool)
    assert mask_fidelity(full, 0.05) == 1.0
    with pytest.raises(ValueError, match="s"):
        mask_fidelity(box, 0.0)
