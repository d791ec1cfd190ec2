"""The job-array shard convention of every command that splits its work (`--shard I/N`).

Shard I of N takes the work items i with i % N == I: scene ids for `c2f synth`, the input's
images in their listing order for `c2f infer`. So the N shards of a job array cover every item
exactly once, and shard I's share does not depend on how far the others got.
"""

from __future__ import annotations

import argparse

__all__ = ["parse_shard"]


def parse_shard(text: str) -> tuple[int, int]:
    """--shard I/N -> (I, N) with 0 <= I < N (an argparse `type`).

    Raises:
        argparse.ArgumentTypeError: not two integers with 0 <= I < N (argparse names --shard).
    """
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected I/N such as 0/4, got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise argparse.ArgumentTypeError(f"expected 0 <= I < N, got {text!r}")
    return i, n
