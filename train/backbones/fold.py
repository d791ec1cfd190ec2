"""A frozen encoder's inference copy: every BatchNorm that follows a convolution folded into it.

A frozen encoder (`optim.encoder_lr_ratio 0`) runs its BatchNorm layers in eval mode, so each
is a fixed per-channel affine map y = a x + b. Folded into the convolution before it, the
pair is one convolution with weights a W and bias a c + b (torch.nn.utils.fusion), the same
function up to float rounding. In a profile of the training step on 2 CPU cores (batch 8,
192 x 256) the 48 BatchNorm passes of EfficientNet-Lite0 took about 30 ms of a 360 ms step
and the clamps of ReLU6 about 22 ms; the copy folds the first and does the second in place
where its input has no other use (no autograd graph is kept: the copy has no trainable
parameters). The encoder's forward pass: 65-83 ms against 151-201 ms (docs/performance.md,
"Folded BatchNorm").

The copy is a torch.fx GraphModule traced from the encoder, convolutions and BatchNorms kept
as leaf modules (SameConv2d computes its padding from the input's size, which a symbolic trace
cannot). The encoder itself is untouched: its state dict, checkpoints and resuming are as
before. The copy is valid only while the encoder's weights do not change.
"""

from __future__ import annotations

import copy

import torch
import torch.fx
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

__all__ = ["fold_batchnorms"]


class _LeafTracer(torch.fx.Tracer):
    """Keeps every convolution and BatchNorm a module call (besides torch.nn's own leaves)."""

    def is_leaf_module(self, m: nn.Module, qualname: str) -> bool:
        if isinstance(m, (nn.Conv2d, nn.BatchNorm2d)):
            return True
        return super().is_leaf_module(m, qualname)


def _set_module(root: nn.Module, qualname: str, module: nn.Module) -> None:
    parent_name, _, name = qualname.rpartition(".")
    parent = root.get_submodule(parent_name) if parent_name else root
    setattr(parent, name, module)


def fold_batchnorms(encoder: nn.Module, memory_format=torch.channels_last) -> torch.fx.GraphModule:
    """A copy of `encoder` (in eval mode, no parameter requiring a gradient) whose
    convolution -> BatchNorm pairs are single convolutions and whose ReLU6 clamps run in place
    where that is safe. Same inputs and outputs as `encoder.forward` in eval mode, to float
    rounding (about 1e-6 relative).

    Args:
        encoder: the encoder module (forward: images (B, 3, H, W) -> its feature maps).
        memory_format: of the folded 4-D weights (the training loop runs channels_last).

    Returns:
        The folded GraphModule.
    """
    source = copy.deepcopy(encoder).eval()
    graph = _LeafTracer().trace(source)
    folded = torch.fx.GraphModule(source, graph)
    modules = dict(folded.named_modules())
    for node in list(folded.graph.nodes):
        if node.op != "call_module" or not isinstance(modules[node.target], nn.BatchNorm2d):
            continue
        (conv_node,) = node.args[:1]
        if (
            not isinstance(conv_node, torch.fx.Node)
            or conv_node.op != "call_module"
            or not isinstance(modules[conv_node.target], nn.Conv2d)
            or len(conv_node.users) != 1  # the convolution's raw output is used elsewhere
        ):
            continue
        conv, bn = modules[conv_node.target], modules[node.target]
        _set_module(folded, conv_node.target, fuse_conv_bn_eval(conv, bn))
        node.replace_all_uses_with(conv_node)
        folded.graph.erase_node(node)
    # F.relu6 in place when nothing else reads its input (a folded convolution's output).
    for node in folded.graph.nodes:
        if node.op == "call_function" and node.target is F.relu6:
            src = node.args[0]
            if isinstance(src, torch.fx.Node) and len(src.users) == 1 and src.op != "placeholder":
                node.kwargs = {**node.kwargs, "inplace": True}
    folded.graph.lint()
    folded.recompile()
    folded.delete_all_unused_submodules()
    folded.requires_grad_(False)
    for m in folded.modules():
        if isinstance(m, nn.Conv2d):
            m.weight.data = m.weight.data.contiguous(memory_format=memory_format)
    return folded.eval()
