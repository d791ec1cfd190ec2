"""`c2f pack`: a trained checkpoint as a model to run and ship, without what only training needs.

    c2f pack RUN/checkpoints/last.pt --out car.pt [--note TEXT]

A training checkpoint (train.checkpoint) holds the optimiser's state (two moments per weight)
and the whole network. A model for `c2f infer` needs neither the optimiser nor, when the
encoder was frozen (`optim.encoder_lr_ratio: 0` with `model.pretrained: imagenet`, as
cpu_diverse.yaml trains), the encoder: its weights are still the pretrained ones, which come
from their wheel. So the packed file holds the decoder, the projection, the neural meshes
(vertices, vertex features, clutter), the categories, the config and the validation figures,
and names the encoder by reference (model_info.encoder_weights, with the sha256 of the weights
it was trained with, checked when it is loaded). A 1500-step cpu_diverse.yaml car model goes
from 26.1 MB to about 6 MB. An encoder that learnt is kept whole (only the optimiser goes).

The packed file is a checkpoint of the same kind and schema (train.checkpoint.read_checkpoint
and load_model read it; it cannot be resumed), plus `packed`: {source (file name),
source_sha256, source_step, encoder ("by reference" or "included"), note}. The source's
calibration (`<stem>.calibration.json`, infer.calibration.default_path) is copied beside the
output under the output's stem, so `c2f infer` finds it.

Exit codes: 0 done; 2 bad input (a missing or foreign checkpoint, an --out that is an input).
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from infer.calibration import default_path

#: what only a training run reads (train.loop's --resume)
TRAINING_ONLY = ("optimizer", "scaler")


def frozen_pretrained(data: dict) -> str | None:
    """The pretrained weights ("imagenet", a path) the checkpoint's encoder still equals
    bit for bit, or None (it learnt, or was randomly initialised, or the weights are absent)."""
    import torch

    from train.backbones import FeatureNet
    from train.checkpoint import encoder_sha256

    cfg_model = data["config"].get("model", {})
    pretrained = cfg_model.get("pretrained")
    if not pretrained or pretrained == "none":
        return None
    info = data["model_info"]
    try:
        ref = FeatureNet(info["backbone"], int(info["feature_dim"]),
                         int(info["decoder_channels"]), pretrained)  # fmt: skip
    except (FileNotFoundError, RuntimeError, ValueError):
        return None
    with torch.no_grad():
        same = encoder_sha256(ref.state_dict()) == encoder_sha256(data["model"])
    return str(pretrained) if same else None


def pack(data: dict, source: Path, note: str = "") -> dict:
    """The packed content of checkpoint dict `data` read from `source` (module docstring):
    for train.checkpoint.save_checkpoint."""
    from infer import runs
    from train.checkpoint import ENCODER_BY_REFERENCE, encoder_sha256

    content = {k: v for k, v in data.items()
               if k not in TRAINING_ONLY + ("schema_version", "kind", "torch_version")}  # fmt: skip
    content["model_info"] = dict(data["model_info"])
    by_ref = frozen_pretrained(data)
    if by_ref is not None:
        content["model_info"][ENCODER_BY_REFERENCE] = by_ref
        content["model_info"]["encoder_sha256"] = encoder_sha256(data["model"])
        content["model"] = {k: v for k, v in data["model"].items() if not k.startswith("encoder.")}
    content["packed"] = {
        "source": source.name,
        "source_sha256": runs.file_sha256(source),
        "source_step": int(data["step"]),
        "encoder": f"by reference ({by_ref})" if by_ref else "included",
        "note": note,
    }
    return content


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="c2f pack", description="Write a trained checkpoint as a model to run and ship."
    )
    ap.add_argument("checkpoint", help="a checkpoint file or a run folder")
    ap.add_argument("--out", required=True, help="the packed model file (.pt)")
    ap.add_argument("--note", default="", help="a line stored with the model (its provenance)")
    args = ap.parse_args(argv)

    from infer.paths import check_output_file, check_overlaps
    from train.checkpoint import CheckpointError, checkpoint_path, read_checkpoint, save_checkpoint

    source = checkpoint_path(args.checkpoint)
    out = Path(args.out)
    calib_in, calib_out = default_path(source), default_path(out)
    try:
        check_output_file(out, "--out", (".pt",))
        outputs = [("--out", out), ("--out (calibration)", calib_out)]
        check_overlaps(outputs, [("CHECKPOINT", source), ("CHECKPOINT (calibration)", calib_in)])
        data = read_checkpoint(source)
    except (ValueError, CheckpointError) as exc:
        print(f"c2f pack: {exc}", file=sys.stderr)
        return 2
    content = pack(data, source, args.note)
    save_checkpoint(out, content)
    if calib_in.is_file():
        tmp = calib_out.with_name(f".{calib_out.name}.tmp")
        shutil.copyfile(calib_in, tmp)
        tmp.replace(calib_out)
    mb_in, mb_out = source.stat().st_size / 1e6, out.stat().st_size / 1e6
    print(f"c2f pack: {out} ({mb_out:.1f} MB, from {mb_in:.1f} MB; encoder "
          f"{content['packed']['encoder']}; calibration "
          f"{calib_out.name if calib_in.is_file() else 'none'})")  # fmt: skip
    return 0
