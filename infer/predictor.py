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

Device: the network, the category models (vertex features, clutter), the feature map and with
them the coarse caches, scoring, refinement and pixel competition all live on the predictor's
device, through the same code on a CPU or a GPU; the image goes there as uint8 and the
estimates come back as numpy. `autocast: bf16` runs the network's forward pass in bfloat16
autocast (the feature map is float32 either way). `prepare_many` runs the network on batches
of images that share a canvas (then `predict_prepared` per image).

Calibration (infer.calibration, fitted by infer.calibrate): with a calibration file (config
`calibration`; by default the checkpoint's `<stem>.calibration.json` when `c2f calibrate` wrote
one), every estimate gets extra["probability"], and those under `estimate.min_probability`
(default 0) are dropped.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from infer.calibration import load_calibration
from infer.coarse import propose_at
from infer.config import InferConfig, RefineConfig
from infer.estimate import NULL_TRACE, CategoryModel, Estimate, NullTrace, Trace, estimate
from infer.refine import ClutterBank
from posecore import imageops
from posecore.camera import check_camera
from posecore.imageops import LabelledImage
from train.config import CANVAS_MULTIPLE


def _ceil_to(x: int, m: int) -> int:
    return max(m, -(-x // m) * m)


@dataclass
class Prepared:
    """An image ready for the estimator: feature map (C, h, w) on the predictor's device, its
    K (3, 3), the canvas scale s and offset (left, top) mapping image pixels u to canvas
    pixels s u + left; seconds: its share of the time to fit it and run the network."""

    feature_map: torch.Tensor
    K_feat: np.ndarray
    scale: float
    offset: tuple[int, int]
    seconds: float


def clutter_bank(mesh, refine: RefineConfig, temperature: float) -> ClutterBank | None:
    """The fine stage's clutter bank of a checkpoint's neural mesh (train.memory.NeuralMesh)
    when refine.clutter is 'bank' (None for 'mean'): the queue's filled rows (a queue not yet
    full holds zero rows, which are no background feature), the training's temperature."""
    if refine.clutter == "mean":
        return None
    bank = mesh.clutter.detach().float()
    filled = bank.norm(dim=1) > 0
    if not bool(filled.any()):
        raise ValueError("refine.clutter: 'bank' needs the checkpoint's clutter queue; it is empty")
    return ClutterBank(bank[filled], float(temperature), float(refine.clutter_weight))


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
        self.models = []  # on self.device, where the bank was loaded
        for name in self.bank.categories:
            nm = self.bank[name]
            self.models.append(
                CategoryModel(
                    name, nm.cuboid(), nm.vertex_features.detach().float(),
                    nm.clutter_mean.detach().float(), cache_dir,
                    clutter_bank(nm, self.config.refine, self.train_config.loss.temperature),
                )
            )  # fmt: skip
        self._host_models: list[CategoryModel] | None = None
        self.calibration, self.calibration_path = load_calibration(
            checkpoint, self.config.calibration
        )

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

    def _fit(self, rgb: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, tuple]:
        """(canvas uint8 (Hc, Wc, 3), feature-map K, scale, offset) of an RGB image; ValueError
        for a camera out of posecore.camera's range (whatever its source)."""
        K = check_camera(K, rgb.shape[1], rgb.shape[0], "cam_K")
        img = LabelledImage(rgb, K, [], None, None)
        Hc, Wc = self.canvas_for(img.height, img.width)
        s = self.config.image_scale or min(Wc / img.width, Hc / img.height)
        w, h = max(1, round(img.width * s)), max(1, round(img.height * s))
        if (w, h) != (img.width, img.height):
            img = imageops.resize(img, w, h)
        left, top = (Wc - w) // 2, (Hc - h) // 2
        if (w, h) != (Wc, Hc):
            img = imageops.pad(img, left, top, Wc - w - left, Hc - h - top)
        K_feat = self._feature_intrinsics(img.K, (Hc, Wc), self.net.stride)
        return np.ascontiguousarray(img.rgb), K_feat, w / rgb.shape[1], (left, top)

    def _autocast(self):
        """The network's precision context (config.autocast)."""
        if self.config.autocast == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _features(self, canvases: np.ndarray) -> torch.Tensor:
        """Feature maps (N, C, h, w) float32 on the device of uint8 canvases (N, Hc, Wc, 3)."""
        x = torch.from_numpy(canvases).to(self.device)  # uint8 to the device: 4x less to move
        # NCHW contiguous: the layout the network always saw (a channels-last view of the
        # canvas would take other convolution kernels, and change the features in float32's
        # last bits)
        x = (x.permute(0, 3, 1, 2).float() / 255.0).contiguous()
        with torch.no_grad(), self._autocast():
            fmap = self.net(self.net.normalize(x)).float()
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)  # so that the timing is the network's
        return fmap

    def prepare(self, rgb: np.ndarray, K: np.ndarray) -> Prepared:
        """Fit an RGB uint8 image (H, W, 3) into the canvas and compute its feature map."""
        t0 = time.perf_counter()
        canvas, K_feat, scale, offset = self._fit(rgb, K)
        fmap = self._features(canvas[None])[0]
        return Prepared(fmap, K_feat, scale, offset, time.perf_counter() - t0)

    def prepare_many(
        self, images: Sequence[tuple[np.ndarray, np.ndarray]], batch_size: int = 8
    ) -> list[Prepared]:
        """`prepare` of several (rgb, K): images that share a canvas go through the network
        together, up to batch_size at a time; each Prepared's seconds is its fitting time plus
        its share of its batch's network time. In order."""
        t_fit, fitted = [], []
        for rgb, K in images:
            t0 = time.perf_counter()
            fitted.append(self._fit(rgb, K))
            t_fit.append(time.perf_counter() - t0)
        groups: dict[tuple[int, ...], list[int]] = {}
        for i, f in enumerate(fitted):
            groups.setdefault(f[0].shape, []).append(i)
        out: list[Prepared | None] = [None] * len(fitted)
        for ids in groups.values():
            for b0 in range(0, len(ids), max(1, batch_size)):
                chunk = ids[b0 : b0 + max(1, batch_size)]
                t0 = time.perf_counter()
                fmaps = self._features(np.stack([fitted[i][0] for i in chunk]))
                share = (time.perf_counter() - t0) / len(chunk)
                for j, i in enumerate(chunk):
                    _, K_feat, scale, offset = fitted[i]
                    out[i] = Prepared(fmaps[j], K_feat, scale, offset, t_fit[i] + share)
        return [p for p in out if p is not None]

    def on_host(self, prep: Prepared) -> tuple[Prepared, list[CategoryModel]]:
        """The prepared image and the category models with their tensors on the host, for
        numpy consumers (infer.overlays); the same objects when the predictor is on the CPU."""
        if self.device.type == "cpu":
            return prep, self.models
        if self._host_models is None:
            self._host_models = [
                CategoryModel(
                    m.name,
                    m.mesh,
                    m.vertex_features.cpu(),
                    m.clutter.cpu(),
                    clutter_bank=None if m.clutter_bank is None else m.clutter_bank.to("cpu"),
                )  # fmt: skip
                for m in self.models
            ]
        return replace(prep, feature_map=prep.feature_map.cpu()), self._host_models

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
        return self.predict_prepared(self.prepare(rgb, K), boxes, trace)

    def predict_prepared(
        self,
        prep: Prepared,
        boxes: dict[str, list[list[float]]] | None = None,
        trace: Trace | NullTrace = NULL_TRACE,
    ) -> tuple[list[Estimate], dict]:
        """`predict` of an image already prepared (`prepare`, `prepare_many`)."""
        t0 = time.perf_counter()
        init = self.box_proposals(prep, boxes) if boxes is not None else None
        ests = estimate(
            prep.feature_map, prep.K_feat, self.models, self.config, init=init, trace=trace
        )
        if self.calibration is not None:
            for e in ests:
                e.extra["probability"] = self.calibration.probability(e.extra)
            floor = self.config.estimate.min_probability
            ests = [e for e in ests if e.extra["probability"] >= floor]
        return ests, {
            "features": prep.seconds,
            "estimate": time.perf_counter() - t0,
            "prepared": prep,
        }
