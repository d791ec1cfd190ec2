"""train.backbones: EfficientNet-Lite0 ImageNet weights, FeatureNet shapes, pixel sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from train.backbones import (
    FEATURE_STRIDE,
    FeatureNet,
    build_feature_net,
    feature_intrinsics,
    sample_at_pixels,
)
from train.backbones.efficientnet_lite import LITE_MEAN, LITE_STD, efficientnet_lite0

# ImageNet class ids (torchvision order): 281-285 cats, 967 espresso, 968 cup, 504 coffee mug.
CATS = {281, 282, 283, 284, 285}
CUPS = {967, 968, 504}


def _imagenet_input(img: np.ndarray) -> torch.Tensor:
    x = torch.tensor(img).permute(2, 0, 1)[None].float() / 255.0
    x = F.interpolate(x, size=(224, 224), mode="bilinear", antialias=True, align_corners=False)
    return (x - torch.tensor(LITE_MEAN)[:, None, None]) / torch.tensor(LITE_STD)[:, None, None]


def test_packaged_efficientnet_lite0_weights_load_strictly_and_classify_photos():
    skdata = pytest.importorskip("skimage.data")
    net = efficientnet_lite0("imagenet").eval()  # load_state_dict(strict=True) inside
    with torch.no_grad():
        cat = net(_imagenet_input(skdata.chelsea())).softmax(1)[0]
        cup = net(_imagenet_input(skdata.coffee())).softmax(1)[0]
    assert int(cat.argmax()) in CATS and float(cat[list(CATS)].sum()) > 0.5
    assert set(cup.topk(5).indices.tolist()) & CUPS and int(cup.argmax()) in CUPS


@pytest.mark.parametrize("backbone", ["resnet18", "efficientnet_lite0"])
def test_feature_net_stride_8_unit_features(backbone):
    net = build_feature_net(backbone, feature_dim=16, decoder_channels=16).eval()
    with torch.no_grad():
        y = net(net.normalize(torch.rand(2, 3, 64, 96)))
    assert y.shape == (2, 16, 64 // FEATURE_STRIDE, 96 // FEATURE_STRIDE)
    torch.testing.assert_close(y.norm(dim=1), torch.ones(2, 8, 12))
    assert net.stride == 8 and len(net.input_mean) == 3
    # One projection path with its bias, in train and eval mode alike.
    assert net.project.bias is not None


def test_feature_net_rejects_bad_input():
    net = build_feature_net("resnet18", 8, 8)
    with pytest.raises(ValueError, match="multiples of 8"):
        net(torch.zeros(1, 3, 60, 96))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        net(torch.zeros(3, 64, 96))
    with pytest.raises(ValueError, match="backbone"):
        FeatureNet("vgg16")


def test_resnet_weights_from_a_local_file(tmp_path):
    import torchvision

    ref = torchvision.models.resnet18(weights=None)
    path = tmp_path / "resnet18.pth"
    torch.save(ref.state_dict(), path)
    net = build_feature_net("resnet18", 8, 8, pretrained=str(path))
    torch.testing.assert_close(net.encoder.layer1[0].conv1.weight, ref.layer1[0].conv1.weight)
    with pytest.raises(FileNotFoundError, match="missing.pth"):
        build_feature_net("resnet18", 8, 8, pretrained=str(tmp_path / "missing.pth"))


def test_resnet_imagenet_weights_come_from_the_local_cache_never_a_download(tmp_path, monkeypatch):
    import torchvision

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    # Nothing cached: a clear error naming the file and the alternatives, no network access.
    with pytest.raises(FileNotFoundError, match=r"resnet18-f37072fd\.pth.*--pretrained PATH"):
        build_feature_net("resnet18", 8, 8, pretrained="imagenet")
    # torchvision's file in its cache folder: loaded from there.
    ref = torchvision.models.resnet18(weights=None)
    cached = tmp_path / "hub" / "checkpoints" / "resnet18-f37072fd.pth"
    cached.parent.mkdir(parents=True)
    torch.save(ref.state_dict(), cached)
    net = build_feature_net("resnet18", 8, 8, pretrained="imagenet")
    torch.testing.assert_close(net.encoder.layer1[0].conv1.weight, ref.layer1[0].conv1.weight)


def test_sample_at_pixels_matches_the_feature_map_pixel_centres():
    # A map whose channel 0 is the feature-map column j and channel 1 the row i (plus a
    # constant third channel so the re-normalisation keeps the ratio readable).
    h, w = 4, 6
    jj, ii = torch.meshgrid(torch.arange(w).float(), torch.arange(h).float(), indexing="xy")
    fmap = torch.stack([jj, ii, torch.full_like(jj, 100.0)])[None]
    # Feature pixel (i, j) is centred at image pixel (8 j + 3.5, 8 i + 3.5).
    uv = torch.tensor([[[8 * 2 + 3.5, 8 * 1 + 3.5], [8 * 4.5 + 3.5, 8 * 0 + 3.5]]])
    out = sample_at_pixels(fmap, uv, (h * 8, w * 8))
    ratio = out[0, :, :2] / out[0, :, 2:]
    torch.testing.assert_close(ratio * 100, torch.tensor([[2.0, 1.0], [4.5, 0.0]]))


def test_feature_intrinsics_pixel_centre_convention():
    K = np.array([[800.0, 0, 223.5], [0, 800.0, 159.5], [0, 0, 1]])
    Kf = feature_intrinsics(K, (320, 448))
    np.testing.assert_allclose(Kf, [[100.0, 0, 27.5], [0, 100.0, 19.5], [0, 0, 1]])
    with pytest.raises(ValueError, match="multiples of 8"):
        feature_intrinsics(K, (321, 448))
