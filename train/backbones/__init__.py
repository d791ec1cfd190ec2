"""Feature extractors: an ImageNet encoder, a U-Net decoder back to stride 8, and a 1x1
projection to unit-norm D-dimensional features (docs/method.md section 1).

`FeatureNet` is the one network used in training and at test time: the projection's bias is
part of the single forward path (the reference code drops it at test time; we do not).
The feature map of an (H, W) input is (H / 8, W / 8); its intrinsics are the image's K resized
by 1/8 with the pixel-centre convention (`feature_intrinsics`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from posecore.camera import Intrinsics
from train.backbones.efficientnet_lite import LITE_MEAN, LITE_STD, efficientnet_lite0
from train.backbones.resnet import IMAGENET_MEAN, IMAGENET_STD, ResNetEncoder

#: Output stride of every FeatureNet: the feature map is (H / 8, W / 8).
FEATURE_STRIDE = 8

#: backbone name -> (input mean, input std) for RGB in [0, 1].
NORMALISATION = {
    "resnet18": (IMAGENET_MEAN, IMAGENET_STD),
    "resnet50": (IMAGENET_MEAN, IMAGENET_STD),
    "efficientnet_lite0": (LITE_MEAN, LITE_STD),
}
BACKBONES = tuple(NORMALISATION)

__all__ = [
    "BACKBONES",
    "FEATURE_STRIDE",
    "NORMALISATION",
    "FeatureNet",
    "build_feature_net",
    "feature_intrinsics",
    "sample_at_pixels",
]


class _EfficientNetEncoder(nn.Module):
    """EfficientNet-Lite0 stem and blocks (the classifier head is dropped)."""

    def __init__(self, weights: str | Path | None) -> None:
        super().__init__()
        net = efficientnet_lite0(weights)
        del net._conv_head, net._bn1, net._fc  # unused: DDP requires every parameter used
        self.net = net
        self.channels = net.tap_channels

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        return self.net.features(x)


def _conv_bn_relu(cin: int, cout: int) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(True)]


class _UpBlock(nn.Module):
    """Bilinear x2 upsampling to the skip's size, concatenation, two 3x3 conv + BN + ReLU."""

    def __init__(self, cin: int, cskip: int, cout: int) -> None:
        super().__init__()
        self.body = nn.Sequential(*_conv_bn_relu(cin + cskip, cout), *_conv_bn_relu(cout, cout))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.body(torch.cat([x, skip], dim=1))


class FeatureNet(nn.Module):
    """Encoder + stride-8 U-Net decoder + 1x1 projection + per-pixel L2 normalisation.

    forward: normalised images (B, 3, H, W), H and W multiples of 8 -> unit features
    (B, feature_dim, H / 8, W / 8). Use `normalize` on RGB in [0, 1] first.

    Attributes:
        backbone: the encoder's name (a key of NORMALISATION).
        stride: FEATURE_STRIDE.
        input_mean, input_std: per-channel normalisation for RGB in [0, 1].
    """

    stride = FEATURE_STRIDE

    def __init__(
        self,
        backbone: str,
        feature_dim: int = 128,
        decoder_channels: int = 256,
        weights: str | Path | None = None,
    ) -> None:
        super().__init__()
        if backbone not in NORMALISATION:
            raise ValueError(f"backbone: expected one of {BACKBONES}, got {backbone!r}")
        self.backbone = backbone
        self.feature_dim = int(feature_dim)
        if backbone == "efficientnet_lite0":
            self.encoder: nn.Module = _EfficientNetEncoder(weights)
        else:
            self.encoder = ResNetEncoder(backbone, weights)
        c8, c16, c32 = self.encoder.channels
        self.up16 = _UpBlock(c32, c16, decoder_channels)
        self.up8 = _UpBlock(decoder_channels, c8, decoder_channels)
        self.project = nn.Conv2d(decoder_channels, feature_dim, 1, bias=True)
        mean, std = NORMALISATION[backbone]
        self.input_mean, self.input_std = tuple(mean), tuple(std)
        self.register_buffer("_mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        """RGB in [0, 1] (B, 3, H, W) -> the encoder's normalised input (B, 3, H, W)."""
        return (images - self._mean.to(images.dtype)) / self._std.to(images.dtype)

    def forward(
        self, x: torch.Tensor | None = None, *, encoded: list[torch.Tensor] | None = None
    ) -> torch.Tensor:
        """Images x, or `encoded`: the encoder's output for them (`encode`; a frozen encoder's
        features kept by train.feature_cache), which skips the encoder."""
        if encoded is None:
            encoded = self.encode(x)
        c8, c16, c32 = encoded
        y = self.up8(self.up16(c32, c16), c8)
        return F.normalize(self.project(y), dim=1)

    def encode(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Normalised images (B, 3, H, W) -> the encoder's features at strides 8, 16 and 32:
        [(B, C8, H/8, W/8), (B, C16, H/16, W/16), (B, C32, H/32, W/32)]."""
        if x is None or x.ndim != 4 or x.shape[1] != 3:
            shape = None if x is None else tuple(x.shape)
            raise ValueError(f"images: expected shape (B, 3, H, W), got {shape}")
        H, W = x.shape[-2:]
        if H % self.stride or W % self.stride:
            raise ValueError(f"images: expected H and W multiples of {self.stride}, got {H}x{W}")
        return list(self.encoder(x))

    def encoder_batchnorms(self) -> list[nn.BatchNorm2d]:
        """The encoder's BatchNorm layers (frozen in eval mode when fine-tuning small batches)."""
        return [m for m in self.encoder.modules() if isinstance(m, nn.BatchNorm2d)]


def build_feature_net(
    backbone: str,
    feature_dim: int = 128,
    decoder_channels: int = 256,
    pretrained: str | Path | None = None,
) -> FeatureNet:
    """A FeatureNet. pretrained: None = random init; "imagenet" = the packaged weights for
    efficientnet_lite0, torchvision's cached file for the ResNets (never downloaded); a path =
    a state dict of the encoder's classifier network on disk (strict)."""
    return FeatureNet(backbone, feature_dim, decoder_channels, pretrained)


def feature_intrinsics(K: np.ndarray, image_size: tuple[int, int], stride: int = FEATURE_STRIDE):
    """K (3, 3) of an (H, W) image -> K (3, 3) of its (H / stride, W / stride) feature map,
    with the pixel-centre convention (posecore.camera.Intrinsics.resized)."""
    H, W = image_size
    if H % stride or W % stride:
        raise ValueError(f"image_size: expected multiples of {stride}, got {H}x{W}")
    return Intrinsics.from_K(K, W, H).resized(W // stride, H // stride).K


def sample_at_pixels(
    features: torch.Tensor, uv: torch.Tensor, image_size: tuple[int, int]
) -> torch.Tensor:
    """Unit features at image pixels, bilinearly interpolated from the stride-8 map.

    Args:
        features: (B, C, H / s, W / s) feature maps of (H, W) images.
        uv: (B, N, 2) pixel positions (u, v) in the IMAGE (integer = pixel centre).
        image_size: (H, W) of the images.

    Returns:
        (B, N, C) re-normalised features. The map's pixel j covers image pixels
        [s j - 0.5, s (j + 1) - 0.5] (the pixel-centre convention of `feature_intrinsics`).
    """
    if features.ndim != 4 or uv.ndim != 3 or uv.shape[0] != features.shape[0] or uv.shape[2] != 2:
        raise ValueError(
            f"features (B, C, h, w) and uv (B, N, 2): got {tuple(features.shape)} and "
            f"{tuple(uv.shape)}"
        )
    H, W = image_size
    # grid_sample with align_corners=False maps -1 / +1 to the outer edges of the map, which
    # are the image's edges -0.5 and W - 0.5.
    grid = torch.stack([(2 * uv[..., 0] + 1) / W - 1, (2 * uv[..., 1] + 1) / H - 1], dim=-1)
    out = F.grid_sample(
        features, grid[:, None].to(features.dtype), mode="bilinear", align_corners=False
    )  # (B, C, 1, N)
    return F.normalize(out[:, :, 0].transpose(1, 2), dim=-1)
