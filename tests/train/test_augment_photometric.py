"""Photometric, erasing and background augmentation (train.data, train.photometric,
posecore.imageops): seeded, deterministic, and exact for the labels: pixels change, K, poses,
masks and vertex labels do not (erasing removes exactly its pixels from the visible mask)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from posecore import imageops, records
from testing.presets import REPO_ROOT
from train.config import (
    AugmentConfig,
    ConfigError,
    DataSource,
    TrainConfig,
    load_config,
    set_field,
    to_dict,
)
from train.data import ObjectSampleDataset
from train.index import SampleKey, build_index
from train.memory import NeuralMeshBank
from train.photometric import add_noise, blur, color_jitter, grayscale, jpeg_roundtrip, photometric

ALL_ON = {
    "grayscale_p": 1.0,
    "blur_p": 1.0,
    "noise_p": 1.0,
    "jpeg_p": 1.0,
    "erase_p": 1.0,
    "background_p": 1.0,
}
PHOTOMETRIC = {"grayscale_p": 0.5, "blur_p": 1.0, "noise_p": 1.0, "jpeg_p": 1.0}
NO_JITTER = {"brightness": 0.0, "contrast": 0.0, "saturation": 0.0, "hue": 0.0}


def _image(seed=0, h=24, w=32):
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def _dataset(tiny_config, root=None, **augment):
    cfg = tiny_config(**{f"augment__{k}": v for k, v in augment.items()})
    if root is not None:
        cfg.data.sources = [DataSource(str(root))]
        cfg.data.val_holdout = 0.0
    index = build_index(cfg.data)
    bank = NeuralMeshBank.create(index.cuboids, cfg.memory.n_vertices, 8, 4, 0)
    geom = {c: (bank[c].vertices.numpy(), bank[c].faces.numpy()) for c in bank.categories}
    return ObjectSampleDataset(index, "train", cfg.data, cfg.augment, geom, bank.categories, True)


def _same(a, b, keys):
    for k in keys:
        assert torch.equal(torch.as_tensor(a[k]), torch.as_tensor(b[k])), k


LABELS = ("category", "K", "cam_from_obj", "uv", "visible", "bg_uv", "bg_valid")


# --------------------------------------------------------------------------- pure ops


def test_photometric_ops_are_seeded_and_deterministic():
    img = _image()
    cfg = AugmentConfig(grayscale_p=0.5, blur_p=1, noise_p=1, jpeg_p=1)
    ops = {
        "grayscale": lambda r: grayscale(img),
        "blur": lambda r: blur(img, 1.3),
        "noise": lambda r: add_noise(img, r, 6.0),
        "jpeg": lambda r: jpeg_roundtrip(img, 40),
        "jitter": lambda r: color_jitter(img, r, 0.6, 0.6, 0.6, 0.2),
        "photometric": lambda r: photometric(img, r, cfg),
    }
    for name, op in ops.items():
        a, b = op(np.random.default_rng(3)), op(np.random.default_rng(3))
        assert a.shape == img.shape and a.dtype == np.uint8, name
        assert np.array_equal(a, b), name
        assert not np.array_equal(a, img), name
    other = add_noise(img, np.random.default_rng(4), 6.0)
    assert not np.array_equal(other, ops["noise"](np.random.default_rng(3)))
    # Off: photometric draws nothing and returns the image as it was.
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    assert photometric(img, rng, AugmentConfig()) is img and rng.bit_generator.state == state


def test_photometric_ops_known_values():
    red = np.zeros((4, 4, 3), np.uint8)
    red[..., 0] = 255
    assert np.all(grayscale(red) == 76)  # 0.299 * 255, the same in all three channels
    flat = np.full((16, 16, 3), 90, np.uint8)
    assert np.array_equal(blur(flat, 2.0), flat)  # a blur keeps a flat image
    assert blur(_image(1), 2.0).std() < 0.5 * _image(1).std()
    grey = np.full((200, 200, 3), 128, np.uint8)
    diff = add_noise(grey, np.random.default_rng(0), 10.0).astype(float) - 128
    assert abs(diff.mean()) < 0.2 and abs(diff.std() - 10.0) < 0.2  # std in 0-255 units
    smooth = blur(_image(2, 64, 64), 3.0)
    err_hi = np.abs(jpeg_roundtrip(smooth, 95).astype(int) - smooth).mean()
    err_lo = np.abs(jpeg_roundtrip(smooth, 5).astype(int) - smooth).mean()
    assert err_hi < 2.0 < err_lo
    with pytest.raises(ValueError, match="quality"):
        jpeg_roundtrip(smooth, 0)
    with pytest.raises(ValueError, match="sigma"):
        blur(smooth, 0.0)


def _tiny_scene():
    """A 4 x 5 image: object 0 (labelled) visible on 3 pixels, object 1 (labelled) on 2,
    object 2 unlabelled (pose None, e.g. an occluder) on 2; pixel value = 10 * row + col."""
    rgb = (np.arange(20, dtype=np.uint8).reshape(4, 5) * 10 + 5)[..., None].repeat(3, 2)
    full = [np.zeros((4, 5), bool) for _ in range(3)]
    vis = [np.zeros((4, 5), bool) for _ in range(3)]
    full[0][0:2, 0:2] = True
    vis[0][0:2, 0:2] = True
    vis[0][1, 1] = False  # hidden by object 2
    full[1][3, 3:5] = vis[1][3, 3:5] = True
    full[2][1:3, 1] = vis[2][1:3, 1] = True
    T = np.eye(4)
    T[2, 3] = 5.0
    K = np.array([[10.0, 0, 2], [0, 10.0, 1.5], [0, 0, 1]])
    return imageops.LabelledImage(rgb, K, [T, T.copy(), None], full, vis)


def test_background_replacement_keeps_labelled_pixels_bit_identical():
    img = _tiny_scene()
    bg = np.full((4, 5, 3), 1, np.uint8)
    out = imageops.replace_background(img, bg)
    keep = np.zeros((4, 5), bool)
    keep[0, 0] = keep[0, 1] = keep[1, 0] = True  # object 0's visible pixels
    keep[3, 3] = keep[3, 4] = True  # object 1's
    expected = np.where(keep[..., None], img.rgb, 1)
    assert np.array_equal(out.rgb, expected)  # the unlabelled object 2 is background too
    assert np.array_equal(out.K, img.K)
    for a, b in zip(out.cam_from_obj[:2], img.cam_from_obj[:2], strict=True):
        assert np.array_equal(a, b)
    assert out.cam_from_obj[2] is None
    for a, b in zip(out.masks + out.masks_visib, img.masks + img.masks_visib, strict=True):
        assert np.array_equal(a, b)
    # `keep` adds pixels; an object without any mask needs it.
    extra = np.zeros((4, 5), bool)
    extra[2, 4] = True
    assert out.rgb[2, 4, 0] == 1 and imageops.replace_background(img, bg, extra).rgb[2, 4, 0] == 145
    bare = imageops.LabelledImage(img.rgb, img.K, [np.eye(4)])
    with pytest.raises(ValueError, match="neither a visible nor a full mask"):
        imageops.replace_background(bare, bg)
    # Without visible masks an object's full mask is kept.
    no_vis = imageops.LabelledImage(img.rgb, img.K, img.cam_from_obj, img.masks)
    kept = imageops.labelled_foreground(no_vis)
    assert kept is not None and kept.sum() == 6 and kept[1, 1]


def test_erasing_removes_exactly_the_erased_pixels_from_the_visible_masks():
    img = _tiny_scene()
    boxes = [(1, 0, 2, 2), (4, 3, 1, 1)]
    fills = [np.full((2, 2, 3), 200, np.uint8), np.full((1, 1, 3), 7, np.uint8)]
    out = imageops.erase_boxes(img, boxes, fills)
    erased = np.zeros((4, 5), bool)
    erased[0:2, 1:3] = True
    erased[3, 4] = True
    assert np.array_equal(out.rgb[0:2, 1:3], fills[0]) and (out.rgb[3, 4] == 7).all()
    assert np.array_equal(out.rgb[~erased], img.rgb[~erased])  # nothing else changes
    for before, after in zip(img.masks_visib, out.masks_visib, strict=True):
        assert np.array_equal(after, before & ~erased)
    assert int(img.masks_visib[0].sum() - out.masks_visib[0].sum()) == 1  # (0, 1)
    for before, after in zip(img.masks, out.masks, strict=True):
        assert np.array_equal(after, before)  # the amodal silhouettes are kept
    assert np.array_equal(out.K, img.K) and out.cam_from_obj[2] is None
    with pytest.raises(ValueError, match="inside"):
        imageops.erase_boxes(img, [(4, 0, 2, 1)], [np.zeros((1, 2, 3), np.uint8)])
    with pytest.raises(ValueError, match="one per box"):
        imageops.erase_boxes(img, boxes, fills[:1])


def test_random_boxes_are_seeded_and_inside():
    a = imageops.random_boxes(np.random.default_rng(1), 40, 60, 20, [0.1, 0.5], (10, 5, 20, 30))
    b = imageops.random_boxes(np.random.default_rng(1), 40, 60, 20, [0.1, 0.5], (10, 5, 20, 30))
    assert a == b and len(a) == 20
    for x0, y0, w, h in a:
        assert 0 <= x0 and 0 <= y0 and x0 + w <= 60 and y0 + h <= 40 and w >= 1 and h >= 1
        assert 0.05 * 600 <= w * h <= 0.6 * 600  # shares of the reference box, rounded
    with pytest.raises(ValueError, match="area"):
        imageops.random_boxes(np.random.default_rng(1), 40, 60, 1, [0.5, 0.1])


# --------------------------------------------------------------------------- samples


def test_sample_with_everything_on_is_reproducible(tiny_config):
    ds = _dataset(tiny_config, **ALL_ON, erase_count=3)
    for i in range(3):
        a, b = ds[SampleKey(0, i, 40 + i)], ds[SampleKey(0, i, 40 + i)]
        _same(a, b, a.keys())
    assert not torch.equal(ds[SampleKey(0, 0, 40)]["image"], ds[SampleKey(0, 0, 41)]["image"])


def test_photometric_ops_change_only_pixels(tiny_config):
    """The same seed with the photometric ops on: the same K, pose, vertex labels and
    background samples; other pixels."""
    off = _dataset(tiny_config)
    on = _dataset(tiny_config, **PHOTOMETRIC)
    for i in range(4):
        key = SampleKey(0, i, 7 + i)
        a, b = off[key], on[key]
        _same(a, b, LABELS)
        assert not torch.equal(a["image"], b["image"])


def test_default_samples_are_unchanged_by_the_new_options(tiny_config):
    """Probabilities 0 (the defaults) draw nothing: any strengths give today's samples."""
    off = _dataset(tiny_config)
    strengths = _dataset(tiny_config, blur_sigma=[3.0, 4.0], noise_std=[50.0, 60.0], erase_count=4)
    for i in range(3):
        key = SampleKey(0, i, 11 + i)
        a, b = off[key], strengths[key]
        _same(a, b, a.keys())


def test_background_replacement_in_samples_keeps_the_target_pixels(tiny_config):
    """Background on vs off, same seed, no colour jitter: same labels, the target's visible
    pixels bit-identical, and most other pixels replaced."""
    off = _dataset(tiny_config, **NO_JITTER)
    on = _dataset(tiny_config, **NO_JITTER, background_p=1.0)
    for i in range(4):
        key = SampleKey(0, i, 21 + i)
        a, b = off[key], on[key]
        _same(a, b, LABELS)
        # The target's visible mask in the canvas: the loaded image through the same ops.
        rng = np.random.default_rng(key.seed)
        img = off._fit_canvas(off._load(0, off.refs(0)[i]), rng)
        img = off._augment(img, rng)
        assert np.array_equal(img.rgb, a["image"].permute(1, 2, 0).numpy())
        vis = img.masks_visib[0]
        assert vis.sum() > 50
        ia, ib = a["image"].permute(1, 2, 0).numpy(), b["image"].permute(1, 2, 0).numpy()
        assert np.array_equal(ia[vis], ib[vis])
        assert (ia[~vis] != ib[~vis]).any(axis=-1).mean() > 0.5


def _with_a_second_labelled_object(toy_dataset, root):
    """The toy set with a labelled object of another category ("bus", role occluder) in every
    image of scene 0: visible (and full) mask the top third of the image outside the car."""
    shutil.copytree(toy_dataset, root)
    info = records.read_dataset_info(root)
    info.categories["bus"] = records.CategoryInfo([-1, -3, -1.5], [1, 3, 1.5])
    info.models[2] = records.ModelInfo("bus", "toy-bus")
    records.write_dataset_info(root, info)
    scene = records.scene_dir(root, "train", 0)
    frames = records.read_scene_labels(scene)
    for fr in frames:
        car = records.read_mask(records.mask_path(scene, fr.im_id, 0))
        bus = np.zeros_like(car)
        bus[: car.shape[0] // 3] = True
        bus &= ~car
        T = np.array(fr.objects[0].cam_from_obj)
        T[0, 3] += 3.0
        c2f = records.C2FInfo(category="bus", instance="toy-bus", role="occluder")
        info_bus = records.gt_info_from_masks(bus, bus)
        fr.objects.append(records.ObjectRecord(2, T, info_bus, c2f))
        records.write_mask(records.mask_path(scene, fr.im_id, 1), bus)
        records.write_mask(records.mask_path(scene, fr.im_id, 1, visible=True), bus)
    records.write_scene_labels(scene, frames)
    return root, [fr.im_id for fr in frames]


def test_background_replacement_keeps_every_labelled_object(tiny_config, toy_dataset, tmp_path):
    """Another category's labelled object (not a training target) keeps its pixels too: the
    kept set is the union of all labelled objects' visible masks."""
    root, im_ids = _with_a_second_labelled_object(toy_dataset, tmp_path / "two")

    off = _dataset(tiny_config, root, **NO_JITTER)
    on = _dataset(tiny_config, root, **NO_JITTER, background_p=1.0)
    refs = [(i, r) for i, r in enumerate(off.refs(0)) if r.im_id in im_ids and "000000" in r.scene]
    assert refs and all(len(off._frame(r.scene, r.im_id).objects) == 2 for _, r in refs)
    checked = 0
    for i, ref in refs:
        key = SampleKey(0, i, 61 + i)
        a, b = off[key], on[key]
        _same(a, b, LABELS)
        # The bus's mask file carried to the canvas through the same ops (as an extra
        # unlabelled entry, which the ops move like any mask).
        loaded = off._load(0, ref)
        bus = records.read_mask(records.mask_path(ref.scene, ref.im_id, 1, visible=True))
        img = imageops.LabelledImage(
            loaded.rgb,
            loaded.K,
            [*loaded.cam_from_obj, None],
            [*loaded.masks, bus],
            [*loaded.masks_visib, None],
        )
        rng = np.random.default_rng(key.seed)
        img = off._augment(off._fit_canvas(img, rng), rng)
        if not np.array_equal(img.rgb, a["image"].permute(1, 2, 0).numpy()):
            continue  # the sample was redrawn
        bus_c, car = img.masks[-1], img.masks_visib[0]
        ia, ib = a["image"].permute(1, 2, 0).numpy(), b["image"].permute(1, 2, 0).numpy()
        assert np.array_equal(ia[car], ib[car]) and np.array_equal(ia[bus_c], ib[bus_c])
        rest = ~(car | bus_c)
        assert (ia[rest] != ib[rest]).any(axis=-1).mean() > 0.5
        checked += int(bus_c.sum() > 20)
    assert checked >= 2


def test_erasing_in_samples_only_removes_visible_vertices(tiny_config):
    """Erasing on vs off, same seed: the same geometry; visible vertices only disappear (those
    under a rectangle), never appear."""
    off = _dataset(tiny_config, **NO_JITTER)
    on = _dataset(tiny_config, **NO_JITTER, erase_p=1.0, erase_area=[0.3, 0.5], erase_count=2)
    lost = 0
    for i in range(6):
        key = SampleKey(0, i, 31 + i)
        a, b = off[key], on[key]
        _same(a, b, ("K", "cam_from_obj", "uv", "bg_uv", "bg_valid"))
        assert not (b["visible"] & ~a["visible"]).any()
        lost += int((a["visible"] & ~b["visible"]).sum())
    assert lost > 0


# --------------------------------------------------------------------------- config


def test_new_keys_unknown_or_out_of_range_are_rejected_naming_them(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("augment:\n  blur_pp: 0.5\n")
    with pytest.raises(ConfigError, match=r"augment: unknown key\(s\) \['blur_pp'\]"):
        load_config(p)
    bad = {
        "grayscale_p": "1.5",
        "blur_p": "-0.1",
        "blur_sigma": "[0, 1]",
        "noise_std": "[5, 1]",
        "jpeg_quality": "[0, 90]",
        "erase_area": "[0.1, 1.5]",
        "erase_count": "0",
        "background_p": "2",
    }
    for key, value in bad.items():
        p.write_text(f"augment:\n  {key}: {value}\n")
        with pytest.raises(ConfigError, match=rf"bad\.yaml\.augment: {key}: expected"):
            load_config(p)
        cfg = TrainConfig()  # a flag sets the value after construction
        set_field(cfg, f"augment.{key}", value)
        with pytest.raises(ConfigError, match=rf"^augment\.{key}: expected"):
            cfg.augment.validate()
    with pytest.raises(ConfigError, match=r"augment\.jpeg_quality\[0\]: expected an integer"):
        p.write_text("augment:\n  jpeg_quality: [40.5, 90]\n")
        load_config(p)


def test_dataset_rejects_bad_flags_and_a_missing_background_folder(tiny_config, tmp_path):
    with pytest.raises(ConfigError, match=r"augment\.noise_std"):
        _dataset(tiny_config, noise_std=[9.0, 2.0])
    with pytest.raises(ValueError, match="backgrounds: .*nowhere is not a folder"):
        _dataset(tiny_config, background_p=0.5, backgrounds=str(tmp_path / "nowhere"))


def test_cpu_diverse_is_cpu_with_the_new_augmentations_on_and_a_frozen_encoder():
    cpu = to_dict(load_config(REPO_ROOT / "configs/train/cpu.yaml"))
    diverse_cfg = load_config(REPO_ROOT / "configs/train/cpu_diverse.yaml")
    diverse_cfg.validate()
    diverse_cfg.augment.validate()
    diverse = to_dict(diverse_cfg)
    assert diverse["optim"].pop("encoder_lr_ratio") == 0.0
    assert cpu["optim"].pop("encoder_lr_ratio") == 0.1
    # A frozen encoder's step costs about 0.42x: 1500 steps take cpu.yaml's 700 steps' time.
    assert (diverse["optim"].pop("max_steps"), cpu["optim"].pop("max_steps")) == (1500, 700)
    assert {k: v for k, v in diverse.items() if k != "augment"} == {
        k: v for k, v in cpu.items() if k != "augment"
    }
    for key in ALL_ON:
        assert diverse["augment"][key] > 0 == cpu["augment"][key], key
    for key in ("scale_range", "scale_p", "translate", "hflip_p", "textures"):
        assert diverse["augment"][key] == cpu["augment"][key], key
