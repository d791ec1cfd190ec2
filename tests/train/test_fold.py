"""train.backbones.fold: a frozen encoder's BatchNorms folded into its convolutions give the
encoder's own eval-mode outputs (both backbone families, sizes that need SAME padding), and
the encoder itself is left as it was."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from train.backbones import FeatureNet
from train.backbones.fold import fold_batchnorms


def _randomise_batchnorms(module: nn.Module, seed: int) -> None:
    """Running statistics and affine parameters far from the identity, so that a fold that
    dropped or misapplied any of them would show."""
    g = torch.Generator().manual_seed(seed)
    for m in module.modules():
        if isinstance(m, nn.BatchNorm2d):
            n = m.num_features
            m.running_mean.copy_(torch.randn(n, generator=g) * 0.5)
            m.running_var.copy_(torch.rand(n, generator=g) * 2 + 0.2)
            m.weight.data.copy_(torch.randn(n, generator=g))
            m.bias.data.copy_(torch.randn(n, generator=g) * 0.3)


@pytest.mark.parametrize(
    ("backbone", "size"),
    [("efficientnet_lite0", (72, 104)), ("efficientnet_lite0", (64, 96)), ("resnet18", (64, 80))],
)
def test_folded_encoder_gives_the_encoders_eval_outputs(backbone, size):
    torch.manual_seed(0)
    net = FeatureNet(backbone, 16, 32, weights=None).double()
    _randomise_batchnorms(net.encoder, 1)
    net.eval()
    before = {k: v.clone() for k, v in net.encoder.state_dict().items()}
    folded = fold_batchnorms(net.encoder, memory_format=torch.contiguous_format)
    x = torch.randn(2, 3, *size, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        want = net.encoder(x)
        got = folded(x)
    assert len(got) == len(want) == 3
    for w, g in zip(want, got, strict=True):
        assert g.shape == w.shape
        assert torch.allclose(g, w, rtol=1e-10, atol=1e-10 * float(w.abs().max()))
    # Every BatchNorm after a convolution is gone; the encoder keeps all of its own.
    assert not any(isinstance(m, nn.BatchNorm2d) for m in folded.modules())
    assert any(isinstance(m, nn.BatchNorm2d) for m in net.encoder.modules())
    after = net.encoder.state_dict()
    assert after.keys() == before.keys()
    assert all(torch.equal(after[k], before[k]) for k in before)
    assert not any(p.requires_grad for p in folded.parameters())
    assert not folded.training


def test_efficientnet_relu6_runs_in_place_only_on_a_single_use_input():
    net = FeatureNet("efficientnet_lite0", 16, 32, weights=None)
    folded = fold_batchnorms(net.encoder)
    relu6 = [n for n in folded.graph.nodes if n.target is torch.nn.functional.relu6]
    assert len(relu6) == 32  # the stem's and each block's expand / depthwise activations
    for node in relu6:
        assert node.kwargs.get("inplace") is True
        assert len(node.args[0].users) == 1


def test_folded_float32_channels_last_matches_to_rounding():
    """The training loop's setting: float32, channels_last weights and input."""
    torch.manual_seed(3)
    net = FeatureNet("efficientnet_lite0", 16, 32, weights=None)
    _randomise_batchnorms(net.encoder, 4)
    net = net.to(memory_format=torch.channels_last).eval()
    folded = fold_batchnorms(net.encoder)
    x = torch.randn(2, 3, 96, 128).contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        for w, g in zip(net.encoder(x), folded(x), strict=True):
            assert torch.allclose(g, w, rtol=1e-4, atol=1e-4 * float(w.abs().max()))
