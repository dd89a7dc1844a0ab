"""Answers kept by the content of their inputs (no bpy).

One UV write-back asks the same questions of the same arrays several times (the welded
vertices of the source: islands, hidden triangles, texture map, chart adjacency, quality),
and core.uv_prepare asks the ones that need no dense map ahead, on another thread, while the
dense map is built: the calls after it find the answers here.

    digest(*parts) -> bytes: SHA-256 of arrays (dtype, shape, bytes) and plain values (repr)
    Memo(kept).get(key, compute) -> compute()'s answer; the last `kept` keys are kept
    forget_all(): every Memo emptied (cold calls)

A kept answer is handed to every caller as it is: callers copy what they change.
"""
from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict

import numpy as np


_ALL: list = []  # every Memo made (forget_all)


def forget_all() -> None:
    """Empty every Memo (tests and benchmarks that time or check cold calls)."""
    for memo in _ALL:
        memo.clear()


def digest(*parts) -> bytes:
    """16 bytes of the SHA-256 of the parts: numpy arrays by dtype, shape and bytes (C order,
    read in place), None and plain values by repr. SHA-256, which CPUs with SHA extensions
    hash in hardware, and no copy of the bytes: the UV write-back's ~35 MB of keys on X Bot ->
    Y Bot hashed twice as fast as by blake2b of a.tobytes() (430 -> 845 MB/s here)."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(memoryview(a).cast("B") if a.size else b"")
        else:
            h.update(repr(p).encode())
        h.update(b"|")
    return h.digest()[:16]


class Memo:
    """A small content-keyed store, safe to share between threads. get(key, compute) returns
    the kept answer of key or compute()'s (computed outside the lock: two threads asking for
    a missing key at once both compute it, the same answer)."""

    def __init__(self, kept: int = 4):
        self.kept = int(kept)
        self._answers: OrderedDict = OrderedDict()
        self._lock = threading.Lock()
        _ALL.append(self)

    def get(self, key, compute):
        with self._lock:
            if key in self._answers:
                self._answers.move_to_end(key)
                return self._answers[key]
        value = compute()
        with self._lock:
            self._answers[key] = value
            self._answers.move_to_end(key)
            while len(self._answers) > self.kept:
                self._answers.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._answers.clear()
