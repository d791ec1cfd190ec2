"""`c2f import pascal3d|objectnet3d|occluded-pascal3d|bop --root R --out DIR ...`.

Prints per-item warnings (naming the file) as they happen and a summary at the end. Exit codes
(docs/design.md, "Command line"): 0 when the import ran (bad items are skipped and counted);
2 for bad input, with one line on stderr naming the file or argument (a bad option, a --root
that is not the named release, a malformed --category-map, an --out holding something else),
found before anything is written; 1 for a failed run (nothing was imported, or writing failed).
The import is written beside --out and renamed onto it only when the run succeeds, so after
exit 2 or 1 --out is as it was (absent, or the earlier dataset, even with --overwrite).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from datasets.importers.common import DatasetImportError, ImportSummary, logger
from posecore.outputs import check_output_dir, check_overlaps


def _names(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list of names")
    return names


def _levels(text: str) -> list[int]:
    try:
        levels = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected levels like 1,2,3, got {text!r}") from None
    if not levels or any(not 0 <= lv <= 3 for lv in levels):
        raise argparse.ArgumentTypeError(f"expected levels in 0-3, got {text!r}")
    return levels


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="c2f import",
        description="Convert a dataset on disk into the c2f-pose dataset format "
        "(nothing is downloaded). Re-running with the same options resumes.",
    )
    sub = parser.add_subparsers(dest="source", required=True, metavar="SOURCE")

    def common(p: argparse.ArgumentParser, split_default: str | None, split_help: str) -> None:
        p.add_argument("--root", type=Path, required=True, help="the source dataset folder")
        p.add_argument("--out", type=Path, required=True, help="the dataset folder to write")
        if split_default is None:
            p.add_argument("--split", required=True, help=split_help)
        else:
            p.add_argument("--split", default=split_default, help=split_help)
        p.add_argument(
            "--overwrite",
            action="store_true",
            help="replace an earlier import in --out, once this one succeeds "
            "(default: resume one with the same options)",
        )

    p = sub.add_parser("pascal3d", help="PASCAL3D+ release 1.1", description="Import PASCAL3D+.")
    common(
        p,
        "train",
        "train | val (Image_sets/<cls>_imagenet_<split>.txt, or the VOC lists "
        "PASCAL/VOCdevkit/VOC2012/ImageSets/Main/<cls>_<split>.txt for --subset pascal), or "
        "all (every annotation file); also the output split name (default train)",
    )
    p.add_argument("--subset", choices=("imagenet", "pascal"), default="imagenet")
    p.add_argument("--categories", type=_names, help="e.g. car,bus (default: all)")

    p = sub.add_parser("objectnet3d", help="ObjectNet3D", description="Import ObjectNet3D.")
    common(p, "train", "Image_sets/<split>.txt (train | val | test) or all (default train)")
    p.add_argument("--categories", type=_names, help="e.g. car,chair (default: all 100)")

    p = sub.add_parser(
        "occluded-pascal3d",
        help="OccludedPASCAL3D+ (labels from PASCAL3D+)",
        description="Import OccludedPASCAL3D+; the labels come from --pascal3d-root.",
    )
    common(p, "val", "the output split name (default val: the images are ImageNet val)")
    p.add_argument("--pascal3d-root", type=Path, required=True, help="the PASCAL3D+ release folder")
    p.add_argument("--categories", type=_names, help="e.g. car,bus (default: all present)")
    p.add_argument("--levels", type=_levels, help="foreground levels, e.g. 1,2,3 (default all)")
    p.add_argument("--bg-levels", type=_levels, help="background levels (default all)")

    p = sub.add_parser("bop", help="any BOP dataset", description="Import a BOP dataset split.")
    common(p, None, "the BOP split folder, e.g. test or train_pbr (also the output split)")
    p.add_argument(
        "--category-map",
        required=True,
        help="obj_id=category,... or a JSON / YAML file {obj_id: category}; other objects "
        "are kept as occluders",
    )
    p.add_argument("--with-depth", action="store_true", help="convert depth/ PNGs to EXR metres")
    p.add_argument("--models-dir", default="models", help="models folder (default models)")
    return parser


class _TqdmHandler(logging.Handler):
    """Log records through tqdm.write so that they do not break a progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        from tqdm import tqdm

        tqdm.write(f"warning: {self.format(record)}", file=sys.stderr)


def run(args: argparse.Namespace) -> ImportSummary:
    """Run the import that `args` (from build_parser) describe."""
    if args.source == "pascal3d":
        from datasets.importers.pascal3d import import_pascal3d

        return import_pascal3d(
            args.root,
            args.out,
            split=args.split,
            subset=args.subset,
            categories=args.categories,
            overwrite=args.overwrite,
        )
    if args.source == "objectnet3d":
        from datasets.importers.objectnet3d import import_objectnet3d

        return import_objectnet3d(
            args.root,
            args.out,
            split=args.split,
            categories=args.categories,
            overwrite=args.overwrite,
        )
    if args.source == "occluded-pascal3d":
        from datasets.importers.occluded_pascal3d import import_occluded_pascal3d

        return import_occluded_pascal3d(
            args.root,
            args.pascal3d_root,
            args.out,
            split=args.split,
            categories=args.categories,
            levels=args.levels,
            bg_levels=args.bg_levels,
            overwrite=args.overwrite,
        )
    from datasets.importers.bop import import_bop, parse_category_map

    return import_bop(
        args.root,
        args.out,
        split=args.split,
        category_map=parse_category_map(args.category_map),
        with_depth=args.with_depth,
        models_dir=args.models_dir,
        overwrite=args.overwrite,
    )


def _check_paths(args: argparse.Namespace) -> None:
    """--out can be written (it and the folder it is staged in, beside it) and is none of the
    source folders, nor inside or around one (posecore.outputs); DatasetImportError if not."""
    out = Path(args.out)
    sources = [(f"--{k.replace('_', '-')}", getattr(args, k, None))
               for k in ("root", "pascal3d_root", "models_dir")]  # fmt: skip
    try:
        check_overlaps([("--out", out)], datasets=sources)
        if out.is_dir():  # the staging folder and the final rename are beside it
            check_output_dir(out, "--out")
            check_output_dir(out.absolute().parent, "--out")
        elif not out.exists():
            check_output_dir(out, "--out")
    except ValueError as exc:
        raise DatasetImportError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    """Entry point of `c2f import`; returns the exit code (0 done, 2 bad input, 1 failed)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), printed by argparse
        return int(exc.code or 0)
    handler = _TqdmHandler()
    logger.addHandler(handler)
    propagate = logger.propagate
    logger.propagate = False  # our handler prints them; no second copy via the root logger
    try:
        _check_paths(args)
        summary = run(args)
    except DatasetImportError as exc:
        print(f"c2f import {args.source}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # e.g. --out not writable, a full disk
        print(f"c2f import {args.source}: failed: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate
    print(summary.format())
    if summary.images == 0:
        print(
            f"c2f import {args.source}: failed: nothing was imported (--out left as it was)",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
