"""Decoded dataset images kept in a loader process, so that a file drawn again is not decoded again.

Why: a training sample reads its image and 3-4 masks (PNG). In a profile of the demo recipe's
loader (cpu_diverse.yaml, 480 scenes) the decoding (cv2.imread) was about 12 ms of a sample's
35-50 ms of one core, and with 2 cores that core is taken from the training step. A run draws
each image hundreds of times (5000 steps x 8 samples over 960 images), while the decoded
images of such a dataset fit in a few hundred MB.

Exact: an entry is the reader's array for the same file, and every `get` returns a fresh copy
(the augmentations may write into what they get). The cache is least-recently-used under a
byte budget (`data.decoded_cache_mb`, per loader process), and keeps "no such file" too (the
masks of objects without one). A file changed on disk during a run is not seen again.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np

__all__ = ["DecodedCache"]


class DecodedCache:
    """{key: array or None}, least recently used first out past `max_bytes`.

    get(key, read) -> read()'s result for that key (a copy of the kept array), calling
    read() only the first time (or again after the entry was evicted). max_bytes 0: keep
    nothing (every get reads).
    """

    def __init__(self, max_bytes: int) -> None:
        if max_bytes < 0:
            raise ValueError(f"max_bytes: expected >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self.hits = self.misses = 0
        self._entries: OrderedDict[Hashable, np.ndarray | None] = OrderedDict()

    def get(self, key: Hashable, read: Callable[[], np.ndarray | None]) -> np.ndarray | None:
        if key in self._entries:
            self._entries.move_to_end(key)
            self.hits += 1
            value = self._entries[key]
            return None if value is None else value.copy()
        self.misses += 1
        value = read()
        size = 0 if value is None else value.nbytes
        if self.max_bytes and size <= self.max_bytes:
            kept = None if value is None else value.copy()
            self._entries[key] = kept
            self.nbytes += size
            while self.nbytes > self.max_bytes:
                _, old = self._entries.popitem(last=False)
                self.nbytes -= 0 if old is None else old.nbytes
        return value

    def __len__(self) -> int:
        return len(self._entries)
