"""`c2f SUBCOMMAND ...`: dispatch to the package that implements each subcommand.

Each subcommand names "package.module:function"; the module is imported only when that
subcommand runs, so `c2f synth` loads no torch and `c2f infer` loads no bpy. The function takes
the remaining arguments (list[str]) and returns an exit code: 0 done, 2 bad input, 1 a failed
run (docs/design.md, "Command line").
"""

from __future__ import annotations

import importlib
import os
import sys

from posecore import interrupt

#: subcommand -> (target "module:function", one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("synth.cli:main", "render occluded multi-object scenes with Blender (bpy)"),
    "check": ("datasets.check:main", "validate a dataset; exit 1 with a report on any defect"),
    "augment": ("datasets.augment:main", "scale augmentation with texture padding"),
    "occlude": ("datasets.occlude_2d:main", "2D occlusion stress set (Occluded PASCAL3D+ way)"),
    "import": ("datasets.importers.cli:main", "import PASCAL3D+, ObjectNet3D, Occluded P3D+, BOP"),
    "export": ("datasets.export_coco:main", "write a dataset's annotations as COCO (RLE masks)"),
    "train": ("train.cli:main", "train features and neural mesh models"),
    "infer": ("infer.cli:main", "coarse-to-fine 6D pose estimation on images"),
    "merge": ("infer.merge:main", "combine the shards of c2f infer --shard into one file"),
    "pack": ("infer.pack:main", "a trained checkpoint as a model to run and ship (no optimiser)"),
    "calibrate": ("infer.calibrate:main", "fit estimate probabilities on held-out labelled images"),
    "eval": ("infer.evaluate:main", "score predictions against a dataset"),
    "compare": ("infer.compare:main", "two predictions of the same images, paired, with intervals"),
    "viz": ("infer.landscape:viz_main", "plots: `c2f viz landscape` (the loss around a pose)"),
    "demo": ("c2f.demo:main", "the pipeline on built-in data, on this CPU"),
}

#: exit code of bad input (docs/design.md): an unknown subcommand, no subcommand
BAD_INPUT_EXIT = 2


def _usage() -> str:
    lines = ["usage: c2f SUBCOMMAND [ARGS...]", "", "subcommands:"]
    for name, (_, help_) in COMMANDS.items():
        lines.append(f"  {name:<9} {help_}")
    lines.append("")
    lines.append("Run `c2f SUBCOMMAND --help` for the options of one subcommand.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `c2f` script; returns the process exit code.

    Every subcommand runs under posecore.interrupt.stop_signals: SIGINT, SIGTERM or SIGHUP
    ends it with one line and exit 128 + the signal number (130, 143, 129). A closed stdout
    (`c2f ... | head -1`) ends it quietly, exit 141 (128 + SIGPIPE), as a shell tool would.
    """
    name = (list(sys.argv[1:] if argv is None else argv) or ["c2f"])[0]
    try:
        with interrupt.stop_signals():
            code = _dispatch(argv)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
        return code
    except KeyboardInterrupt as exc:  # interrupt.Interrupted included
        why = f"stopped by {interrupt.signal_name(exc)}"
        print(f"c2f {name}: {why}; outputs are whole or absent (re-run the same command to "
              "resume where it can)", file=sys.stderr)  # fmt: skip
        return interrupt.exit_code(exc)
    except BrokenPipeError:
        _silence_stdout()
        return 128 + 13  # SIGPIPE


def _silence_stdout() -> None:
    """Point fd 1 at /dev/null so the interpreter's last flush of stdout cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _dispatch(argv: list[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if args else BAD_INPUT_EXIT
    if args[0] in ("-V", "--version"):
        from posecore import __version__

        print(f"c2f-pose {__version__}")
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"c2f: unknown subcommand {name!r}\n\n{_usage()}", file=sys.stderr)
        return BAD_INPUT_EXIT
    target, _ = COMMANDS[name]
    # Waiting OpenMP threads must not spin (torch is up to 30x slower beside other busy
    # processes otherwise); set before any subcommand imports torch.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    module_name, func_name = target.split(":")
    func = getattr(importlib.import_module(module_name), func_name)
    return int(func(rest) or 0)
