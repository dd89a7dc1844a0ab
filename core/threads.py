"""Independent pieces of one computation run side by side in threads (no bpy).

numpy's array loops and BLAS release the GIL, so the chunks of a search (queries grouped
or chunked, each piece's answers independent of the others: the same numbers in any order)
run on several cores at once. THREADS: os.cpu_count() up to MAX_THREADS, or the environment
variable SHAPECOLL_THREADS (1: everything in the calling thread). On a loaded machine the
threads only share its cores; the answers are the same either way.
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

MAX_THREADS = 4


def n_threads() -> int:
    """Threads `each` uses (module docstring)."""
    env = os.environ.get("SHAPECOLL_THREADS", "").strip()
    n = int(env) if env.isdigit() else min(MAX_THREADS, os.cpu_count() or 1)
    return max(1, n)


def each(fn, items) -> list:
    """[fn(x) for x in items], the calls spread over n_threads() threads (in order)."""
    items = list(items)
    n = min(n_threads(), len(items))
    if n <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=n) as pool:
        return list(pool.map(fn, items))
