"""Independent pieces of one computation run side by side in threads (no bpy).

numpy's array loops and BLAS release the GIL, so the chunks of a search (queries grouped
or chunked, each piece's answers independent of the others: the same numbers in any order)
run on several cores at once. THREADS: os.cpu_count() up to MAX_THREADS, or the environment
variable SHAPECOLL_THREADS (1: everything in the calling thread). On a loaded machine the
threads only share its cores; the answers are the same either way.

spans(n, min_size) cuts n items into one contiguous span per thread (no shorter than min_size);
side_by_side(first, second) runs two independent computations at once (always a second
thread); in_background(fn, *args) starts one whose result nobody waits for (a warm-up);
ahead(fn, *args) starts one whose result is asked for later (a Future).
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor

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


def spans(n: int, min_size: int) -> list[tuple[int, int]]:
    """[(start, stop)]: 0..n cut into contiguous spans, one per thread `each` uses (at most
    n_threads()) but none shorter than min_size (one span when n < 2 * min_size or with one
    thread): the pieces a search whose answers are per item is split into."""
    k = max(1, min(n_threads(), n // max(int(min_size), 1)))
    cuts = [round(i * n / k) for i in range(k + 1)]
    return [(cuts[i], cuts[i + 1]) for i in range(k)]


def side_by_side(first, second):
    """(first(), second()), second on a worker thread while first runs here (the two are
    independent: the same results as one after the other). An exception of either (a cancel
    raised by progress) is raised here once both have ended."""
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="shapecoll-side") as pool:
        later = pool.submit(second)
        out = first()
        return out, later.result()


def in_background(fn, *args, name: str = "shapecoll-background") -> threading.Thread:
    """A started daemon thread running fn(*args), whose exception, if any, is dropped: a
    warm-up (an import, a cached eigenbasis) that the caller's own later call repeats and
    reports if it fails."""
    def run():
        try:
            fn(*args)
        except Exception:
            pass

    t = threading.Thread(target=run, name=name, daemon=True)
    t.start()
    return t


def ahead(fn, *args, name: str = "shapecoll-ahead") -> Future:
    """A Future of fn(*args), computed now on a daemon thread: .result() waits for it and
    returns its value or raises its exception (work whose inputs are known before it is
    needed, started early to run beside what comes first; the same result as calling it then)."""
    out: Future = Future()

    def run():
        try:
            out.set_result(fn(*args))
        except BaseException as e:  # noqa: BLE001 (handed to whoever asks for the result)
            out.set_exception(e)

    threading.Thread(target=run, name=name, daemon=True).start()
    return out
