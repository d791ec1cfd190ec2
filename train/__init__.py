"""train: datasets over posecore records, backbones, neural mesh memory, loss, loop.

The public surface for other packages (infer) and users, imported lazily so that `import
train` loads no torch (train.cli sets OpenMP's wait policy before torch is loaded):

    load_model(path, device) -> LoadedModel(model, bank, config, step, length_unit)
                                (unpacks as model, bank, config; see train.checkpoint)
    FeatureNet, FEATURE_STRIDE, feature_intrinsics, sample_at_pixels   (train.backbones)
    NeuralMesh, NeuralMeshBank                                          (train.memory)
    TrainConfig, load_config                                            (train.config)
    train                                                               (train.loop)

Modules: config, data, backbones, memory, loss, loop, validation, checkpoint, distributed,
cli.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "FEATURE_STRIDE",
    "FeatureNet",
    "LoadedModel",
    "NeuralMesh",
    "NeuralMeshBank",
    "TrainConfig",
    "feature_intrinsics",
    "load_config",
    "load_model",
    "sample_at_pixels",
    "train",
]

_WHERE = {
    "FEATURE_STRIDE": "train.backbones",
    "FeatureNet": "train.backbones",
    "feature_intrinsics": "train.backbones",
    "sample_at_pixels": "train.backbones",
    "LoadedModel": "train.checkpoint",
    "load_model": "train.checkpoint",
    "NeuralMesh": "train.memory",
    "NeuralMeshBank": "train.memory",
    "TrainConfig": "train.config",
    "load_config": "train.config",
    "train": "train.loop",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'train' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
