"""Laplace operators of many meshes built side by side in worker processes.

A collection of 12 frames of a 28K-vertex multi-piece character needs 12 point-cloud
Laplacians of about 1 s each (robust-laplacian holds Python's lock, so threads do not help).
`build_operators` builds the first missing operator here and times it; when the rest would
take longer than PARALLEL_MIN_SECONDS (2 s) it hands shares of them to worker processes
(`sys.executable`: Blender's own Python inside Blender) and builds its own share meanwhile.
The workers run this very core (loaded from its folder under a private package name) on the
same arrays, so the operators are the same as built here, bit for bit; a worker that fails
(or is not available) only means its share is built here. SHAPECOLL_WORKERS sets how many
processes share the work (this one included; default: the CPU count, at most MAX_WORKERS;
1 builds everything here). Where workers were started ahead (core.warm_workers: the batch
starts them while it samples the frames), the idle ones share the operators mesh by mesh from
the first one on (each process builds the next mesh no other has claimed: `claim`), and one
takes a BasisPrefetch instead of a new process, with no start-up to wait for.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .laplacian import LaplaceOperator, WeldedMesh, laplace_operator, spectral_basis
from .mesh import Mesh
from .progress import report
from .worker_process import worker_bootstrap, worker_popen_kwargs

PARALLEL_MIN_SECONDS = 2.0  # estimated seconds of the remaining operators below which all are built here
# (3.0 before: X Bot / Y Bot's 23 remaining 4000-vertex proxy operators, 0.15-0.16 s of CPU each at load ~15,
# ~0.1 s idle by the 6000-vertex ones' ratio, could have been built here one after the other; cat/lion's 19
# remaining, ~0.07 s each idle (its laplacians timer: 1.4 s), stay here)
MAX_WORKERS = 4
WORKER_STARTUP_S = 1.0  # about what a worker needs before its first operator (imports)

_BOOTSTRAP = worker_bootstrap(
    "core_dir, inputs, outputs, kind = sys.argv[1:5]\n"
    "k = int(sys.argv[5]) if len(sys.argv) > 5 else None\n",
    "from _shapecoll_core_worker.operator_pool import worker_main\n"
    "sys.exit(worker_main(inputs, outputs, kind, k))\n")


_DIRECTORY_BOOTSTRAP = worker_bootstrap(
    "core_dir, directory, outputs, kind, limit, base, k = sys.argv[1:8]\n",
    "from _shapecoll_core_worker.operator_pool import directory_worker_main\n"
    "sys.exit(directory_worker_main(directory, outputs, kind, int(limit), int(base), int(k)))\n")


def worker_count() -> int:
    """Processes sharing the operators (this one included): SHAPECOLL_WORKERS, else the CPU
    count (at most MAX_WORKERS)."""
    env = os.environ.get("SHAPECOLL_WORKERS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    return max(1, min(os.cpu_count() or 1, MAX_WORKERS))


def pack(op: LaplaceOperator) -> dict:
    """The arrays of a LaplaceOperator (what a worker writes)."""
    L = op.stiffness.tocsr()
    w = op.welded
    return {"data": L.data, "indices": L.indices, "indptr": L.indptr, "shape": np.array(L.shape),
            "mass": op.mass, "weld": op.weld, "meta": np.array([op.n_components, op.scale], float),
            "kind": np.array(op.kind), "wv": w.vertices, "wf": w.faces, "ww": w.weld, "wk": w.kept_faces}


def unpack(z) -> LaplaceOperator:
    """The LaplaceOperator of `pack`'s arrays."""
    L = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=tuple(int(x) for x in z["shape"]))
    n_comp, scale = z["meta"]
    return LaplaceOperator(L, z["mass"], z["weld"], int(n_comp), str(z["kind"]), float(scale),
                           WeldedMesh(z["wv"], z["wf"], z["ww"], z["wk"]))


def worker_main(inputs: str, outputs: str, kind: str, k: int | None = None, claims: str | None = None,
                order: list[int] | None = None) -> int:
    """In a worker process: the operator of every mesh in `inputs` (v0, f0, v1, f1, ...),
    written to outputs_<i>.npz (pack's arrays); with k, also its first k eigenpairs
    (core.laplacian.spectral_basis; arrays "evals", "evecs"). With `claims` (a folder), only
    the meshes this worker claims there first (`claim`), tried in `order` (default: last first)."""
    with np.load(inputs) as z:
        n = len(z.files) // 2
        given = [(z[f"v{i}"], z[f"f{i}"]) for i in range(n)]
    for i in (range(n) if claims is None else (order if order is not None else range(n - 1, -1, -1))):
        if claims is not None and not claim(claims, i):
            continue
        mesh = Mesh(*given[i], name=f"worker mesh {i}")
        out = f"{outputs}_{i}.npz"
        op = laplace_operator(mesh, kind=kind)
        arrays = pack(op)
        if k is not None:
            b = spectral_basis(op, k)
            arrays.update(evals=b.eigenvalues, evecs=b.eigenvectors)
        np.savez(out + ".tmp.npz", **arrays)
        os.replace(out + ".tmp.npz", out)
    return 0


def claim(folder: str | Path, i: int) -> bool:
    """Take mesh i of a shared build (build_operators with warm workers): True for the one
    process that creates folder/i first (an exclusive create), False for every other."""
    try:
        os.close(os.open(os.path.join(folder, str(int(i))), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def directory_worker_main(directory: str, outputs: str, kind: str, max_vertices: int, base: int = -1,
                          k: int = 0) -> int:
    """In a worker process: read every mesh file of `directory` in read_collection's order,
    write their arrays to outputs_meshes.npz (v0, f0, v1, ...), then the operator of each to
    outputs_<i>.npz (pack's arrays and "key", its core.laplacian.mesh_key), and with
    0 <= base the first k eigenpairs of mesh `base` to outputs_basis.npz ("key", "evals",
    "evecs"); no operators when the first has more than max_vertices vertices."""
    from .collection import mesh_files
    from .laplacian import mesh_key
    from .mesh import read_mesh

    meshes = [read_mesh(path) for path in mesh_files(directory)]
    arrays = {}
    for i, mesh in enumerate(meshes):
        arrays[f"v{i}"], arrays[f"f{i}"] = mesh.vertices, mesh.faces
    np.savez(f"{outputs}_meshes.tmp.npz", **arrays)
    os.replace(f"{outputs}_meshes.tmp.npz", f"{outputs}_meshes.npz")
    for i, mesh in enumerate(meshes):
        if i == 0 and mesh.n_vertices > max_vertices:
            return 0
        op = laplace_operator(mesh, kind=kind)
        if i == base:
            base_op = op
        arrays = pack(op)
        arrays["key"] = np.array(mesh_key(mesh))
        out = f"{outputs}_{i}.npz"
        np.savez(out + ".tmp.npz", **arrays)
        os.replace(out + ".tmp.npz", out)
    if 0 <= base < len(meshes) and k > 0:
        try:
            b = spectral_basis(base_op, k)
        except Exception:  # (too few vertices...) the matching builds it and says why
            return 0
        np.savez(f"{outputs}_basis.tmp.npz", key=np.array(mesh_key(meshes[base])), evals=b.eigenvalues,
                 evecs=b.eigenvectors)
        os.replace(f"{outputs}_basis.tmp.npz", f"{outputs}_basis.npz")
    return 0


def core_free() -> bool:
    """True when the 1-minute load average leaves a CPU free (os.getloadavg; False where it
    does not exist). A worker process beside the main one pays only then: on a loaded machine
    (cat/lion `python -m core match`, load 11-14 on 2 cores) B's worker made the run slower,
    9.7 / 9.7 / 10.9 -> 12.0 / 12.2 / 10.7 s wall, 6.3-7.0 -> 7.0-8.0 s of CPU (alternated)."""
    try:
        return os.getloadavg()[0] <= (os.cpu_count() or 1) - 1
    except (AttributeError, OSError):
        return False


PREFETCH_PATIENCE_S = 0.5  # python -m core match waits at most this long for B's worker (module DirectoryPrefetch)


class DirectoryPrefetch:
    """The Laplace operators of a directory's meshes built in a worker process from the start
    of a command (`python -m core match`: B's files are read and their operators built
    there while this process reads A and builds A's; `meshes(0)` hands over the arrays the
    worker has read if it has, else B is read here). `into(cache, meshes)` waits for the worker and stores the operator of every mesh whose content the
    worker read too (same code, same arrays: the same operator bit for bit; matched by
    mesh_key, so a file changed meanwhile is simply built here). Meshes above max_vertices
    (matched on proxies, core.proxy) get nothing. start returns None where a worker cannot
    run (one CPU, SHAPECOLL_WORKERS=1, no usable Python)."""

    def __init__(self, proc, tmp):
        self.proc, self._tmp = proc, tmp

    @classmethod
    def start(cls, directory: str, kind: str, max_vertices: int, basis: tuple[int, int] | None = None):
        """basis (index, k): the worker also builds the first k eigenpairs of that mesh (the
        matching's first base shape), after the operators. Unless SHAPECOLL_WORKERS asks for
        workers, none is started while no CPU is free (core_free)."""
        if worker_count() < 2 or not _usable_python() or not os.path.isdir(directory):
            return None
        if not os.environ.get("SHAPECOLL_WORKERS", "").strip() and not core_free():
            return None
        tmp = tempfile.TemporaryDirectory(prefix="shapecoll_dir_ops_")
        try:
            with open(Path(tmp.name) / "stderr.txt", "wb") as err:
                proc = subprocess.Popen([sys.executable, "-c", _DIRECTORY_BOOTSTRAP, str(Path(__file__).resolve().parent),
                                         os.path.abspath(directory), str(Path(tmp.name) / "op"), kind,
                                         str(int(max_vertices))] + [str(int(x)) for x in (basis or (-1, 0))],
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                        **worker_popen_kwargs())
        except OSError:
            tmp.cleanup()
            return None
        return cls(proc, tmp)

    def meshes(self, timeout: float = 600.0) -> list[tuple[np.ndarray, np.ndarray]] | None:
        """The (vertices, faces) of the directory's meshes as the worker read them, in
        read_collection's order, once it has (at most timeout s); None when it failed."""
        path = Path(self._tmp.name) / "op_meshes.npz"
        t0 = time.perf_counter()
        while not path.is_file():
            if self.proc.poll() is not None and not path.is_file():
                return None
            if time.perf_counter() - t0 > timeout:
                return None
            time.sleep(0.005)
        with np.load(path) as z:
            n = len(z.files) // 2
            return [(z[f"v{i}"], z[f"f{i}"]) for i in range(n)]

    def cancel(self) -> None:
        """Stop the worker and drop its files."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._tmp.cleanup()

    def into(self, cache, meshes, timeout: float = 600.0) -> int:
        """Wait for the worker (at most timeout s), store in `cache` the operators of the
        `meshes` it has built by then, and the eigenbasis it was asked for if it is built, then
        stop the worker (what it has not built, the matching builds; the wait counts in
        cache.stats["laplacian_s"]); how many operators."""
        from .laplacian import mesh_key

        t0 = time.perf_counter()
        stored = 0
        try:
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass  # what it has written is complete (each file written, then renamed)
            if self.proc.returncode not in (None, 0):
                return 0
            by_key = {mesh_key(m): m for m in meshes}
            for out in sorted(Path(self._tmp.name).glob("op_*.npz")):
                if out.name.endswith(".tmp.npz") or out.name in ("op_meshes.npz", "op_basis.npz"):
                    continue
                with np.load(out) as z:
                    mesh = by_key.get(str(z["key"]))
                    if mesh is not None:
                        cache.store(mesh, unpack(z))
                        stored += 1
            basis = Path(self._tmp.name) / "op_basis.npz"
            if basis.is_file():
                from .laplacian import SpectralBasis

                with np.load(basis) as z:
                    mesh = by_key.get(str(z["key"]))
                    if mesh is not None:
                        op = cache.operator(mesh)  # stored just above (the basis is of that operator)
                        cache.store(mesh, op, SpectralBasis(z["evals"], z["evecs"], op))
            return stored
        finally:
            self.cancel()
            cache.count("laplacian_s", time.perf_counter() - t0)
            cache.count("laplacian_n", stored)


class BasisPrefetch:
    """The Laplace operator and first k eigenpairs of one mesh built in a worker process
    while this one does something else (core.proxy starts B's full base shape as soon as the
    matching's base pair is final, so it runs beside the certificate and A's lift: the two
    largest factorizations of a game-character run side by side). `into(cache)` waits for the worker and stores both
    in the SpectralCache (the same arrays as built here: same code, same inputs); when the
    worker failed nothing is stored and the cache builds them as usual. `start` returns None
    when a worker does not pay or cannot run (one CPU, SHAPECOLL_WORKERS=1, no usable Python)."""

    def __init__(self, mesh: Mesh, k: int, proc, folder, tmp):
        self.mesh, self.k, self.proc, self.folder, self._tmp = mesh, k, proc, folder, tmp

    @classmethod
    def start(cls, mesh: Mesh, kind: str, k: int):
        if worker_count() < 2 or not _usable_python():
            return None
        tmp = tempfile.TemporaryDirectory(prefix="shapecoll_basis_")
        folder = Path(tmp.name)
        proc = _start_worker([mesh], kind, folder, "b", k)
        if proc is None:
            tmp.cleanup()
            return None
        return cls(mesh, k, proc, folder, tmp)

    def done(self) -> bool:
        """Whether the worker has ended (into() would not wait)."""
        return self.proc.poll() is not None

    def cancel(self) -> None:
        """Stop the worker and drop its files (the caller failed or was cancelled meanwhile)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._tmp.cleanup()

    def into(self, cache, timeout: float = 600.0) -> bool:
        """Wait for the worker (at most timeout s) and store its operator and basis in `cache`
        (the wait is counted in cache.stats["eigenbasis_s"]); True when they were stored."""
        from .laplacian import SpectralBasis

        t0 = time.perf_counter()
        try:
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            out = self.folder / "b_0.npz"
            if self.proc.returncode != 0 or not out.is_file():
                return False
            with np.load(out) as z:
                op = unpack(z)
                basis = SpectralBasis(z["evals"], z["evecs"], op)
            cache.store(self.mesh, op, basis)
            return True
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._tmp.cleanup()
            cache.count("eigenbasis_s", time.perf_counter() - t0)


class BasisThread:
    """The Laplace operator and first k eigenpairs of one mesh built on a thread of this
    process (core.proxy: A's full base shape while the certificate runs in a warm worker,
    core.warm_workers, and this process would only wait for it). Built as SpectralCache.basis
    builds them (its cached operator if it has one); `into(cache)` waits and stores both (the
    wait counted in cache.stats), or does nothing when the thread failed (the
    cache then builds them as usual, raising their error)."""

    def __init__(self, mesh: Mesh, cache, k: int):
        import threading

        self.mesh, self.k, self.result = mesh, k, None
        op = cache.cached_operator(mesh)
        self._thread = threading.Thread(target=self._run, args=(op, cache.kind), name="shapecoll-basis", daemon=True)
        self._thread.start()

    def _run(self, op, kind) -> None:
        try:
            op = laplace_operator(self.mesh, kind=kind) if op is None else op
            self.result = (op, spectral_basis(op, self.k))
        except Exception:
            self.result = None

    def done(self, timeout: float = 0.0) -> bool:
        """Whether the thread has ended (into() would not wait), waiting at most timeout s for it."""
        if timeout > 0:
            self._thread.join(timeout)
        return not self._thread.is_alive()

    def into(self, cache) -> bool:
        """Wait for the thread (the wait counted in cache.stats["eigenbasis_s"], as BasisPrefetch's)
        and store its operator and basis in `cache`; True when they were stored."""
        t0 = time.perf_counter()
        self._thread.join()
        cache.count("eigenbasis_s", time.perf_counter() - t0)
        if self.result is None:
            return False
        cache.store(self.mesh, *self.result)
        return True


def _start_worker(meshes: list[Mesh], kind: str, folder: Path, tag: str, k: int | None = None):
    """Popen of a worker building `meshes` (None when it cannot be started); an idle warm
    worker's WarmJob (core.warm_workers: the same files) when there is one."""
    inputs = folder / f"{tag}_in.npz"
    arrays = {}
    for i, m in enumerate(meshes):
        arrays[f"v{i}"], arrays[f"f{i}"] = m.vertices, m.faces
    np.savez(inputs, **arrays)
    from . import warm_workers

    warm = warm_workers.take()  # started ahead (core.warm_workers): no imports to wait for
    if warm is not None:
        return warm.submit({"do": "operators", "inputs": str(inputs), "outputs": str(folder / tag), "kind": kind,
                            "k": None if k is None else int(k)})
    core_dir = str(Path(__file__).resolve().parent)
    try:
        with open(folder / f"{tag}_stderr.txt", "wb") as err:
            return subprocess.Popen([sys.executable, "-c", _BOOTSTRAP, core_dir, str(inputs), str(folder / tag), kind]
                                    + ([] if k is None else [str(int(k))]),
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                    **worker_popen_kwargs())
    except OSError:
        return None


def _usable_python() -> bool:
    """sys.executable is a Python interpreter (Blender 2.92+ points it at its bundled Python)."""
    exe = os.path.basename(sys.executable or "").lower()
    return exe.startswith("python")


def split_shares(jobs: list, n_proc: int, per_op: float, startup: float | None = None) -> list[list]:
    """jobs split into n_proc shares, the first this process's: a worker starts `startup`
    seconds late (WORKER_STARTUP_S), so it gets that much less work and all end together
    (X Bot -> Y Bot's 23 remaining proxy operators of ~0.2 s on 2 processes: 14 here, 9 in the
    worker, against 11 / 12 evenly: ~3.4 -> ~2.8 s idle); every worker gets at least one."""
    startup = WORKER_STARTUP_S if startup is None else startup
    n_w = n_proc - 1
    per_worker = (len(jobs) - startup / max(per_op, 1e-9)) / n_proc
    per_worker = int(min(max(1, round(per_worker)), len(jobs) // n_proc))
    own = len(jobs) - n_w * per_worker
    return [jobs[:own]] + [jobs[own + j * per_worker:own + (j + 1) * per_worker] for j in range(n_w)]


def build_operators(meshes: list[Mesh], kind: str = "auto", workers: int | None = None, progress=None,
                    stage: str = "Laplacians") -> list[LaplaceOperator]:
    """[laplace_operator(m, kind) for m in meshes], shared with worker processes when that
    pays (module docstring). progress(stage, fraction) is called as operators are done and
    may raise (a cancel), which stops the workers."""
    n = len(meshes)
    if n == 0:
        return []
    workers = worker_count() if workers is None else max(1, int(workers))
    from .warm_workers import idle_count

    warm = min(idle_count(), workers - 1, n - 1) if _usable_python() else 0
    if warm > 0:
        return _claimed_operators(meshes, kind, warm, progress, stage)
    ops: list[LaplaceOperator | None] = [None] * n
    t0 = time.perf_counter()
    ops[0] = laplace_operator(meshes[0], kind=kind)
    per_op = time.perf_counter() - t0
    report(progress, stage, 1 / n)
    rest = list(range(1, n))
    n_proc = min(workers, len(rest))
    if n_proc < 2 or per_op * len(rest) < PARALLEL_MIN_SECONDS or not _usable_python():
        for i in rest:
            ops[i] = laplace_operator(meshes[i], kind=kind)
            report(progress, stage, (i + 1) / n)
        return ops
    shares = split_shares(rest, n_proc, per_op)
    with tempfile.TemporaryDirectory(prefix="shapecoll_ops_") as tmp:
        folder = Path(tmp)
        procs = [(f"w{j}", _start_worker([meshes[i] for i in share], kind, folder, f"w{j}"), share)
                 for j, share in enumerate(shares[1:], 1)]
        try:
            done = 1
            for i in shares[0]:
                ops[i] = laplace_operator(meshes[i], kind=kind)
                done += 1
                report(progress, stage, done / n)
            budget = WORKER_STARTUP_S + 10 * per_op * max(len(s) for s in shares) + 60
            for tag, proc, share in procs:
                if proc is not None:
                    try:
                        proc.wait(timeout=max(budget - (time.perf_counter() - t0), 1.0))
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
                for k, i in enumerate(share):
                    written = proc is not None and proc.returncode == 0
                    ops[i] = _written_or_built(folder / f"{tag}_{k}.npz" if written else None, meshes[i], kind)
                    done += 1
                    report(progress, stage, done / n)
        finally:
            for _, proc, _ in procs:
                if proc is not None and proc.poll() is None:
                    proc.kill()
                    proc.wait()
    return ops


def _written_or_built(out: Path | None, mesh: Mesh, kind: str) -> LaplaceOperator:
    """The operator a worker wrote to `out` (a pack() npz), or, when there is none (None or no
    file: the worker failed), mesh's built here (a bad mesh raises its own error here)."""
    if out is not None and out.is_file():
        with np.load(out) as z:
            return unpack(z)
    return laplace_operator(mesh, kind=kind)


def _claimed_operators(meshes: list[Mesh], kind: str, n_workers: int, progress, stage: str) -> list[LaplaceOperator]:
    """build_operators with n_workers idle warm workers (core.warm_workers: no start-up, so
    no first operator to time): every process builds the next mesh no other has claimed
    (`claim`), this one from the first, the workers from the last, so all end within one
    operator of each other whatever each one's speed (the static shares of split_shares had
    this process wait ~0.6 s for the worker on the lead's X Bot -> Y Bot timeline). What a
    worker did not write (it failed) is built here."""
    from . import warm_workers

    n = len(meshes)
    ops: list[LaplaceOperator | None] = [None] * n
    with tempfile.TemporaryDirectory(prefix="shapecoll_ops_") as tmp:
        folder = Path(tmp)
        claims = folder / "claims"
        claims.mkdir()
        inputs = folder / "in.npz"
        arrays = {}
        for i, m in enumerate(meshes):
            arrays[f"v{i}"], arrays[f"f{i}"] = m.vertices, m.faces
        np.savez(inputs, **arrays)
        jobs = []
        for j in range(n_workers):
            w = warm_workers.take()
            if w is None:
                break
            start = n - 1 - j * n // n_workers  # worker j starts its way down from here
            order = [(start - i) % n for i in range(n)]
            jobs.append((f"w{j}", w.submit({"do": "operators", "inputs": str(inputs), "outputs": str(folder / f"w{j}"),
                                            "kind": kind, "k": None, "claims": str(claims), "order": order})))
        try:
            done, slowest = 0, 0.0
            for i in range(n):
                if claim(claims, i):
                    t0 = time.perf_counter()
                    ops[i] = laplace_operator(meshes[i], kind=kind)
                    slowest = max(slowest, time.perf_counter() - t0)
                    done += 1
                    report(progress, stage, done / n)
            for _, job in jobs:  # each has at most the one operator it is building left
                try:
                    job.wait(timeout=10 * slowest + 60)
                except subprocess.TimeoutExpired:
                    job.kill()
            for i in range(n):
                if ops[i] is None:  # (a worker's file is written, then renamed: complete)
                    out = [folder / f"{tag}_{i}.npz" for tag, _ in jobs if (folder / f"{tag}_{i}.npz").is_file()]
                    ops[i] = _written_or_built(out[0] if out else None, meshes[i], kind)
                    done += 1
                    report(progress, stage, done / n)
        finally:
            for _, job in jobs:
                if job.poll() is None:
                    job.kill()
    return ops
