"""`c2f compare`: two sets of predictions on the same labelled images, paired target by target.

    c2f compare --set GT A.json B.json [--set GT2 A2.json B2.json ...]
                [--names A B] [--out COMPARE.json]

Whether a lever (another model, recipe or inference config: B) beats a baseline (A) by more
than the noise. Each `--set` is a dataset folder and two predictions files of its images, from
`c2f infer`; several sets are pooled (their targets together, their scenes resampled
together). Every labelled target of the images is matched as `c2f eval` matches it
(infer.evaluate.match_predictions: the same gate and symmetry), once under A and once under B,
and is right under each when its rotation error is below pi/6 (and pi/18).

Per occlusion level (the target's measured level, as `c2f eval`'s per_level), over L1-L3 and
over every level: the targets `n` and scenes `n_scenes`, the accuracies under A and B, their
difference B - A, and its 95% percentile bootstrap interval over scenes
(BOOTSTRAP_RESAMPLES resamples of the pooled scenes with replacement, numpy, seed
BOOTSTRAP_SEED of infer.evaluate: deterministic). Scenes, not targets, are resampled: a
ladder is one scene, and its targets at every level share the occluders, background, light
and instance, so their outcomes are correlated; resampling targets would give intervals too
narrow. `b_only` / `a_only`: the targets only B / only A gets right (the rest agree). An
interval holding 0 is no difference at this power.

Both files of a set must predict the same images: a paired comparison over different images
would compare the images, not the models. A dataset given in two sets is refused (its targets
would count twice).

Prints a Markdown table; --out writes the JSON, the same table beside it (.md) and a plot
(.png): per level and group, the accuracies under A and B (left) and the difference B - A with
its interval (right), at pi/6 and pi/18.

Exit codes: 0 done; 2 bad input (a file that cannot be read, predictions of other images, a
set repeated, a bad --out, named in one line; nothing written); 1 no labelled target to
compare, or an output not written.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from infer.eval_report import ACC_THRESHOLDS
from infer.evaluate import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, cluster_bootstrap, match_predictions
from infer.paths import check_output_file, check_overlaps
from posecore import records

#: the groups of levels reported beside each level: name -> the levels it pools
LEVEL_GROUPS = {"1-3": (1, 2, 3), "all": (0, 1, 2, 3)}


class CompareInputError(ValueError):
    """Bad input to the comparison (named file, field or argument)."""


def right_or_wrong(pred: str | Path, gt: str | Path) -> tuple[dict[tuple, tuple], set[tuple]]:
    """({(split, scene_id, im_id, gt_id): (level, right (K,) bool)}, predicted images) for the
    labelled targets of the predicted images of gt: right per ACC_THRESHOLDS (pi/6, pi/18) of
    the rotation error after c2f eval's matching (a missed target is wrong at every
    threshold); targets without a level are left out."""
    scan = match_predictions(pred, gt)
    out = {}
    for m in scan.matched:
        if m.level is None:
            continue
        out[m.where] = (m.level, m.right())
    return out, scan.predicted_images


def compare(sets: list[tuple[str, str, str]]) -> dict:
    """The comparison (module docstring) of sets [(gt, a_pred, b_pred)]: {"sets": [...],
    "levels": {"0": {...}, ..., "1-3": {...}, "all": {...}}, "interval", "resamples", "seed"};
    accuracies and differences are shares in [0, 1].

    Raises:
        CompareInputError: a set's two files predict different images, a dataset given twice.
        ValueError (records.RecordError): an unreadable or malformed file, named.
    """
    seen: dict[str, int] = {}
    rows: list[tuple[int, tuple, int, np.ndarray, np.ndarray]] = []  # set, scene, level, a, b
    set_info = []
    for i, (gt, a_pred, b_pred) in enumerate(sets):
        key = os.path.realpath(gt)
        if key in seen:
            raise CompareInputError(
                f"--set {i + 1}: the dataset {gt} is already set {seen[key] + 1}'s (its targets "
                "would count twice); give each dataset once"
            )
        seen[key] = i
        a, a_images = right_or_wrong(a_pred, gt)
        b, b_images = right_or_wrong(b_pred, gt)
        if a_images != b_images:
            only_a, only_b = sorted(a_images - b_images), sorted(b_images - a_images)
            raise CompareInputError(
                f"--set {i + 1}: {a_pred} and {b_pred} predict different images of {gt} "
                f"({len(a_images)} and {len(b_images)}; {len(only_a)} only in the first, e.g. "
                f"{only_a[:3]}, {len(only_b)} only in the second, e.g. {only_b[:3]} as (split, "
                "scene_id, im_id)): a paired comparison needs the same images"
            )
        for where, (level, ok_a) in sorted(a.items()):
            rows.append((i, where[:2], level, ok_a, b[where][1]))
        set_info.append({"gt": str(gt), "a": str(a_pred), "b": str(b_pred),
                         "images": len(a_images), "targets": len(a)})  # fmt: skip
    groups = {str(lv): (lv,) for lv in sorted({r[2] for r in rows})} | LEVEL_GROUPS
    levels = {}
    for name, members in groups.items():
        sel = [r for r in rows if r[2] in members]
        if not sel:
            continue
        levels[name] = _paired_figures(sel)
    return {
        "sets": set_info,
        "interval": "95% percentile bootstrap over scenes (ladders), the sets pooled",
        "resamples": BOOTSTRAP_RESAMPLES,
        "seed": BOOTSTRAP_SEED,
        "levels": levels,
    }


def _paired_figures(rows: list[tuple[int, tuple, int, np.ndarray, np.ndarray]]) -> dict:
    """n, n_scenes and per threshold: acc under a and b, diff b - a with its interval over
    scenes, b_only and a_only, for rows (set, scene, level, right under a (K,), under b)."""
    names = list(ACC_THRESHOLDS)
    a = np.stack([r[3] for r in rows]).astype(float)  # (N, K)
    b = np.stack([r[4] for r in rows]).astype(float)
    by_scene: dict[tuple, list[int]] = defaultdict(list)
    for j, r in enumerate(rows):
        by_scene[(r[0], *r[1])].append(j)
    diff, ci = cluster_bootstrap([(b - a)[idx] for idx in by_scene.values()])
    out: dict = {"n": len(rows), "n_scenes": len(by_scene)}
    for k, name in enumerate(names):
        out[f"{name}_a"] = float(a[:, k].mean())
        out[f"{name}_b"] = float(b[:, k].mean())
        out[f"diff_{name}"] = float(diff[k])
        out[f"ci95_diff_{name}"] = None if ci is None else [float(ci[0][k]), float(ci[1][k])]
        out[f"b_only_{name}"] = int(((b[:, k] == 1) & (a[:, k] == 0)).sum())
        out[f"a_only_{name}"] = int(((a[:, k] == 1) & (b[:, k] == 0)).sum())
    return out


def markdown_table(result: dict, names: tuple[str, str] = ("A", "B")) -> str:
    """The comparison as people read it: a row per level and group, acc @ pi/6 and pi/18."""
    a, b = names
    lines = [
        f"Paired comparison, {a} -> {b} ({result['interval']}; "
        f"{sum(s['targets'] for s in result['sets'])} targets in {len(result['sets'])} set(s))",
        "",
        f"| level | targets | scenes | {a} pi/6 | {b} pi/6 | {b} - {a} [95%] | {b} only | "
        f"{a} only | {a} pi/18 | {b} pi/18 | {b} - {a} pi/18 [95%] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def diff(v: dict, name: str) -> str:
        ci = v[f"ci95_diff_{name}"]
        text = f"{v[f'diff_{name}']:+.3f}"
        return text if ci is None else f"{text} [{ci[0]:+.3f}, {ci[1]:+.3f}]"

    for level, v in result["levels"].items():
        label = f"L{level}" if level.isdigit() else level
        lines.append(
            f"| {label} | {v['n']} | {v['n_scenes']} | {v['acc_pi6_a']:.3f} | "
            f"{v['acc_pi6_b']:.3f} | {diff(v, 'acc_pi6')} | {v['b_only_acc_pi6']} | "
            f"{v['a_only_acc_pi6']} | {v['acc_pi18_a']:.3f} | {v['acc_pi18_b']:.3f} | "
            f"{diff(v, 'acc_pi18')} |"
        )
    lines += ["", "An interval holding 0 is no difference at this power."]
    return "\n".join(lines) + "\n"


def plot(result: dict, path: str | Path, names: tuple[str, str] = ("A", "B")) -> None:
    """The comparison as a figure (module docstring) written to path (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = names
    groups = list(result["levels"])
    x = np.arange(len(groups))
    labels = [f"L{g}" if g.isdigit() else g for g in groups]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    for k, (name, label) in enumerate((("acc_pi6", "pi/6"), ("acc_pi18", "pi/18"))):
        shift = (k - 0.5) * 0.3
        for side, who, marker in (("a", a, "o"), ("b", b, "s")):
            ys = [result["levels"][g][f"{name}_{side}"] for g in groups]
            left.plot(x + shift, ys, marker, color=f"C{k}", label=f"{who} @ {label}",
                      fillstyle="none" if side == "a" else "full")  # fmt: skip
        d = np.array([result["levels"][g][f"diff_{name}"] for g in groups])
        ci = [
            result["levels"][g][f"ci95_diff_{name}"] or [v, v]
            for g, v in zip(groups, d, strict=True)
        ]  # no interval (one scene): a point
        err = np.abs(np.array(ci).T - d)
        right.errorbar(x + shift, d, yerr=err, fmt="o", color=f"C{k}", capsize=3,
                       label=f"@ {label}")  # fmt: skip
    left.set_ylim(0, 1)
    left.set_ylabel("accuracy")
    right.axhline(0.0, color="grey", lw=0.8)
    right.set_ylabel("B - A (95% interval)")
    right.set_title(f"B = {b}, A = {a}", fontsize=8)  # long names do not fit the axis label
    for ax in (left, right):
        ax.set_xticks(x, labels)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="c2f compare",
        description=__doc__.splitlines()[0],
        epilog="Exit codes: 0 done, 2 bad input, 1 nothing to compare or an output not written.",
    )
    ap.add_argument("--set", dest="sets", action="append", nargs=3, required=True,
                    metavar=("GT", "A_PRED", "B_PRED"),
                    help="a dataset folder and the baseline's and the lever's predictions of "
                    "its images (c2f infer); repeat to pool datasets")  # fmt: skip
    ap.add_argument("--names", nargs=2, default=("A", "B"), metavar=("A", "B"),
                    help="what to call the two in the table (default A B)")  # fmt: skip
    ap.add_argument("--out", help="comparison JSON (the table .md and the plot .png beside it)")
    args = ap.parse_args(argv)
    try:
        if args.out:
            out = Path(args.out)
            written = [out, out.with_suffix(".md"), out.with_suffix(".png")]
            for path in written:
                check_output_file(path, "--out")
            inputs = [(f"--set {i + 1}", p) for i, s in enumerate(args.sets) for p in s[1:]]
            check_overlaps([("--out", p) for p in written], inputs,
                           [(f"--set {i + 1}", s[0]) for i, s in enumerate(args.sets)])  # fmt: skip
        result = compare([tuple(s) for s in args.sets])
    except ValueError as exc:  # CompareInputError and RecordError: named in the message
        print(f"c2f compare: {exc}", file=sys.stderr)
        return 2
    if not result["levels"]:
        print("c2f compare: nothing to compare: no labelled target with a level in the "
              "predicted images; nothing written", file=sys.stderr)  # fmt: skip
        return 1
    result["names"] = list(args.names)
    table = markdown_table(result, tuple(args.names))
    print(table, end="")
    if args.out:
        try:
            records.atomic_write_json(out, result)
            records.atomic_write_bytes(out.with_suffix(".md"), table.encode("utf-8"))
            plot(result, out.with_suffix(".png"), tuple(args.names))
        except OSError as exc:
            print(f"c2f compare: cannot write the outputs: {exc}", file=sys.stderr)
            return 1
    return 0
