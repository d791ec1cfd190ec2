"""ResNet encoders (torchvision architectures) giving the stride-8, 16 and 32 maps.

Weights: None = random init; a path = a torchvision-format ImageNet state dict on disk
(loaded strictly, e.g. `resnet50-0676ba61.pth` copied from an online machine); "imagenet" =
torchvision's ImageNet weights from its local cache (`$TORCH_HOME/hub/checkpoints/`, where an
online torchvision keeps its downloads). Nothing is downloaded: the project runs offline, so a
missing file is an error that says where to put it or to pass a path.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

#: ImageNet input normalisation of torchvision's weights (RGB in [0, 1]).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

#: name -> (torchvision.models builder, its weights enum, channels at strides 8, 16, 32).
#: torchvision is imported where a ResNet is built, not with this module: importing it pulls in
#: torchvision.ops and with them torch._dynamo, about 3 of the 6 CPU-s a `c2f train` or
#: `c2f infer` process spent importing on this CPU (2026-12-25, docs/performance.md), and the
#: default encoder (EfficientNet-Lite0) never needs it.
_BUILDERS = {
    "resnet18": ("resnet18", "ResNet18_Weights", (128, 256, 512)),
    "resnet50": ("resnet50", "ResNet50_Weights", (512, 1024, 2048)),
}


def _models():
    import torchvision.models

    return torchvision.models


def imagenet_weights_path(name: str) -> Path:
    """The cached torchvision ImageNet weights of ResNet `name` (IMAGENET1K_V1, the weights the
    reference code used), never downloaded.

    Raises:
        FileNotFoundError: not in the cache; the message names the file to copy there and the
            alternatives (a state-dict path, or `none` for random init).
    """
    _, weights_enum, _ = _BUILDERS[name]
    url = getattr(_models(), weights_enum).IMAGENET1K_V1.url
    path = Path(torch.hub.get_dir()) / "checkpoints" / url.rsplit("/", 1)[-1]
    if not path.is_file():
        raise FileNotFoundError(
            f"{name} ImageNet weights are not bundled and are never downloaded: copy "
            f"{path.name} (torchvision's file) to {path.parent}/, or pass a state-dict file "
            "(--pretrained PATH), or pretrained: none for random init"
        )
    return path


class ResNetEncoder(nn.Module):
    """A torchvision ResNet through layer4 without the classifier.

    forward: normalised images (B, 3, H, W) -> [layer2 (B, C8, H/8, W/8), layer3 (B, C16,
    H/16, W/16), layer4 (B, C32, H/32, W/32)] (sizes rounded up).
    """

    def __init__(self, name: str, weights: str | Path | None = None) -> None:
        super().__init__()
        if name not in _BUILDERS:
            raise ValueError(f"name: expected one of {sorted(_BUILDERS)}, got {name!r}")
        builder, _, channels = _BUILDERS[name]
        net = getattr(_models(), builder)(weights=None)
        if weights is not None:
            path = imagenet_weights_path(name) if str(weights) == "imagenet" else Path(weights)
            if not path.is_file():
                raise FileNotFoundError(f"{name} weights: {path} not found")
            state = torch.load(path, map_location="cpu", weights_only=True)
            if isinstance(state, dict) and "state_dict" in state:
                state = state["state_dict"]
            net.load_state_dict(state, strict=True)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool)
        self.layer1, self.layer2, self.layer3, self.layer4 = (
            net.layer1,
            net.layer2,
            net.layer3,
            net.layer4,
        )
        self.channels = channels

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.layer1(self.stem(x))
        c8 = self.layer2(x)
        c16 = self.layer3(c8)
        c32 = self.layer4(c16)
        return [c8, c16, c32]
