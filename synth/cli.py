"""`c2f synth`: render occluded multi-object scenes with exact 6D labels (Blender, CPU).

    c2f synth --config configs/synth/X.yaml --out DIR [--scenes N] [--seed S] [--workers W]
              [--split NAME] [--resolution WxH] [--samples SPP] [--categories a,b]
              [--occlusion-level L[,L...]] [--shard I/N] [--device cpu|gpu|auto]

--occlusion-level takes one level (0|1|2|3|mixed|none|ladder) or several, comma-separated,
with a --split template holding {level}: `--occlusion-level 0,1,2,3 --split test_L{level}`
renders splits test_L0 .. test_L3 of the same scenes (seed) with one pool of Blender workers,
the same files as one call per level in that order, at one start-up cost.
Re-running with the same arguments resumes: finished scenes are kept, unfinished ones redone.
Loads no torch; bpy only in the worker processes.

Exit codes: 0 done; 2 bad input, one line naming the argument, field or file, nothing written
(a --split that is not a plain name or is `models`, or several levels without {level} in
--split; an --out that is a file, a non-empty folder
without a `c2f synth` dataset, or a dataset made with another config or seed); 1 a failed run
(a worker died); 130, 143, 129 after SIGINT, SIGTERM, SIGHUP: the workers are killed, finished
scenes are kept and the same command resumes. Workers die with this process, SIGKILL included.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from posecore import interrupt
from posecore.shards import parse_shard
from synth.config import ConfigError, SynthConfig, load_config

if TYPE_CHECKING:
    from synth.pipeline import Summary

#: signals that stop a run cleanly; the exit code is 128 + the signal number
STOP_SIGNALS = interrupt.STOP_SIGNALS
Interrupted = interrupt.Interrupted


def _install_stop_handlers() -> dict:
    return interrupt.install()


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 640x480, got {text!r}") from None


#: the values of --occlusion-level (occlusion.level of the config)
LEVELS = ("0", "1", "2", "3", "mixed", "none", "ladder")
#: the placeholder of --split replaced by each --occlusion-level value
LEVEL_FIELD = "{level}"


def _levels(text: str) -> list[str]:
    """--occlusion-level: one level or several, comma-separated and distinct."""
    levels = [t.strip() for t in text.split(",")]
    bad = [t for t in levels if t not in LEVELS]
    if bad:
        raise argparse.ArgumentTypeError(
            f"expected one or more of {'|'.join(LEVELS)}, comma-separated, got {text!r}"
        )
    if len(set(levels)) != len(levels):
        raise argparse.ArgumentTypeError(f"expected distinct levels, got {text!r}")
    return levels


def split_names(template: str, levels: list[str]) -> list[str]:
    """The split of each level: `template` with {level} replaced by it (a template without
    {level} names one split, so it takes one level only: ValueError naming --split)."""
    if LEVEL_FIELD not in template and len(levels) > 1:
        raise ValueError(
            f"--split: expected a name holding {LEVEL_FIELD} (e.g. test_L{LEVEL_FIELD}) with "
            f"several --occlusion-level values, got {template!r}"
        )
    return [template.replace(LEVEL_FIELD, lv) for lv in levels]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="c2f synth", description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="YAML preset (configs/synth/*.yaml); defaults if omitted")
    ap.add_argument("--out", required=True, help="dataset folder (created or resumed)")
    ap.add_argument("--scenes", type=int, default=10, help="number of scenes (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    ap.add_argument(
        "--workers", type=int, help="Blender worker processes (default 2 on --device cpu, else 1)"
    )
    ap.add_argument(
        "--device", choices=["cpu", "gpu", "auto"], default="cpu",
        help="Cycles device: cpu (default), gpu (OptiX, else CUDA; an error without one) or "
        "auto (the GPU when Cycles sees one); labels are exact on either",
    )  # fmt: skip
    ap.add_argument(
        "--split", default="train",
        help="split folder name (default train); {level} in it is each --occlusion-level value",
    )  # fmt: skip
    ap.add_argument("--resolution", type=_resolution, help="WxH, overrides the config")
    ap.add_argument("--samples", type=int, help="Cycles samples per pixel, overrides")
    ap.add_argument("--categories", help="comma-separated target categories, overrides")
    ap.add_argument(
        "--occlusion-level", type=_levels, metavar="L[,L...]",
        help=f"overrides: {'|'.join(LEVELS)} (ladder: each scene once per level of "
        "occlusion.levels); several, comma-separated: a split each, --split holding {level}",
    )  # fmt: skip
    ap.add_argument(
        "--shard", type=parse_shard, default=(0, 1), help="I/N: render scenes i %% N == I"
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.scenes < 0:
        print("c2f synth: --scenes: expected >= 0", file=sys.stderr)
        return 2
    if args.workers is None:  # one Blender process per GPU, two sharing the CPU cores
        args.workers = 2 if args.device == "cpu" else 1
    if args.workers < 1:
        print("c2f synth: --workers: expected >= 1", file=sys.stderr)
        return 2
    levels = args.occlusion_level or [None]
    previous = _install_stop_handlers()
    try:
        jobs: list[SynthConfig] = []
        for level in levels:
            overrides = {
                "resolution": args.resolution,
                "samples": args.samples,
                "categories": args.categories.split(",") if args.categories else None,
                "occlusion.level": level,
            }
            cfg = load_config(args.config, overrides)
            jobs.append(cfg)
        names = split_names(args.split, [cfg.occlusion.level for cfg in jobs])
        from synth.pipeline import WorkerDied, run_splits

        try:
            summaries = run_splits(
                list(zip(names, jobs, strict=True)), args.out, args.scenes, args.seed,
                args.workers, args.shard, progress=not args.quiet, device=args.device,
            )  # fmt: skip
        except WorkerDied as exc:
            print(f"c2f synth: {exc}", file=sys.stderr)
            return 1
    except (ConfigError, ValueError) as exc:
        print(f"c2f synth: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Interrupted included
        print(
            f"c2f synth: stopped by {interrupt.signal_name(exc)}; finished scenes are kept: "
            "re-run the same command to resume",
            file=sys.stderr,
        )
        return interrupt.exit_code(exc)
    finally:
        interrupt.restore(previous)
    for (split, s), cfg in zip(summaries.items(), jobs, strict=True):
        _print_summary(s, cfg.occlusion.level == "ladder", split if len(jobs) > 1 else None)
    return 0


def _print_summary(s: Summary, ladder: bool, split: str | None) -> None:
    """The lines of one split's summary (a Summary); `split` named where the run had several."""
    where = f"{split}: " if split is not None else ""
    print(
        f"c2f synth: {where}{s.rendered} rendered, {s.skipped_existing} already there, {s.dropped} "
        f"dropped (levels not met) of {s.requested} {'ladders' if ladder else 'scenes'} in "
        f"{s.wall_seconds:.1f} s"
    )
    if s.rendered:
        print(f"  {s.images} images; kept at the first layout attempt: {s.first_attempt}")
    if s.dropped_at_level:
        print(f"  dropped ladders by the level they missed: {json.dumps(s.dropped_at_level)}")
    print(f"  targets per level: {json.dumps(s.targets_per_level)}")
    print(f"  targets per category: {json.dumps(s.targets_per_category)}")
    if s.rendered:
        stages = ", ".join(f"{k} {v:.2f}" for k, v in s.stage_seconds_per_scene.items())
        print(f"  seconds per scene (one worker): {stages}")
