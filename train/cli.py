"""`c2f train`: train features and neural meshes on one or more datasets.

    c2f train --config configs/train/cpu.yaml --data DIR [--data NAME=DIR:WEIGHT ...] --out RUN
              [--val DIR ...] [--max-steps N] [--device auto|cpu|cuda|cuda:N] [--resume]
              [--pretrained PATH|imagenet|none] [--optim.lr 3e-4 --data.image_size ... any field]

Scale out with `torchrun --nproc_per_node N -m train.cli ...` (DDP; gloo on CPU, nccl on GPU).
Every field of train.config.TrainConfig has a flag (--section.field VALUE, parsed as YAML);
the resolved config is written to RUN/config.yaml.

Exit codes (docs/design.md, "Command line"): 0 done; 2 bad input (a bad flag, config, dataset,
checkpoint or --pretrained file: one line on stderr naming the file, field or flag, and nothing
written); 1 a failed run (the run stopped after it began writing RUN, e.g. its samples became
unreadable or the device failed).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import warnings
from pathlib import Path
from types import CodeType, TracebackType

from posecore.outputs import check_output_dir, check_overlaps
from train.config import (
    DEVICES,
    ConfigError,
    TrainConfig,
    from_dict,
    leaf_fields,
    load_config,
    parse_data_source,
    set_field,
)

__all__ = [
    "BAD_INPUT_EXIT",
    "FAILED_RUN_EXIT",
    "build_parser",
    "check_device",
    "check_pretrained",
    "main",
    "passive_openmp",
    "resolve_config",
]

#: exit codes (docs/design.md, "Command line")
BAD_INPUT_EXIT, FAILED_RUN_EXIT = 2, 1

#: what --device / device accepts

USAGE = (
    "c2f train --out RUN [--config YAML] [--data [NAME=]DIR[:WEIGHT] ...] [--val DIR ...]\n"
    "                 [--max-steps N] [--device auto|cpu|cuda|cuda:N] [--resume]\n"
    "                 [--pretrained PATH|imagenet|none]"
    "\n                 [--SECTION.FIELD VALUE ...]   (--help lists every flag)"
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="c2f train",
        # The generated usage lists ~50 field flags: too long to read above a one-line error.
        usage=USAGE,
        description="Train scale-invariant contrastive features and neural mesh models.",
        epilog="Under torchrun the same command trains with DistributedDataParallel.",
    )
    ap.add_argument("--config", help="YAML preset (configs/train/*.yaml)")
    ap.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="[NAME=]DIR[:WEIGHT]",
        help="dataset folder, optionally named and weighted; repeat to mix datasets",
    )
    ap.add_argument(
        "--val",
        action="append",
        default=[],
        metavar="DIR",
        help="dataset to validate on (its val / val_* splits), the same for every seed; repeat "
        "to add more (default: the training data's val split, else a fixed hold-out)",
    )
    ap.add_argument("--out", required=True, help="run folder (config, logs, checkpoints)")
    ap.add_argument("--max-steps", type=int, help="optimiser steps (= --optim.max_steps)")
    ap.add_argument("--device", help=f"{DEVICES} (= --device)")
    ap.add_argument("--pretrained", help="imagenet | PATH | none (= --model.pretrained)")
    ap.add_argument("--resume", action="store_true", help="continue RUN/checkpoints/last.pt")
    ap.add_argument(
        "--stop-at-step",
        type=int,
        help="stop (with a checkpoint) after this step; --resume continues the same run",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    group = ap.add_argument_group("config fields (override the preset)")
    for name, _tp, help_ in leaf_fields():
        if name in ("device",):
            continue
        group.add_argument(f"--{name}", dest=f"set::{name}", metavar="VALUE", help=help_)
    return ap


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """Preset (or the checkpoint's config on --resume) + --data + flags -> TrainConfig,
    validated (TrainConfig.validate).

    Raises:
        ConfigError: a bad preset, flag or value (naming the file, field or flag).
        CheckpointError: --resume without --config and no readable RUN/checkpoints/last.pt.
    """
    if args.config:
        cfg = load_config(args.config)
    elif args.resume:
        from train.checkpoint import read_checkpoint

        cfg = from_dict(read_checkpoint(args.out)["config"], where=f"{args.out} (checkpoint)")
    else:
        cfg = TrainConfig()
    if args.data:
        cfg.data.sources = [parse_data_source(d) for d in args.data]
    if args.val:
        cfg.data.val_sources = [parse_data_source(d, "--val") for d in args.val]
    for key, value in vars(args).items():
        if key.startswith("set::") and value is not None:
            set_field(cfg, key[len("set::") :], value)
    if args.max_steps is not None:
        cfg.optim.max_steps = args.max_steps
    if args.device is not None:
        cfg.device = args.device
    if args.pretrained is not None:
        cfg.model.pretrained = args.pretrained
    cfg.validate()
    return cfg


def check_device(name: str) -> None:
    """ConfigError unless this machine has the device `name` (a valid --device value)."""
    if not name.startswith("cuda"):
        return
    import torch

    if not torch.cuda.is_available():
        raise ConfigError(f"device (--device): {name!r}, but CUDA is not available here")
    index = int(name.partition(":")[2] or 0)
    if index >= torch.cuda.device_count():
        raise ConfigError(
            f"device (--device): {name!r}, but this machine has "
            f"{torch.cuda.device_count()} CUDA device(s)"
        )


def _brief(exc: BaseException, limit: int = 240) -> str:
    """An exception as one line: its type and its message, whitespace collapsed, cut."""
    text = str(exc)
    if "Original Traceback" in text:  # re-raised from a DataLoader worker: keep its last line
        text = [ln for ln in text.splitlines() if ln.strip()][-1]
    text = " ".join(text.split())
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def check_pretrained(cfg: TrainConfig, resume: bool = False) -> None:
    """A --pretrained / model.pretrained path must load into the configured backbone (the loop
    would find out only after indexing the data, with a raw torch error).

    Raises:
        ConfigError: not a file, not a PyTorch state dict, or one that does not fit
            model.backbone (strict loading: every key and shape).
    """
    value = cfg.model.pretrained
    if resume or value in ("", "none", "imagenet"):
        return  # --resume loads the checkpoint's weights; imagenet is checked by the backbone
    where = "--pretrained (model.pretrained)"
    path = Path(value)
    if not path.is_file():
        raise ConfigError(
            f"{where}: expected imagenet, none or a state-dict file, got {value!r} "
            f"({'a folder' if path.is_dir() else 'no such file'})"
        )
    import torch

    from train.checkpoint import describe_load_error

    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4" of a foreign file
            warnings.simplefilter("ignore", UserWarning)
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types on foreign or corrupt files
        raise ConfigError(
            f"{where}: {path} is not a PyTorch state-dict file ({describe_load_error(exc)})"
        ) from None
    inner = state.get("state_dict", state) if isinstance(state, dict) else state
    if not isinstance(inner, dict) or not all(isinstance(v, torch.Tensor) for v in inner.values()):
        raise ConfigError(
            f"{where}: {path}: expected a state dict (parameter name -> tensor), got "
            f"{type(inner).__name__}"
        )
    from train.backbones import build_feature_net

    try:
        build_feature_net(
            cfg.model.backbone, cfg.model.feature_dim, cfg.model.decoder_channels, path
        )
    except (RuntimeError, ValueError, KeyError) as exc:
        raise ConfigError(
            f"{where}: {path} does not fit model.backbone {cfg.model.backbone!r} "
            f"({_mismatch(str(exc)) or _brief(exc)})"
        ) from None


def _mismatch(message: str) -> str:
    """torch's multi-line load_state_dict error in brief: '3 missing key(s), e.g. "fc.bias";
    1 size mismatch(es), e.g. "conv1.weight"' ('' when it is not such an error)."""
    parts = []
    for label, head in (("missing", "Missing key(s)"), ("unexpected", "Unexpected key(s)")):
        for line in message.splitlines():
            if head in line:
                keys = re.findall(r'"([^"]+)"', line)
                parts.append(f"{len(keys)} {label} key(s), e.g. {keys[0]!r}" if keys else label)
    sizes = re.findall(r"size mismatch for ([^:]+):", message)
    if sizes:
        parts.append(f"{len(sizes)} size mismatch(es), e.g. {sizes[0]!r}")
    return "; ".join(parts)


def passive_openmp() -> None:
    """Make OpenMP threads sleep rather than spin while waiting (unless the user chose).

    Must run before torch is imported (libgomp reads it once). With spinning threads a CPU
    shared with any other busy process (a DataLoader worker, a second job) trains up to 30x
    slower; measured on 2 cores: 4.3 s vs 0.13 s per ResNet-18 step.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _raised_in(tb: TracebackType | None, code: CodeType) -> bool:
    """Whether a traceback passes through the function whose code object is `code`."""
    while tb is not None:
        if tb.tb_frame.f_code is code:
            return True
        tb = tb.tb_next
    return False


def _bad_input(exc: BaseException) -> int:
    print(f"c2f train: error: {' '.join(str(exc).split())}", file=sys.stderr)
    return BAD_INPUT_EXIT


def _failed(out: str, exc: BaseException) -> int:
    print(f"c2f train: failed (run {out}): {_brief(exc, 1000)}", file=sys.stderr)
    return FAILED_RUN_EXIT


def _check_out(cfg: TrainConfig, out: Path) -> None:
    """--out can be written and is neither inside nor around a dataset read, nor the
    --pretrained file (posecore.outputs); ConfigError (bad input) if not."""
    pre = cfg.model.pretrained
    inputs = [("--pretrained", pre)] if pre not in (None, "", "imagenet", "none") else []
    # a folder without dataset.json is refused later, by its own message (train.index)
    datasets = [("--data", s.path) for s in cfg.data.sources]
    datasets += [("--val", s.path) for s in cfg.data.val_sources]
    datasets = [(f, p) for f, p in datasets if (Path(p) / "dataset.json").is_file()]
    try:
        check_overlaps([("--out", out)], inputs, datasets)
        check_output_dir(out, "--out")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    """Entry point of `c2f train`; returns the exit code (0 done, 2 bad input, 1 failed)."""
    passive_openmp()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), printed by argparse
        return int(exc.code or 0)
    # Imported here, after passive_openmp (they import torch); before any `except` names them.
    from train.checkpoint import CheckpointError
    from train.index import DataError, build_index

    try:
        cfg = resolve_config(args)
        if not cfg.data.sources:
            raise ConfigError(
                "--data: no dataset given (expected --data DIR, or data.sources in --config)"
            )
        if args.stop_at_step is not None and args.stop_at_step < 1:
            raise ConfigError(f"--stop-at-step: expected an integer >= 1, got {args.stop_at_step}")
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out: expected a run folder, got the file {out}")
        _check_out(cfg, out)
        check_device(cfg.device)
        check_pretrained(cfg, resume=args.resume)
    except (ConfigError, CheckpointError, DataError) as exc:
        return _bad_input(exc)

    from train.loop import train

    try:
        result = train(
            cfg,
            args.out,
            resume=args.resume,
            stop_at_step=args.stop_at_step,
            progress=not args.no_progress,
        )
    except (ConfigError, CheckpointError) as exc:
        # The loop raises these only before it writes anything: RUN/checkpoints/last.pt
        # exists without --resume, or is missing, unreadable or of another config with it.
        return _bad_input(exc)
    except DataError as exc:
        if _raised_in(exc.__traceback__, build_index.__code__):
            return _bad_input(exc)  # the datasets, indexed before anything is written
        return _failed(args.out, exc)  # samples became unusable during the run
    except (OSError, RuntimeError) as exc:  # a full disk, a CUDA error, out of memory
        return _failed(args.out, exc)
    if result.checkpoint is not None:
        acc = result.val.get("acc")
        tail = f", vertex-correspondence accuracy {acc:.3f}" if acc is not None else ""
        print(f"c2f train: step {result.step}: {result.checkpoint}{tail}")
    return 0


if __name__ == "__main__":
    warnings.simplefilter("default")
    sys.exit(main())
