"""The training loop (docs/method.md section 3), one function read top to bottom.

    setup (process group, seed, data index, neural meshes, network, optimiser)
    resume (model, memory, optimiser, scaler, step) when asked
    for each optimiser step:
        learning rate from the schedule at this step
        for each of `accumulate` batches:
            features -> loss against the memory as it is -> backward (DDP syncs the last)
            memory update with this batch's features (all ranks' contributions)
        unscale, clip, optimiser step
        log (progress bar, CSV, TensorBoard); validate; checkpoint

Exact resume: the data order, each sample's augmentation and the learning rate depend only on
(seed, step), and the checkpoint holds the weights, the memory, the optimiser and the AMP
scaler; a resumed run reproduces an uninterrupted one.
"""

from __future__ import annotations

import csv
import math
import sys
import time
import warnings
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from train import distributed
from train.backbones import FEATURE_STRIDE, build_feature_net, sample_at_pixels
from train.backbones.fold import fold_batchnorms
from train.checkpoint import read_checkpoint, remove_stale_temporaries, save_checkpoint
from train.config import ConfigError, TrainConfig, to_dict
from train.data import ObjectSampleDataset, make_loader, network_images
from train.feature_cache import FeatureCache
from train.index import (
    VAL_SEED,
    SampleKey,
    StepSampler,
    TrainIndex,
    build_index,
    validation_keys,
)
from train.loss import batch_contrastive_loss, subsample_visible
from train.memory import MeshStats, NeuralMeshBank, neighbour_mask
from train.validation import correspondence_accuracy

__all__ = ["RESUME_OVERRIDABLE", "TrainResult", "lr_at", "train"]

#: Config fields a resumed run may change (everything else must match the checkpoint).
RESUME_OVERRIDABLE = (
    "optim.max_steps",
    "device",
    "data.workers",
    "log_every",
    "val_every",
    "checkpoint_every",
    "threads",
)

CSV_FIELDS = (
    "step",
    "lr",
    "loss",
    "loss_vertex",
    "loss_background",
    "images_per_s",
    "val_acc",
    "val_acc_near",
    "elapsed_s",
    # Milliseconds per optimiser step, by part, over the log window (host wall time: on CUDA
    # asynchronous kernels shift time between parts). data = waiting for the loader.
    "ms_data",
    "ms_forward",
    "ms_loss",
    "ms_backward",
    "ms_memory",
    "ms_optimizer",
)
#: The parts of a step timed in metrics.csv (ms_<part>).
STEP_PARTS = ("data", "forward", "loss", "backward", "memory", "optimizer")


@dataclass
class TrainResult:
    """The end of a run: steps done, the network (unwrapped), the memory, last validation."""

    step: int
    model: torch.nn.Module
    bank: NeuralMeshBank
    val: dict[str, float]
    checkpoint: Path | None


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Learning rate of optimiser step `step` (0-based): linear warm-up, then cosine to
    lr * min_lr_ratio at max_steps (or constant). Defined by the step alone, so it does not
    collapse after an epoch (a reference bug) and resumes exactly."""
    o = cfg.optim
    if step < o.warmup_steps:
        return o.lr * (step + 1) / o.warmup_steps
    if o.schedule == "constant":
        return o.lr
    progress = min(1.0, (step - o.warmup_steps) / max(1, o.max_steps - o.warmup_steps))
    return o.lr * (o.min_lr_ratio + (1 - o.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress)))


def parameter_groups(net: torch.nn.Module, encoder_lr_ratio: float) -> list[dict]:
    """The optimiser's parameter groups, each with its `lr_ratio` (its share of `lr_at`).

    One group when the ratio is 1 (the checkpoints of earlier versions have one). Otherwise
    the encoder (`net.encoder`, ImageNet-initialised) and the rest (decoder and projection,
    trained from scratch): a slower encoder changes the pretrained features less, which are
    learnt from photos rather than from our renders. Frozen parameters are left out (at ratio
    0 the loop freezes the whole encoder, so it has no group)."""
    trainable = [p for p in net.parameters() if p.requires_grad]
    if encoder_lr_ratio == 1.0:
        return [{"params": trainable, "lr_ratio": 1.0}]
    in_encoder = {id(p) for p in net.encoder.parameters()}
    encoder = [p for p in trainable if id(p) in in_encoder]
    rest = [p for p in trainable if id(p) not in in_encoder]
    groups = [{"params": rest, "lr_ratio": 1.0}]
    if encoder:
        groups.insert(0, {"params": encoder, "lr_ratio": float(encoder_lr_ratio)})
    return groups


def _flat(d: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_resume_config(saved: dict, cfg: TrainConfig, where: str) -> None:
    """ConfigError listing fields that differ from the checkpoint's config (other than
    RESUME_OVERRIDABLE): a resumed run must be the same run."""
    a, b = _flat(saved), _flat(to_dict(cfg))
    # a key newer than the checkpoint counts as its default there (the run used the default)
    defaults = _flat(to_dict(TrainConfig()))
    a = {**{k: v for k, v in defaults.items() if k not in a and k in b}, **a}
    diff = sorted(
        k for k in set(a) | set(b) if k not in RESUME_OVERRIDABLE and a.get(k) != b.get(k)
    )
    if diff:
        details = "; ".join(f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in diff[:6])
        raise ConfigError(
            f"--resume: the config differs from the checkpoint's ({where}) in {details}; only "
            f"{', '.join(RESUME_OVERRIDABLE)} may change"
        )


def _memory_stats(
    bank: NeuralMeshBank,
    vertex_feats: torch.Tensor,
    visible: torch.Tensor,
    category: torch.Tensor,
    bg_feats: torch.Tensor,
    bg_valid: torch.Tensor,
) -> list[MeshStats]:
    """Per category (bank order) this batch's MeshStats; fixed shapes on every rank."""
    out = []
    C = vertex_feats.shape[-1]
    for c, name in enumerate(bank.categories):
        mesh = bank[name]
        V = mesh.num_vertices
        rows = category == c
        vis = visible[:, :V] & rows[:, None]
        labels = torch.nonzero(vis, as_tuple=True)[1]
        feats = vertex_feats[:, :V][vis]
        valid = (bg_valid & rows[:, None]).reshape(-1)
        out.append(mesh.stats(feats, labels, bg_feats.reshape(-1, C), valid))
    return out


def _loss_seed(seed: int, step: int, micro: int, rank: int) -> int:
    """The seed of loss.max_vertices' draw at (step, micro-batch, rank): a function of these
    alone, so that a resumed run draws what an uninterrupted one does."""
    return int(np.random.SeedSequence([seed, step, micro, rank, 0x1055]).generate_state(1)[0])


def _lap(parts: dict[str, float], part: str, since: float) -> float:
    """Add the seconds since `since` to parts[part]; returns now (the next part's start)."""
    now = time.perf_counter()
    parts[part] += now - since
    return now


def _freeze_encoder_bn(model: torch.nn.Module) -> None:
    for m in model.encoder_batchnorms():
        m.eval()


def train(
    cfg: TrainConfig,
    out: str | Path,
    *,
    resume: bool = False,
    stop_at_step: int | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train features and neural meshes; write RUN = `out`: config.yaml, metrics.csv,
    tensorboard/, checkpoints/last.pt. Works alone or under torchrun (DDP). Stale temporaries
    of an interrupted checkpoint write (train.checkpoint.remove_stale_temporaries) are deleted
    when the run starts writing, fresh or resumed.

    Args:
        cfg: the resolved configuration (validated here).
        out: the run folder.
        resume: continue from out/checkpoints/last.pt (same step, schedule and data order).
        stop_at_step: stop (with a checkpoint) after this step although the schedule runs to
            optim.max_steps; resume later continues the same run.
        progress: show a progress bar (rank 0).
    """
    cfg.validate()
    out = Path(out)
    ckpt_path = out / "checkpoints" / "last.pt"
    dist = distributed.setup(cfg.device)
    device = dist.device
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    # Seed once at the entry point: network init; everything else has its own generator.
    torch.manual_seed(cfg.seed)
    saved = None
    if resume:
        saved = read_checkpoint(ckpt_path)
        if "optimizer" not in saved:  # a packed model (c2f pack) keeps no optimiser state
            raise ConfigError(f"{ckpt_path}: a packed model (c2f pack), not a run to --resume")
        check_resume_config(saved["config"], cfg, str(ckpt_path))
        old_steps = saved["config"]["optim"]["max_steps"]
        if old_steps != cfg.optim.max_steps:
            warnings.warn(
                f"--resume with optim.max_steps {old_steps} -> {cfg.optim.max_steps}: the "
                "learning-rate schedule is stretched from here on",
                stacklevel=2,
            )
    elif ckpt_path.exists():
        raise ConfigError(f"{ckpt_path} exists: pass --resume to continue it, or another --out")

    # ---- data and neural meshes
    index: TrainIndex = build_index(cfg.data)
    if saved is not None:
        bank = NeuralMeshBank.from_state_dict(saved["memory"])
        if sorted(bank.categories) != index.categories:
            raise ConfigError(
                f"--resume: the data now has categories {index.categories}, the checkpoint "
                f"{bank.categories}"
            )
    else:
        bank = NeuralMeshBank.create(
            index.cuboids,
            cfg.memory.n_vertices,
            cfg.model.feature_dim,
            cfg.memory.clutter_size,
            cfg.seed,
        )
    bank = bank.to(device)
    neighbours = [
        neighbour_mask(bank[c].vertices, cfg.loss.neighbour_radius * bank[c].spacing).to(device)
        for c in bank.categories
    ]
    geometry = {
        c: (bank[c].vertices.cpu().numpy(), bank[c].faces.cpu().numpy()) for c in bank.categories
    }
    train_set = ObjectSampleDataset(
        index, "train", cfg.data, cfg.augment, geometry, bank.categories, train_mode=True
    )
    val_keys = validation_keys(index, cfg.data.val_max_images)
    val_part = "val"
    if not val_keys:  # no held-out data: un-augmented training images, to see progress
        pool = [(si, i) for si, s in enumerate(index.sources) for i in range(len(s.train))]
        val_keys = [SampleKey(si, i, VAL_SEED) for si, i in pool[: cfg.data.val_max_images]]
        val_part = "train"
    val_set = ObjectSampleDataset(
        index, val_part, cfg.data, cfg.augment, geometry, bank.categories, train_mode=False
    )

    # ---- network and optimiser
    o = cfg.optim
    pretrained = None if cfg.model.pretrained in ("", "none") or saved else cfg.model.pretrained
    # channels_last (NHWC): EfficientNet-Lite0's forward pass takes 0.78x the CPU time on 2
    # cores (batch 8, 192 x 256, the same values); the decoder's backward gains nothing.
    net = build_feature_net(
        cfg.model.backbone, cfg.model.feature_dim, cfg.model.decoder_channels, pretrained
    ).to(device, memory_format=torch.channels_last)
    if cfg.model.freeze_encoder_bn:
        for m in net.encoder_batchnorms():
            for p in m.parameters():
                p.requires_grad_(False)
    encoder_frozen = o.encoder_lr_ratio == 0.0
    if encoder_frozen:  # ImageNet features as they are; no backward pass through the encoder
        net.encoder.requires_grad_(False)
    opt_cls = torch.optim.AdamW if o.optimizer == "adamw" else torch.optim.Adam
    groups = parameter_groups(net, o.encoder_lr_ratio)
    params = [p for g in groups for p in g["params"]]  # what the gradient clipping sees
    # foreach: one fused update over all tensors (the per-tensor loop is slow on CPU).
    optimizer = opt_cls(
        groups,
        lr=o.lr,
        betas=tuple(o.betas),
        weight_decay=o.weight_decay,
        foreach=True,
    )
    # Mixed precision: float16 autocast with gradient scaling on CUDA, or bfloat16 autocast
    # (float32's range: no scaling) on CUDA or the CPU.
    amp_dtype = torch.bfloat16 if o.amp_dtype == "bfloat16" else torch.float16
    use_amp = o.amp and (device.type == "cuda" or amp_dtype == torch.bfloat16)
    scaler = torch.amp.GradScaler(device.type, enabled=use_amp and amp_dtype == torch.float16)
    start_step = 0
    if saved is not None:
        net.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        if scaler.is_enabled() and saved.get("scaler"):
            scaler.load_state_dict(saved["scaler"])
        start_step = int(saved["step"])
    # A frozen encoder's inference copy, its BatchNorms folded into the convolutions: the
    # same features to float rounding in less than half the time (train.backbones.fold,
    # docs/performance.md "Folded BatchNorm"). Made after the weights are loaded; a frozen
    # encoder never changes after that.
    folded_encoder = fold_batchnorms(net.encoder) if encoder_frozen else None
    model = net
    if dist.distributed:
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[device.index] if device.type == "cuda" else None
        )
        # Same memory on every rank from the start (it is a separate module, not in DDP).
        for buf in bank.buffers():
            torch.distributed.broadcast(buf, src=0)

    end_step = min(o.max_steps, stop_at_step) if stop_at_step is not None else o.max_steps
    draws = cfg.data.feature_cache_draws
    sampler = StepSampler(
        index, o.batch_size, o.accumulate, start_step, end_step, cfg.seed, dist.rank, draws
    )
    cache = loader = None
    if draws:  # the frozen encoder's features kept per (object, draw): no loader
        cache = FeatureCache(
            train_set,
            net,
            device,
            lambda: torch.autocast(device.type, amp_dtype, enabled=use_amp),
            encoder=folded_encoder,
        )
    else:
        # page-locked batches on CUDA, so that the copies to the GPU overlap the compute
        pin = device.type == "cuda"
        loader = make_loader(train_set, sampler, cfg.data.workers, pin_memory=pin)

    # ---- outputs (rank 0)
    writer = csv_file = csv_writer = pbar = None
    if dist.is_main:
        out.mkdir(parents=True, exist_ok=True)
        # A kill during an earlier run's checkpoint write left its temporary (as big as a
        # checkpoint); only rank 0 writes checkpoints, and it has not written one yet.
        stale = remove_stale_temporaries(ckpt_path)
        if stale:
            names = ", ".join(p.name for p in stale)
            print(
                f"c2f train: removed {len(stale)} stale checkpoint temporary file(s) of an "
                f"interrupted write in {ckpt_path.parent}: {names}",
                file=sys.stderr,
            )
        (out / "config.yaml").write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False))
        rows = []
        if resume and (out / "metrics.csv").exists():
            with open(out / "metrics.csv", newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= start_step]
        csv_file = open(out / "metrics.csv", "w", newline="")  # noqa: SIM115 (closed below)
        csv_writer = csv.DictWriter(csv_file, fieldnames=CSV_FIELDS)
        csv_writer.writeheader()
        csv_writer.writerows(rows)
        try:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(out / "tensorboard"), purge_step=start_step or None)
        except ImportError:
            warnings.warn("tensorboard is not installed: no TensorBoard logs", stacklevel=2)
        from tqdm import tqdm

        pbar = tqdm(
            total=o.max_steps,
            initial=start_step,
            unit="step",
            desc="train",
            disable=not progress,
            dynamic_ncols=True,
            mininterval=1.0,
        )

    val_batches: list[dict] | None = None
    last_val: dict[str, float] = dict(saved.get("val", {})) if saved else {}

    def validate() -> dict[str, float]:
        nonlocal val_batches
        if val_batches is None:  # fixed samples: load once
            groups = [val_keys[i : i + o.batch_size] for i in range(0, len(val_keys), o.batch_size)]
            # With the feature cache this process has loaded samples itself (OpenCV's and
            # torch's threads started): a loader worker forked now can deadlock on a lock one
            # of them held, so validation loads here too.
            workers = cfg.data.workers if cache is None else 0
            val_batches = [b for b in make_loader(val_set, groups, workers) if b]
        return correspondence_accuracy(
            net, bank, val_batches, neighbours, amp=use_amp, amp_dtype=amp_dtype
        )

    def checkpoint(step: int) -> Path:
        return save_checkpoint(
            ckpt_path,
            {
                "step": step,
                "model": net.state_dict(),
                "model_info": {
                    "backbone": net.backbone,
                    "feature_dim": net.feature_dim,
                    "decoder_channels": cfg.model.decoder_channels,
                    "stride": FEATURE_STRIDE,
                    "input_mean": list(net.input_mean),
                    "input_std": list(net.input_std),
                },
                "memory": bank.state_dict(),
                "categories": {
                    c: {
                        "cuboid_lower": list(map(float, index.cuboids[c][0])),
                        "cuboid_upper": list(map(float, index.cuboids[c][1])),
                        "length_unit": index.length_unit,
                    }
                    for c in bank.categories
                },
                "optimizer": optimizer.state_dict(),
                "scaler": scaler.state_dict(),
                "config": to_dict(cfg),
                "val": dict(last_val),
            },
        )

    # ---- the loop
    step = start_step
    saved_path: Path | None = None
    window_loss = window_v = window_b = 0.0
    window_n = window_steps = 0
    window_parts = dict.fromkeys(STEP_PARTS, 0.0)  # seconds per part in this log window
    window_t = time.perf_counter()
    t0 = time.perf_counter()
    batches = iter(loader) if loader is not None else None
    try:
        for step in range(start_step, end_step):
            lr = lr_at(step, cfg)
            for group in optimizer.param_groups:
                group["lr"] = lr * group.get("lr_ratio", 1.0)
            model.train()
            if cfg.model.freeze_encoder_bn or encoder_frozen:
                _freeze_encoder_bn(net)
            for micro in range(o.accumulate):
                tick = time.perf_counter()
                if cache is not None:  # "data" then includes the cache's loads and encodings
                    batch, encoded = cache.batch(sampler.batch(step, micro))
                else:
                    batch = next(batches)
                tick = _lap(window_parts, "data", tick)
                last_micro = micro == o.accumulate - 1
                sync = model.no_sync() if dist.distributed and not last_micro else nullcontext()
                with sync:
                    with torch.autocast(device.type, dtype=amp_dtype, enabled=use_amp):
                        if cache is not None:
                            feats = model(encoded=encoded)  # (B, D, H/8, W/8)
                        else:
                            images = net.normalize(network_images(batch["image"], device))
                            if folded_encoder is not None:
                                with torch.no_grad():
                                    encoded = folded_encoder(images)
                                feats = model(encoded=list(encoded))
                            else:
                                feats = model(images)
                    feats = feats.float()
                    tick = _lap(window_parts, "forward", tick)
                    uv = batch["uv"].to(device, non_blocking=True)
                    bg_uv = batch["bg_uv"].to(device, non_blocking=True)
                    # the images' size (augment.crop_size's window when cropping)
                    H, W = (n * FEATURE_STRIDE for n in feats.shape[-2:])
                    vertex_f = sample_at_pixels(feats, uv, (H, W))
                    bg_f = sample_at_pixels(feats, bg_uv, (H, W))
                    visible = batch["visible"].to(device, non_blocking=True)
                    category = batch["category"].to(device, non_blocking=True)
                    bg_valid = batch["bg_valid"].to(device, non_blocking=True)
                    memories = [
                        (bank[c].vertex_features, bank[c].clutter, neighbours[i])
                        for i, c in enumerate(bank.categories)
                    ]
                    loss_visible = visible
                    if cfg.loss.max_vertices:
                        g = torch.Generator().manual_seed(
                            _loss_seed(cfg.seed, step, micro, dist.rank)
                        )
                        loss_visible = subsample_visible(visible, cfg.loss.max_vertices, g)
                    parts = batch_contrastive_loss(
                        vertex_f,
                        loss_visible,
                        category,
                        bg_f,
                        bg_valid,
                        memories,
                        cfg.loss.temperature,
                        cfg.loss.clutter_weight,
                        cfg.loss.background_weight,
                        cross_category=True,  # docs/method.md section 3, "Several categories"
                    )
                    tick = _lap(window_parts, "loss", tick)
                    scaler.scale(parts.total / o.accumulate).backward()
                    tick = _lap(window_parts, "backward", tick)
                # The loss has seen the memory as it was; now this batch updates it.
                stats = _memory_stats(bank, vertex_f, visible, category, bg_f, bg_valid)
                for name, st in zip(bank.categories, stats, strict=True):
                    bank[name].update(st.all_reduce(), cfg.memory.momentum)
                _lap(window_parts, "memory", tick)
                window_loss += float(parts.total.detach())
                window_v += parts.vertex
                window_b += parts.background
                window_n += 1
            tick = time.perf_counter()
            scaler.unscale_(optimizer)
            if o.clip_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(params, o.clip_grad_norm)
            scaler.step(optimizer)
            scaler.update()
            optimizer.zero_grad(set_to_none=True)
            _lap(window_parts, "optimizer", tick)
            window_steps += 1
            done = step + 1

            # ---- logging, validation, checkpoints
            is_last = done == end_step
            if dist.is_main and (done % cfg.log_every == 0 or is_last):
                dt = time.perf_counter() - window_t
                ips = window_n * o.batch_size * dist.world / max(dt, 1e-9)
                row = {
                    "step": done,
                    "lr": lr,
                    "loss": window_loss / window_n,
                    "loss_vertex": window_v / window_n,
                    "loss_background": window_b / window_n,
                    "images_per_s": ips,
                    "elapsed_s": time.perf_counter() - t0,
                    **{f"ms_{k}": 1000 * v / window_steps for k, v in window_parts.items()},
                }
                if writer is not None:
                    for k in ("lr", "loss", "loss_vertex", "loss_background", "images_per_s"):
                        writer.add_scalar(f"train/{k}", row[k], done)
                csv_writer.writerow(row)
                csv_file.flush()
                pbar.set_postfix(loss=f"{row['loss']:.3f}", img_s=f"{ips:.1f}", refresh=False)
                window_loss = window_v = window_b = 0.0
                window_n = window_steps = 0
                window_parts = dict.fromkeys(STEP_PARTS, 0.0)
                window_t = time.perf_counter()
            if dist.is_main and pbar is not None:
                pbar.update(1)
            if (cfg.val_every and done % cfg.val_every == 0) or is_last:
                if dist.is_main:
                    last_val = validate()
                    csv_writer.writerow(
                        {
                            "step": done,
                            "val_acc": last_val["acc"],
                            "val_acc_near": last_val["acc_near"],
                            "elapsed_s": time.perf_counter() - t0,
                        }
                    )
                    csv_file.flush()
                    if writer is not None:
                        writer.add_scalar("val/acc", last_val["acc"], done)
                        writer.add_scalar("val/acc_near", last_val["acc_near"], done)
                    pbar.write(
                        f"step {done}: vertex-correspondence accuracy {last_val['acc']:.3f} "
                        f"(within neighbours {last_val['acc_near']:.3f}, "
                        f"{int(last_val['n_vertices'])} vertices)"
                    )
                distributed.barrier(dist)
            if (cfg.checkpoint_every and done % cfg.checkpoint_every == 0) or is_last:
                if dist.distributed:
                    _check_memory_consistent(bank)
                if dist.is_main:
                    saved_path = checkpoint(done)
                distributed.barrier(dist)
        step = end_step if end_step > start_step else start_step
    finally:
        if pbar is not None:
            pbar.close()
        if cache is not None and dist.is_main:
            st = cache.stats
            print(f"c2f train: feature cache: {st.entries} samples kept ({st.nbytes / 1e6:.0f} "
                  f"MB), {st.encoded} of {st.drawn} drawn loaded and encoded",
                  file=sys.stderr)  # fmt: skip
        if csv_file is not None:
            csv_file.close()
        if writer is not None:
            writer.close()
        del batches
    result = TrainResult(step, net, bank, last_val, saved_path)
    distributed.teardown(dist)
    return result


def _check_memory_consistent(bank: NeuralMeshBank) -> None:
    """All ranks must hold the same memory; a mismatch would silently corrupt training."""
    d = bank.digest().to(next(bank.buffers()).device)
    gathered = [torch.empty_like(d) for _ in range(torch.distributed.get_world_size())]
    torch.distributed.all_gather(gathered, d)
    if any(not torch.equal(g, gathered[0]) for g in gathered):
        raise RuntimeError(f"the memory bank differs across ranks: digests {gathered}")
