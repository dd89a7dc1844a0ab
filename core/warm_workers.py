"""Worker processes started ahead of their work, so their imports overlap what this process does.

A worker process of core.operator_pool pays ~0.4 s of CPU importing numpy, scipy and
robust-laplacian before its first operator, and the certificate's cvxpy costs this process
~1 s of CPU in a thread that fights the eigensolves for Python's lock (scipy.signal, which
cvxpy imports, is most of it; core.solver_import). Inside Blender (shapecoll_addon/batch.py)
the sampling of the frames leaves a core idle: `start()` there starts the workers, which
import everything meanwhile and then wait for jobs. Jobs (one at a time per worker):

- "operators": core.operator_pool.worker_main's files (operators, optionally an eigenbasis),
  what build_operators' shares and BasisPrefetch run; operator_pool takes an idle warm worker
  before starting a new process (`take`, `WarmJob` looks like the Popen it replaces);
- "decimate": core.proxy_prefetch.decimate_files (a matching proxy's decimation, started
  while this process samples or decimates the other side);
- "certify": core.procrustes.procrustes_match(P, Q, certify=True) (`certificate`: the
  matching's PM-SDP certificate), in the worker that imported cvxpy. That worker runs nothing
  but this core, so it imports cvxpy with core.solver_import.DEFER_SCIPY set, as
  `python -m core` does.

A worker runs this very core (loaded from its folder under a private package name, as
operator_pool's workers do) on the same arrays: the results are the same bit for bit. A
worker that fails, is busy or was never started only means the work is done as before (a
fresh worker, or here). Workers exit when this process closes their stdin (`stop`) or ends.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from .worker_process import worker_bootstrap, worker_popen_kwargs

_BOOTSTRAP = worker_bootstrap("core_dir = sys.argv[1]\n",
                              "from _shapecoll_core_worker.warm_workers import serve\n"
                              "sys.exit(serve(sys.argv[2] == 'solver'))\n")

_lock = threading.Lock()
_idle: list["WarmWorker"] = []  # started, not running a job


def serve(solver: bool) -> int:
    """In a worker process: import what the jobs need (cvxpy too when `solver`), then run the
    jobs read from stdin, one JSON line each, answering "ok" or "error ..." on stdout (what
    anything else prints goes to stderr, so no stray line is read as an answer). Ends the
    process (exit status 0) when stdin closes; does not return."""
    answers = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    if solver:
        from . import procrustes, solver_import  # noqa: F401

        solver_import.DEFER_SCIPY = True  # this process runs nothing but this core
        solver_import.cvxpy()
    else:
        import robust_laplacian  # noqa: F401
        import scipy.sparse.linalg  # noqa: F401

        from . import operator_pool  # noqa: F401
    print("ready", file=answers, flush=True)
    for line in sys.stdin:
        job = json.loads(line)
        try:
            if job["do"] == "operators":
                from .operator_pool import worker_main

                worker_main(job["inputs"], job["outputs"], job["kind"], job.get("k"), job.get("claims"), job.get("order"))
            elif job["do"] == "certify":
                _certify_files(job["inputs"], job["outputs"])
            elif job["do"] == "decimate":
                from .proxy_prefetch import decimate_files

                decimate_files(job["inputs"], job["outputs"])
            else:
                raise ValueError(f"unknown job {job['do']!r}")
            answer = "ok"
        except Exception as exc:  # the caller does the work itself
            answer = "error " + " ".join(f"{type(exc).__name__}: {exc}".split())
        print(answer, file=answers, flush=True)
    # stdin closed: every answer is written and flushed, and nothing is left to clean up (the
    # jobs' files belong to the caller), so skip the interpreter's teardown, which frees every
    # module of scipy and cvxpy one by one (~0.25 s of a core per worker, while the batch
    # writes its UVs back)
    answers.flush()
    sys.stderr.flush()
    os._exit(0)


def _certify_files(inputs: str, outputs: str) -> None:
    from .procrustes import procrustes_match

    with np.load(inputs) as z:
        P, Q = z["P"], z["Q"]
    res = procrustes_match(P, Q, certify=True)
    np.savez(outputs + ".tmp.npz", assignment=res.assignment, X=res.X, R=res.R, pair_distances=res.pair_distances,
             meta=np.array(json.dumps({"objective": res.objective, "lower_bound": res.lower_bound, "gap": res.gap,
                                       "timings_s": res.timings_s, "candidates": res.candidates,
                                       "solver": res.solver, "sdp_status": res.sdp_status})))
    os.replace(outputs + ".tmp.npz", outputs)


class WarmWorker:
    """One started worker process; `solver`: it has imported cvxpy."""

    def __init__(self, proc, solver: bool):
        self.proc, self.solver = proc, solver
        self._buf = b""

    def answer(self, timeout: float | None) -> str | None:
        """The worker's next line (None: it ended); subprocess.TimeoutExpired after timeout s
        (0: only what has arrived; where select cannot wait on a pipe (Windows) a timeout
        of 0 raises at once and any other waits for the line)."""
        fd = self.proc.stdout.fileno()
        end = None if timeout is None else time.perf_counter() + timeout
        while b"\n" not in self._buf:
            if end is not None:
                left = max(end - time.perf_counter(), 0.0)
                if os.name == "nt":
                    if left == 0.0:
                        raise subprocess.TimeoutExpired("shapecoll warm worker", timeout)
                else:
                    import select

                    if not select.select([fd], [], [], left)[0]:
                        raise subprocess.TimeoutExpired("shapecoll warm worker", timeout)
            chunk = os.read(fd, 4096)
            if not chunk:
                return None
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        return line.decode("utf-8", "replace").strip()

    def submit(self, job: dict) -> "WarmJob":
        self.proc.stdin.write((json.dumps(job) + "\n").encode())
        self.proc.stdin.flush()
        return WarmJob(self)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self, wait: bool = True) -> None:
        """Close the worker's stdin (it then exits) and reap it: here, or with wait=False on a
        daemon thread (an exiting interpreter that loaded scipy and cvxpy takes ~0.2-0.5 s,
        which the batch need not wait for)."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        if wait:
            self._reap()
        else:
            import threading

            threading.Thread(target=self._reap, name="shapecoll-reap-worker", daemon=True).start()

    def _reap(self) -> None:
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class WarmJob:
    """A job running in a WarmWorker, with the part of subprocess.Popen that core.operator_pool
    uses: wait(timeout), poll(), returncode (0: done, 1: failed), kill() (ends the worker).
    The worker goes back to the idle ones when its job is done."""

    def __init__(self, worker: WarmWorker):
        self.worker, self.returncode, self.message = worker, None, ""

    def _next(self, timeout: float | None) -> None:
        answer = self.worker.answer(timeout)
        if answer == "ready":  # the worker's imports are done; its job's answer follows
            return
        self.returncode = 0 if answer == "ok" else 1
        self.message = answer or "the worker ended"
        if answer is not None and self.returncode == 0 and self.worker.alive():
            with _lock:
                _idle.append(self.worker)
        else:
            self.worker.close()

    def poll(self):
        try:
            while self.returncode is None:
                self._next(0.0)
        except subprocess.TimeoutExpired:
            pass
        return self.returncode

    def wait(self, timeout: float | None = None):
        end = None if timeout is None else time.perf_counter() + timeout
        while self.returncode is None:
            self._next(None if end is None else max(end - time.perf_counter(), 0.0))
        return self.returncode

    def kill(self) -> None:
        if self.returncode is None:
            self.worker.proc.kill()
            self.worker.proc.wait()
            self.returncode = -9


def start(n: int | None = None, solver: bool = True) -> int:
    """Start n workers (None: core.operator_pool.worker_count() - 1), and with `solver` one
    more that imports cvxpy for the certificate; how many started. None where workers do not
    run (one CPU, SHAPECOLL_WORKERS=1, no usable Python) and, unless SHAPECOLL_WORKERS asks
    for workers, while no CPU is free (core.operator_pool.core_free: on a loaded machine the
    extra processes only share the same cores; the run is then the one without them), and with
    SHAPECOLL_WARM_WORKERS=0 (the run without them, workers started as they are needed)."""
    from .operator_pool import _usable_python, core_free, worker_count

    if worker_count() < 2 or not _usable_python():
        return 0
    if not os.environ.get("SHAPECOLL_WORKERS", "").strip() and not core_free():
        return 0
    if os.environ.get("SHAPECOLL_WARM_WORKERS", "").strip() == "0":  # the run without them (A/B timing)
        return 0
    n = worker_count() - 1 if n is None else int(n)
    core_dir = str(Path(__file__).resolve().parent)
    started = []
    for s in [False] * n + ([True] if solver else []):
        try:
            proc = subprocess.Popen([sys.executable, "-c", _BOOTSTRAP, core_dir, "solver" if s else "operators"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    stderr=subprocess.DEVNULL, bufsize=0, **worker_popen_kwargs())
        except OSError:
            continue
        started.append(WarmWorker(proc, s))
    with _lock:
        _idle.extend(started)
    return len(started)


def take(solver: bool = False) -> WarmWorker | None:
    """An idle started worker, removed from the idle ones: with `solver` one that imported
    cvxpy (kept for the certificate), without one that did not; None when there is none."""
    with _lock:
        for w in list(_idle):
            if not w.alive():
                _idle.remove(w)
        pick = [w for w in _idle if w.solver == solver]
        if not pick:
            return None
        _idle.remove(pick[0])
        return pick[0]


def idle_count(solver: bool = False) -> int:
    """How many started workers are idle: with `solver` of those that imported cvxpy, without
    of the others (what `take` would hand out)."""
    with _lock:
        return sum(1 for w in _idle if w.alive() and w.solver == solver)


def stop(wait: bool = True) -> None:
    """Close every idle worker (a worker running a job is closed when its job ends... or with
    this process); wait=False does not wait for them to exit (WarmWorker.close)."""
    with _lock:
        workers = list(_idle)
        _idle.clear()
    for w in workers:
        w.close(wait)


def release(worker: WarmWorker) -> None:
    """Give a worker taken with `take` and given no job back to the idle ones."""
    if worker.alive():
        with _lock:
            _idle.append(worker)


class CertificateJob:
    """procrustes_match(P, Q, certify=True) in a warm worker taken for it (`certificate_job`):
    `start()` sends it the job (at most once), `result()` starts it if need be and waits for its
    ProcrustesResult (the same bit for bit; computed here, as `certificate` does, when the
    worker fails), `cancel()` ends the worker (or gives it back when it was not started).
    A thread waits for the answer, so `seconds` (from start to the answer; with the run here
    added when the worker failed) is the certificate's own time whatever this process does
    meanwhile (core.matching's deferred certificate)."""

    def __init__(self, worker: WarmWorker, P: np.ndarray, Q: np.ndarray):
        self._worker, self.P, self.Q = worker, np.asarray(P, float), np.asarray(Q, float)
        self._job = self._thread = self._tmp = None
        self._code, self._t0, self.seconds = None, 0.0, None

    def start(self) -> "CertificateJob":
        if self._job is not None or self._worker is None:
            return self
        self._tmp = tempfile.TemporaryDirectory(prefix="shapecoll_cert_")
        inputs, self._out = str(Path(self._tmp.name) / "pq.npz"), str(Path(self._tmp.name) / "cert.npz")
        np.savez(inputs, P=self.P, Q=self.Q)
        self._t0 = time.perf_counter()
        self._job = self._worker.submit({"do": "certify", "inputs": inputs, "outputs": self._out})
        self._thread = threading.Thread(target=self._wait, name="shapecoll-certificate", daemon=True)
        self._thread.start()
        return self

    def _wait(self) -> None:
        try:
            self._code = self._job.wait()
        except BaseException:
            self._code = 1
        self.seconds = time.perf_counter() - self._t0

    def result(self):
        from .procrustes import ProcrustesResult, procrustes_match

        self.start()
        try:
            while self._thread.is_alive():  # a join that a KeyboardInterrupt can stop
                self._thread.join(0.5)
            if self._code == 0 and os.path.isfile(self._out):
                with np.load(self._out) as z:
                    meta = json.loads(str(z["meta"]))
                    return ProcrustesResult(z["assignment"], z["X"], z["R"], pair_distances=z["pair_distances"],
                                            **meta)
            t0 = time.perf_counter()
            res = procrustes_match(self.P, self.Q, certify=True)
            self.seconds += time.perf_counter() - t0
            return res
        except BaseException:
            self.cancel()
            raise
        finally:
            self._cleanup()

    def cancel(self) -> None:
        if self._job is None:
            if self._worker is not None:
                release(self._worker)
                self._worker = None
            return
        self._job.kill()
        if self._thread is not None:
            self._thread.join(5.0)
        self._cleanup()

    def _cleanup(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def certificate_job(P: np.ndarray, Q: np.ndarray) -> CertificateJob | None:
    """A CertificateJob of P, Q in an idle worker that imported cvxpy, not started yet; None
    when there is none."""
    w = take(solver=True)
    return None if w is None else CertificateJob(w, P, Q)


def certificate(P: np.ndarray, Q: np.ndarray):
    """procrustes_match(P, Q, certify=True) in an idle worker that imported cvxpy (module
    docstring; the same ProcrustesResult bit for bit), here when there is none or it fails."""
    from .procrustes import procrustes_match

    job = certificate_job(P, Q)
    if job is None:
        return procrustes_match(P, Q, certify=True)
    return job.result()
