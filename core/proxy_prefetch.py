"""core.proxy's decimations started ahead in a warm worker process (core.warm_workers).

A large collection's proxy (core.proxy.collection_proxy) is the decimation of its first
shape's welded mesh (core.resampling.decimated): ~0.6 s of CPU on X Bot / Y Bot, most of it a
Python loop holding Python's lock, so the two sides' decimations on two threads of one
process took about as long as one after the other. `start(mesh)` hands the decimation of
`mesh` (a collection's first shape) to an idle warm worker: the batch
(shapecoll_addon/batch.py) starts the source's while it samples the target, and
core.proxy.match_with_proxies the target's, beside the source's here, when it was not started.
`claim(mesh, n)` takes the started decimation of that mesh (content key, core.laplacian.mesh_key)
and target size; its `result()` waits for it: the Resampling of
decimated(weld_mesh(mesh).vertices, .faces, n), the same arrays as built here bit for bit
(same code, same inputs), or None when the worker failed (the caller decimates here).
"""
from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path

import numpy as np

_lock = threading.Lock()
_started: dict[tuple[str, int], "Decimation"] = {}  # (mesh_key, n_vertices) -> running decimation


class Decimation:
    """One decimation running in a warm worker (core.warm_workers.WarmJob)."""

    def __init__(self, job, tmp: tempfile.TemporaryDirectory):
        self.job, self._tmp = job, tmp

    def result(self):
        """Wait for the worker: the core.resampling.Resampling, or None when it failed (or a
        result() was taken already)."""
        import scipy.sparse as sp

        from .resampling import Resampling

        if self._tmp is None:
            return None
        try:
            try:
                code = self.job.wait()
            except BaseException:  # a cancel meanwhile: the worker is stopped too
                self.job.kill()
                raise
            out = Path(self._tmp.name) / "out.npz"
            if code != 0 or not out.is_file():
                return None
            with np.load(out) as z:
                op = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=tuple(int(x) for x in z["shape"]))
                return Resampling(op, z["faces"])
        finally:
            self._tmp.cleanup()
            self._tmp = None


def start(mesh, n_vertices: int) -> bool:
    """Start the decimation of weld_mesh(mesh) to n_vertices in an idle warm worker (none
    above: nothing started); True when started or running already."""
    from . import warm_workers
    from .laplacian import mesh_key

    key = (mesh_key(mesh), int(n_vertices))
    with _lock:
        if key in _started:
            return True
    w = warm_workers.take()
    if w is None:
        return False
    tmp = tempfile.TemporaryDirectory(prefix="shapecoll_decimate_")
    inputs = str(Path(tmp.name) / "in.npz")
    np.savez(inputs, vertices=np.asarray(mesh.vertices, float), faces=np.asarray(mesh.faces, np.int64),
             n=np.array(int(n_vertices)))
    job = w.submit({"do": "decimate", "inputs": inputs, "outputs": str(Path(tmp.name) / "out.npz")})
    with _lock:
        _started[key] = Decimation(job, tmp)
    return True


def claim(mesh, n_vertices: int) -> Decimation | None:
    """The decimation `start` started for this mesh (content) and size, no longer listed; None
    when there is none."""
    from .laplacian import mesh_key

    with _lock:
        return _started.pop((mesh_key(mesh), int(n_vertices)), None)


def forget() -> None:
    """Wait for and drop every decimation started and not claimed (a run that failed or
    matched without proxies), so their workers go back to the idle ones."""
    with _lock:
        left = list(_started.values())
        _started.clear()
    for d in left:
        d.result()


def decimate_files(inputs: str, outputs: str) -> None:
    """In a worker process: decimated(weld_mesh(Mesh(vertices, faces)), n) of `inputs`, its
    operator's arrays and faces written to `outputs` (renamed into place)."""
    from .laplacian import weld_mesh
    from .mesh import Mesh
    from .resampling import decimated

    with np.load(inputs) as z:
        mesh, n = Mesh(z["vertices"], z["faces"], name="proxy decimation"), int(z["n"])
    w = weld_mesh(mesh)
    rs = decimated(w.vertices, w.faces, n)
    op = rs.operator.tocsr()
    np.savez(outputs + ".tmp.npz", data=op.data, indices=op.indices, indptr=op.indptr, shape=np.array(op.shape),
             faces=rs.faces)
    os.replace(outputs + ".tmp.npz", outputs)
