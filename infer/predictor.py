"""The predictor: a trained checkpoint + the coarse-to-fine estimator, on full images.

An image (H, W, 3) with its camera K is put on the network's canvas (resized keeping the
aspect ratio, padded centred; K follows through posecore.imageops), the network gives the
stride-8 feature map, and the estimator works at that resolution with the feature map's own K.
Poses are 3D, so they hold for the original image unchanged.

The canvas is, in this order of precedence: `image_scale` (the image resized by that factor,
padded up to multiples of 32: the canvas follows each image's size), `image_size` (a fixed
canvas the image is fitted into), or the training canvas. The network is fully convolutional,
so it need not see the training canvas: on the demo's 320 x 240 renders (trained fitted into
192 x 256, i.e. at scale 0.8) inference at scale 1.0 raised L0 accuracy at pi/6 from 0.71 to
0.95, because the objects cover more stride-8 cells (docs/results.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from infer.coarse import propose_at
from infer.config import InferConfig
from infer.estimate import NULL_TRACE, CategoryModel, Estimate, NullTrace, Trace, estimate
from posecore import imageops
from posecore.imageops import LabelledImage
from train.config import CANVAS_MULTIPLE


def _ceil_to(x: int, m: int) -> int:
    return max(m, -(-x // m) * m)


@dataclass
class Prepared:
    """An image ready for the estimator: feature map (C, h, w), its K (3, 3), the canvas
    scale s and offset (left, top) mapping image pixels u to canvas pixels s u + left."""

    feature_map: torch.Tensor
    K_feat: np.ndarray
    scale: float
    offset: tuple[int, int]
    seconds: float


class Predictor:
    """Loads a checkpoint once; `predict(rgb, K)` returns the estimates of one image."""

    def __init__(
        self, checkpoint: str | Path, device: str = "cpu", config: InferConfig | None = None
    ):
        from train.backbones import feature_intrinsics
        from train.checkpoint import load_model

        self._feature_intrinsics = feature_intrinsics
        self.config = config or InferConfig()
        self.device = torch.device(device)
        loaded = load_model(checkpoint, self.device)
        self.net, self.bank, self.train_config = loaded.model, loaded.bank, loaded.config
        self.length_unit = loaded.length_unit
        self.canvas = tuple(self.config.image_size or self.train_config.data.image_size)
        cache_dir = self.config.cache_path()
        self.models = []
        for name in self.bank.categories:
            nm = self.bank[name]
            self.models.append(
                CategoryModel(
                    name, nm.cuboid(), nm.vertex_features.detach().float().cpu(),
                    nm.clutter_mean.detach().float().cpu(), cache_dir,
                )
            )  # fmt: skip

    @property
    def categories(self) -> list[str]:
        return [m.name for m in self.models]

    def canvas_for(self, height: int, width: int) -> tuple[int, int]:
        """The canvas (H, W) an image of this size is put on (see the module docstring)."""
        if self.config.image_scale is None:
            return self.canvas
        s = self.config.image_scale
        return (
            _ceil_to(round(height * s), CANVAS_MULTIPLE),
            _ceil_to(round(width * s), CANVAS_MULTIPLE),
        )

    def prepare(self, rgb: np.ndarray, K: np.ndarray) -> Prepared:
        """Fit an RGB uint8 image (H, W, 3) into the canvas and compute its feature map."""
        t0 = time.perf_counter()
        img = LabelledImage(rgb, np.asarray(K, float), [], None, None)
        Hc, Wc = self.canvas_for(img.height, img.width)
        s = self.config.image_scale or min(Wc / img.width, Hc / img.height)
        w, h = max(1, round(img.width * s)), max(1, round(img.height * s))
        if (w, h) != (img.width, img.height):
            img = imageops.resize(img, w, h)
        left, top = (Wc - w) // 2, (Hc - h) // 2
        if (w, h) != (Wc, Hc):
            img = imageops.pad(img, left, top, Wc - w - left, Hc - h - top)
        x = torch.from_numpy(np.ascontiguousarray(img.rgb)).permute(2, 0, 1)[None].float() / 255.0
        with torch.no_grad():
            fmap = self.net(self.net.normalize(x.to(self.device)))[0].float().cpu()
        K_feat = self._feature_intrinsics(img.K, (Hc, Wc), self.net.stride)
        return Prepared(fmap, K_feat, w / rgb.shape[1], (left, top), time.perf_counter() - t0)

    def box_proposals(self, prep: Prepared, boxes: dict[str, list[list[float]]]):
        """Proposals at the centres of 2D boxes [x, y, w, h] (image pixels), per category."""
        out = {}
        stride = self.net.stride
        for m in self.models:
            bxs = boxes.get(m.name, [])
            if not bxs:
                continue
            centres = []
            for x, y, bw, bh in bxs:
                u = (x + (bw - 1) / 2) * prep.scale + prep.offset[0]
                v = (y + (bh - 1) / 2) * prep.scale + prep.offset[1]
                centres.append(((u + 0.5) / stride - 0.5, (v + 0.5) / stride - 0.5))
            fmap = prep.feature_map
            cache = m.cache(prep.K_feat, fmap.shape[2], self.config.grid)
            out[m.name] = propose_at(fmap, m.vertex_features, m.clutter, cache, prep.K_feat,
                                     np.array(centres), self.config.coarse)  # fmt: skip
        return out

    def predict(
        self,
        rgb: np.ndarray,
        K: np.ndarray,
        boxes: dict[str, list[list[float]]] | None = None,
        trace: Trace | NullTrace = NULL_TRACE,
    ) -> tuple[list[Estimate], dict]:
        """Estimates of one image (poses cam_from_obj in the image's camera, metres or the
        dataset's unit) and {"features": s, "estimate": s, "prepared": Prepared}; boxes: 2D
        boxes per category to start from instead of the coarse search; trace: see
        infer.estimate.Trace (default: records nothing)."""
        prep = self.prepare(rgb, K)
        t0 = time.perf_counter()
        init = self.box_proposals(prep, boxes) if boxes is not None else None
        ests = estimate(
            prep.feature_map, prep.K_feat, self.models, self.config, init=init, trace=trace
        )
        return ests, {
            "features": prep.seconds,
            "estimate": time.perf_counter() - t0,
            "prepared": prep,
        }
