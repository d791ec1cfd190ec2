"""Typed training configuration: dataclasses whose fields are documented where declared.

Presets are YAML files (configs/train/*.yaml) loaded into `TrainConfig` with `load_config`;
unknown keys and wrongly typed values raise ConfigError naming the key. The CLI generates one
flag per leaf field (`--optim.lr 3e-4`, see `leaf_fields`), and the resolved config is saved
beside every run as plain data (`to_dict` -> yaml.safe_dump) and inside every checkpoint.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from posecore.config import ConfigError, from_plain, read_yaml, set_field, to_plain
from posecore.config import leaf_fields as _leaf_fields
from posecore.config import option as _f

#: the network's canvas sides must be multiples of this (its deepest stride)
CANVAS_MULTIPLE = 32

__all__ = [
    "AugmentConfig",
    "ConfigError",
    "DataConfig",
    "DataSource",
    "LossConfig",
    "MemoryConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainConfig",
    "from_dict",
    "leaf_fields",
    "load_config",
    "parse_data_source",
    "set_field",
    "to_dict",
]


@dataclass
class DataSource:
    """One dataset folder (posecore.records format) and its share of the training samples."""

    path: str = _f("", "dataset folder (holds dataset.json)")
    weight: float = _f(1.0, "relative sampling weight of this dataset (> 0)")
    name: str = _f("", "short name for logs (default: the folder name)")


@dataclass
class DataConfig:
    """What to train on and how samples are made."""

    sources: list[DataSource] = _f([], "datasets with mixing weights (--data name=DIR:W)")
    split: str = _f("train", "split folder of every dataset to train on")
    val_sources: list[DataSource] = _f(
        [],
        "datasets to validate on, instead of the training data's own val split or hold-out "
        "(--val DIR): their splits named val_split or val_split_* (e.g. val_L0 .. val_L3)",
    )
    val_split: str = _f("val", "split folder to validate on, where a dataset has it")
    val_holdout: float = _f(
        0.1, "share of training images held out for validation when no dataset has val_split"
    )
    val_max_images: int = _f(
        64, "at most this many validation samples (a fixed draw, the same for every seed)"
    )
    categories: list[str] = _f([], "categories to train (empty: every labelled category)")
    roles: list[str] = _f(["target"], "object roles (scene_gt_c2f role) to train on")
    image_size: list[int] = _f([320, 448], "training canvas [H, W], multiples of 32")
    min_visible_vertices: int = _f(
        16, "resample when fewer vertices remain visible after augmentation"
    )
    mask_margin_px: int = _f(
        4, "a vertex counts as on the visible mask within this many pixels of it"
    )
    background_samples: int = _f(5, "background features per image, outside the object")
    occluder_samples: int = _f(
        0,
        "more background features per image from the occluders over the object: stride-8 "
        "cells wholly inside its full mask and outside every visible mask (0: none)",
    )
    workers: int = _f(2, "DataLoader worker processes (0: load in the main process)")
    max_resample: int = _f(20, "attempts to replace a bad or empty sample before giving up")
    decoded_cache_mb: int = _f(
        512,
        "MB of decoded images and masks each loader process keeps, so that a file drawn "
        "again is not decoded again (train/decoded_cache.py; 0: decode every time)",
    )
    feature_cache_draws: int = _f(
        0,
        "K > 0: each training object is drawn under one of K fixed augmentations, and the "
        "frozen encoder's features of each (object, draw) are computed once and kept in "
        "memory with its labels (train/feature_cache.py; needs optim.encoder_lr_ratio 0); "
        "0: a new augmentation every time, no cache",
    )


@dataclass
class AugmentConfig:
    """On-the-fly augmentation (docs/method.md section 3), all drawn from each sample's own seed."""

    scale_range: list[float] = _f(
        [1.0, 1.0],
        "scale augmentation factor s range [lo, hi]: the object's distance becomes d * s "
        "(image content scaled by 1 / s, border padded with textures); [1, 1] = off",
    )
    scale_p: float = _f(0.5, "probability of applying scale augmentation to a sample")
    object_size: float = _f(
        0.0,
        "bring each sample's target to this apparent size first (the longer side of its "
        "projected cuboid's box, canvas pixels; at most 4x either way), then scale-augment "
        "around it: NeMo's per-object distance normalisation; 0: the scene's own scale",
    )
    center: bool = _f(
        False, "move the object's origin to the canvas centre first (object-centred crops)"
    )
    crop_size: list[int] = _f(
        [],
        "[h, w], multiples of 32 within the canvas: after the geometric ops, a training sample "
        "is this window around its target (the centre of the target's full-mask box, moved by "
        "up to crop_jitter of the window's side; textures where it leaves the canvas), so that "
        "the network's pixels go to the labelled object (train/data.py); []: the whole canvas. "
        "Validation and inference keep data.image_size",
    )
    crop_jitter: float = _f(
        0.15, "the crop window's centre lies up to this share of its side off the target's"
    )
    textures: str = _f(
        "builtin",
        "padding textures: builtin (offline photos + procedural), procedural, or a folder "
        "of images (e.g. the DTD release)",
    )
    hflip_p: float = _f(0.5, "probability of a horizontal flip (vertex labels re-indexed)")
    translate: float = _f(0.0, "random 2D translation, up to this share of the canvas side")
    brightness: float = _f(0.3, "colour jitter: brightness factor in [1 - x, 1 + x]")
    contrast: float = _f(0.3, "colour jitter: contrast factor in [1 - x, 1 + x]")
    saturation: float = _f(0.3, "colour jitter: saturation factor in [1 - x, 1 + x]")
    hue: float = _f(0.03, "colour jitter: hue shift in [-x, x] turns")
    grayscale_p: float = _f(
        0.0, "probability of turning the image grey (luma, the same in all three channels)"
    )
    blur_p: float = _f(0.0, "probability of a Gaussian blur")
    blur_sigma: list[float] = _f([0.5, 2.0], "Gaussian blur sigma range [lo, hi], pixels")
    noise_p: float = _f(0.0, "probability of Gaussian sensor noise")
    noise_std: list[float] = _f(
        [2.0, 10.0],
        "sensor noise standard deviation range [lo, hi], in 0-255 pixel units (one std per "
        "sample, independent noise per pixel and channel)",
    )
    jpeg_p: float = _f(0.0, "probability of a JPEG encode / decode round trip (OpenCV)")
    jpeg_quality: list[int] = _f([30, 90], "JPEG quality range [lo, hi], integers in [1, 100]")
    erase_p: float = _f(
        0.0,
        "probability of random erasing: rectangles of noise or a texture patch over the "
        "object, removed from its visible mask (occlusion; the full mask is kept)",
    )
    erase_area: list[float] = _f(
        [0.05, 0.25],
        "area of each erased rectangle, share range [lo, hi] of the object's box (its full "
        "mask's, else its visible mask's, else the canvas); aspect ratio in [0.3, 3.3]",
    )
    erase_count: int = _f(1, "erase up to this many rectangles (uniform in 1..n)")
    background_p: float = _f(
        0.0,
        "probability of replacing the background: every pixel outside the visible masks of "
        "all labelled objects (any category or role) becomes a random photo / texture; "
        "unlabelled occluders are replaced too",
    )
    backgrounds: str = _f(
        "builtin",
        "background images: builtin (offline photos + procedural), procedural, or a folder "
        "of images",
    )

    def __post_init__(self) -> None:
        problem = self.problem()
        if problem is not None:
            raise ValueError(f"{problem[0]}: {problem[1]}")

    def problem(self) -> tuple[str, str] | None:
        """(key, what is wrong) of the first out-of-range option added for the photometric,
        erasing and background augmentation, or None. (The older options are checked by
        TrainConfig.validate.)"""
        for name in ("grayscale_p", "blur_p", "noise_p", "jpeg_p", "erase_p", "background_p"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
                return name, f"expected a probability in [0, 1], got {v!r}"
        ranges: dict[str, tuple[Any, float, float, str, bool]] = {
            "blur_sigma": (self.blur_sigma, 0.0, 50.0, "0 < lo <= hi <= 50", True),
            "noise_std": (self.noise_std, 0.0, 255.0, "0 <= lo <= hi <= 255", False),
            "jpeg_quality": (self.jpeg_quality, 1, 100, "integers 1 <= lo <= hi <= 100", False),
            "erase_area": (self.erase_area, 0.0, 1.0, "shares 0 < lo <= hi <= 1", True),
        }
        for name, (r, least, most, want, open_lo) in ranges.items():
            ok = isinstance(r, list | tuple) and len(r) == 2
            ok = ok and all(
                not isinstance(x, bool) and isinstance(x, int | float) and math.isfinite(x)
                for x in r
            )
            if ok:
                lo, hi = r
                ok = (lo > least if open_lo else lo >= least) and lo <= hi <= most
                if name == "jpeg_quality":
                    ok = ok and all(int(x) == x for x in r)
            if not ok:
                return name, f"expected [lo, hi] with {want}, got {r!r}"
        n = self.erase_count
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            return "erase_count", f"expected an integer >= 1, got {n!r}"
        return None

    def validate(self) -> None:
        """Raise ConfigError naming `augment.KEY` when an option (see `problem`) is out of
        range; for values set after construction (command-line flags)."""
        problem = self.problem()
        if problem is not None:
            raise ConfigError(f"augment.{problem[0]}: {problem[1]}")


@dataclass
class ModelConfig:
    """The feature extractor (train.backbones)."""

    backbone: str = _f("resnet50", "resnet50 | resnet18 | efficientnet_lite0")
    pretrained: str = _f(
        "imagenet",
        "imagenet (packaged for efficientnet_lite0; for resnets torchvision's cached file, "
        "never downloaded), "
        "a state-dict path, or none",
    )
    feature_dim: int = _f(128, "feature channels (unit norm)")
    decoder_channels: int = _f(256, "channels of the stride-8 U-Net decoder")
    freeze_encoder_bn: bool = _f(
        False, "keep the encoder's BatchNorm statistics and affine fixed (small batches)"
    )


@dataclass
class MemoryConfig:
    """The neural mesh memory (docs/method.md section 2-3)."""

    n_vertices: int = _f(1100, "cuboid vertices per category (about; posecore.cuboid)")
    momentum: float = _f(0.96, "vertex feature EMA momentum m: C <- norm(m C + (1 - m) f)")
    clutter_size: int = _f(2560, "background feature FIFO queue length")


@dataclass
class LossConfig:
    """The contrastive loss (docs/method.md section 3, train.loss)."""

    temperature: float = _f(0.07, "softmax temperature T")
    clutter_weight: float = _f(0.005, "weight of each clutter term: its logit gets + log(w)")
    neighbour_radius: float = _f(
        1.5, "vertices closer than this many grid spacings are not negatives"
    )
    background_weight: float = _f(0.1, "weight of mean(background . vertex memory)")
    max_vertices: int = _f(
        0,
        "at most this many of a batch's visible vertices enter the cross-entropy (a uniform "
        "draw, seeded by seed, step and micro-batch); the memory update still uses all of "
        "them (train.loss.subsample_visible); 0: all",
    )


@dataclass
class OptimConfig:
    """Optimiser, schedule and batch (one step = one optimiser update)."""

    optimizer: str = _f("adam", "adam | adamw")
    lr: float = _f(1e-4, "peak learning rate")
    weight_decay: float = _f(1e-4, "weight decay (L2 for adam, decoupled for adamw)")
    betas: list[float] = _f([0.9, 0.999], "Adam betas")
    batch_size: int = _f(16, "images per forward pass per process")
    accumulate: int = _f(10, "forward passes per optimiser step (gradient accumulation)")
    max_steps: int = _f(10000, "optimiser steps of the run (the schedule's length)")
    warmup_steps: int = _f(200, "linear warm-up steps")
    schedule: str = _f("cosine", "cosine | constant (after warm-up)")
    min_lr_ratio: float = _f(0.05, "cosine floor as a share of lr")
    encoder_lr_ratio: float = _f(
        1.0,
        "the pretrained encoder's learning rate as a share of the decoder's (1: one rate; "
        "< 1 keeps more of the ImageNet features; 0 freezes the encoder, BatchNorm included, "
        "and skips its backward pass)",
    )
    clip_grad_norm: float = _f(5.0, "clip the gradient norm (0: off)")
    amp: bool = _f(
        True,
        "mixed precision: the network's forward pass in amp_dtype autocast (on CUDA; with "
        "bfloat16 on the CPU too)",
    )
    amp_dtype: str = _f(
        "float16",
        "float16 (with gradient scaling; CUDA only: on the CPU amp stays off) | bfloat16 (no "
        "scaling needed; CUDA or CPU)",
    )


#: the autocast dtypes of `optim.amp_dtype`
AMP_DTYPES = ("float16", "bfloat16")

#: what `device` accepts
DEVICES = "auto | cpu | cuda | cuda:N"
_DEVICE_RE = re.compile(r"auto|cpu|cuda(:\d+)?")


def _number(where: str, value: float, lo: float, hi: float = math.inf, *, open_lo=False) -> None:
    """ConfigError naming `where` unless `value` is finite and in [lo, hi] ((lo, hi] with
    open_lo)."""
    if math.isfinite(value) and (value > lo if open_lo else value >= lo) and value <= hi:
        return
    if hi == math.inf:
        want = f"{'>' if open_lo else '>='} {lo:g}"
    else:
        want = f"in {'(' if open_lo else '['}{lo:g}, {hi:g}]"
    raise ConfigError(f"{where}: expected a number {want}, got {value!r}")


@dataclass
class TrainConfig:
    """Everything a training run needs; saved as plain data in every checkpoint."""

    data: DataConfig = field(default_factory=DataConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    seed: int = _f(0, "base seed (model init, memory init, sample order and augmentation)")
    device: str = _f("auto", "auto | cpu | cuda | cuda:N")
    log_every: int = _f(10, "steps between log lines (CSV, TensorBoard)")
    val_every: int = _f(500, "steps between validations (0: only at the end)")
    checkpoint_every: int = _f(500, "steps between checkpoints (always one at the end)")
    threads: int = _f(0, "torch CPU threads per process (0: torch's default)")

    def validate(self) -> None:
        """Raise ConfigError naming the first field with an impossible value."""
        self.augment.validate()
        d, o = self.data, self.optim
        if len(d.image_size) != 2 or any(
            int(s) != s or s <= 0 or s % CANVAS_MULTIPLE for s in d.image_size
        ):
            raise ConfigError(
                f"data.image_size: expected [H, W] multiples of {CANVAS_MULTIPLE}, "
                f"got {d.image_size}"
            )
        for s in d.sources:
            if not (s.weight > 0 and math.isfinite(s.weight)):
                raise ConfigError(f"data.sources[{s.path}].weight: expected > 0, got {s.weight}")
        if not 0.0 <= d.val_holdout < 1.0:
            raise ConfigError(f"data.val_holdout: expected in [0, 1), got {d.val_holdout}")
        if int(d.decoded_cache_mb) != d.decoded_cache_mb or d.decoded_cache_mb < 0:
            raise ConfigError(
                f"data.decoded_cache_mb: expected an integer >= 0, got {d.decoded_cache_mb}"
            )
        if int(d.feature_cache_draws) != d.feature_cache_draws or d.feature_cache_draws < 0:
            raise ConfigError(
                f"data.feature_cache_draws: expected an integer >= 0, got {d.feature_cache_draws}"
            )
        if d.feature_cache_draws and o.encoder_lr_ratio != 0.0:
            raise ConfigError(
                f"data.feature_cache_draws: {d.feature_cache_draws} caches the encoder's "
                f"features, which needs a frozen encoder (optim.encoder_lr_ratio 0), got "
                f"optim.encoder_lr_ratio {o.encoder_lr_ratio}"
            )
        if self.model.backbone not in ("resnet50", "resnet18", "efficientnet_lite0"):
            raise ConfigError(
                "model.backbone: expected resnet50 | resnet18 | efficientnet_lite0, "
                f"got {self.model.backbone!r}"
            )
        a = self.augment
        if len(a.scale_range) != 2 or not 0 < a.scale_range[0] <= a.scale_range[1]:
            raise ConfigError(f"augment.scale_range: expected 0 < lo <= hi, got {a.scale_range}")
        if not 0 <= a.translate < 1:
            raise ConfigError(f"augment.translate: expected in [0, 1), got {a.translate}")
        if o.optimizer not in ("adam", "adamw"):
            raise ConfigError(f"optim.optimizer: expected adam | adamw, got {o.optimizer!r}")
        if o.schedule not in ("cosine", "constant"):
            raise ConfigError(f"optim.schedule: expected cosine | constant, got {o.schedule!r}")
        if o.amp_dtype not in AMP_DTYPES:
            raise ConfigError(
                f"optim.amp_dtype: expected {' | '.join(AMP_DTYPES)}, got {o.amp_dtype!r}"
            )
        for name in ("batch_size", "accumulate", "max_steps"):
            if getattr(o, name) < 1:
                raise ConfigError(f"optim.{name}: expected >= 1, got {getattr(o, name)}")
        if not 0 < self.memory.momentum < 1:
            raise ConfigError(f"memory.momentum: expected in (0, 1), got {self.memory.momentum}")
        if self.memory.clutter_size < 1:
            raise ConfigError(f"memory.clutter_size: expected >= 1, got {self.memory.clutter_size}")
        if not (self.loss.temperature > 0 and self.loss.clutter_weight > 0):
            raise ConfigError("loss.temperature and loss.clutter_weight: expected > 0")
        if d.background_samples < 1:
            raise ConfigError(f"data.background_samples: expected >= 1, got {d.background_samples}")
        a = self.augment
        _number("optim.lr", o.lr, 0.0, open_lo=True)
        _number("optim.weight_decay", o.weight_decay, 0.0)
        if len(o.betas) != 2 or not all(math.isfinite(b) and 0.0 <= b < 1.0 for b in o.betas):
            raise ConfigError(f"optim.betas: expected two numbers in [0, 1), got {o.betas}")
        _number("optim.min_lr_ratio", o.min_lr_ratio, 0.0, 1.0)
        _number("optim.encoder_lr_ratio", o.encoder_lr_ratio, 0.0, 1.0)
        _number("optim.clip_grad_norm", o.clip_grad_norm, 0.0)
        for name in ("scale_p", "hflip_p", "brightness", "contrast", "saturation"):
            _number(f"augment.{name}", getattr(a, name), 0.0, 1.0)
        _number("augment.hue", a.hue, 0.0, 0.5)
        _number("augment.object_size", a.object_size, 0.0)
        _number("augment.crop_jitter", a.crop_jitter, 0.0, 0.5)
        if a.crop_size and (
            len(a.crop_size) != 2
            or any(int(c) != c or c <= 0 or c % CANVAS_MULTIPLE for c in a.crop_size)
            or any(c > s for c, s in zip(a.crop_size, d.image_size, strict=True))
        ):
            raise ConfigError(
                f"augment.crop_size: expected [] or [h, w], multiples of {CANVAS_MULTIPLE} "
                f"within data.image_size {d.image_size}, got {a.crop_size}"
            )
        _number("loss.neighbour_radius", self.loss.neighbour_radius, 0.0)
        _number("loss.background_weight", self.loss.background_weight, 0.0)
        at_least = {
            "optim.warmup_steps": (o.warmup_steps, 0),
            "data.workers": (d.workers, 0),
            "data.val_max_images": (d.val_max_images, 1),
            "data.max_resample": (d.max_resample, 0),
            "data.mask_margin_px": (d.mask_margin_px, 0),
            "data.occluder_samples": (d.occluder_samples, 0),
            "loss.max_vertices": (self.loss.max_vertices, 0),
            "data.min_visible_vertices": (d.min_visible_vertices, 1),
            "model.feature_dim": (self.model.feature_dim, 1),
            "model.decoder_channels": (self.model.decoder_channels, 1),
            "memory.n_vertices": (self.memory.n_vertices, 8),
            "log_every": (self.log_every, 1),
            "val_every": (self.val_every, 0),
            "checkpoint_every": (self.checkpoint_every, 0),
            "threads": (self.threads, 0),
        }
        for where, (value, least) in at_least.items():
            if value < least:
                raise ConfigError(f"{where}: expected an integer >= {least}, got {value}")
        if not _DEVICE_RE.fullmatch(self.device):
            raise ConfigError(f"device (--device): expected {DEVICES}, got {self.device!r}")


# --------------------------------------------------------------------------- plain data


def to_dict(cfg: Any) -> Any:
    """A config dataclass -> nested dicts / lists / scalars (yaml.safe_dump-able)."""
    return to_plain(cfg)


def from_dict(data: Any, where: str = "config") -> TrainConfig:
    """Plain nested dicts (a YAML preset or a checkpoint's config) -> TrainConfig; missing keys
    take their defaults, unknown keys and wrong types raise ConfigError (posecore.config)."""
    return from_plain(TrainConfig, data, where)


def load_config(path: str | Path) -> TrainConfig:
    """Read a YAML preset (safe loader) into TrainConfig."""
    return from_dict(read_yaml(path), where=str(path))


def leaf_fields() -> list[tuple[str, Any, str]]:
    """(dotted name, type, help) of every scalar or list field of TrainConfig, e.g.
    ("optim.lr", float, ...). data.sources and data.val_sources are left out: the CLI sets
    them with --data and --val."""
    return _leaf_fields(TrainConfig, skip=("data.sources", "data.val_sources"))


def parse_data_source(text: str, flag: str = "--data") -> DataSource:
    """`DIR`, `DIR:WEIGHT`, `NAME=DIR` or `NAME=DIR:WEIGHT` -> DataSource (errors name `flag`)."""
    name = ""
    rest = text
    head, sep, tail = text.partition("=")
    if sep and "/" not in head and head:
        name, rest = head, tail
    weight = 1.0
    base, sep, w = rest.rpartition(":")
    if sep:
        try:
            weight = float(w)
            rest = base
        except ValueError:
            pass
    if not rest:
        raise ConfigError(f"{flag} {text!r}: expected DIR, DIR:WEIGHT or NAME=DIR:WEIGHT")
    if not (weight > 0 and math.isfinite(weight)):
        raise ConfigError(f"{flag} {text!r}: expected a weight > 0, got {weight}")
    return DataSource(path=rest, weight=weight, name=name or Path(rest).name)
