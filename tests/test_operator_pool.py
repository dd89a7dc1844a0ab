"""core.operator_pool: Laplace operators built in worker processes are the ones built here."""
import numpy as np
import pytest

import synthetic_shapes
from core import operator_pool
from core.errors import MeshError
from core.laplacian import SpectralCache
from core.mesh import Mesh


def meshes(n: int = 5) -> list[Mesh]:
    base = synthetic_shapes.blob(3)
    rng = np.random.default_rng(0)
    return [Mesh(base.vertices * rng.uniform(0.7, 1.4, 3), base.faces, name=f"blob{i}") for i in range(n)]


def same(a, b) -> bool:
    return ((a.stiffness != b.stiffness).nnz == 0 and np.array_equal(a.mass, b.mass) and a.kind == b.kind
            and np.array_equal(a.weld, b.weld) and a.n_components == b.n_components and a.scale == b.scale
            and np.array_equal(a.welded.faces, b.welded.faces))


def test_workers_build_the_same_operators(monkeypatch):
    ms = meshes()
    monkeypatch.setattr(operator_pool, "PARALLEL_MIN_SECONDS", 0.0)  # share even this little work
    started = []
    real = operator_pool._start_worker
    monkeypatch.setattr(operator_pool, "_start_worker", lambda *a: started.append(1) or real(*a))
    for kind in ("mesh", "point_cloud"):
        par = operator_pool.build_operators(ms, kind, workers=3)
        ser = [operator_pool.laplace_operator(m, kind=kind) for m in ms]
        assert all(same(a, b) for a, b in zip(par, ser)), kind
    assert len(started) == 4  # two workers per call really ran
    # through the cache: cached ones are not rebuilt, order kept
    cache = SpectralCache("mesh")
    first = cache.operator(ms[2])
    ops = cache.operators(ms + [ms[2]])
    assert ops[2] is first and ops[-1] is first and cache.stats["laplacian_n"] == len(ms)


def test_a_failing_worker_share_is_built_here_with_its_own_error(monkeypatch):
    ms = meshes(4)
    bad = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), name="flat one")
    monkeypatch.setattr(operator_pool, "PARALLEL_MIN_SECONDS", 0.0)
    with pytest.raises(MeshError, match="flat one"):
        operator_pool.build_operators(ms + [bad], "mesh", workers=2)  # the worker with it fails first
    # no usable interpreter for workers: everything is built here
    monkeypatch.setattr(operator_pool.sys, "executable", "/nonexistent/blender")
    ops = operator_pool.build_operators(ms, "mesh", workers=4)
    assert all(same(a, operator_pool.laplace_operator(m, kind="mesh")) for a, m in zip(ops, ms))


def test_worker_count_from_the_environment(monkeypatch):
    monkeypatch.setenv("SHAPECOLL_WORKERS", "1")
    assert operator_pool.worker_count() == 1
    monkeypatch.setenv("SHAPECOLL_WORKERS", "3")
    assert operator_pool.worker_count() == 3
    monkeypatch.delenv("SHAPECOLL_WORKERS")
    assert 1 <= operator_pool.worker_count() <= operator_pool.MAX_WORKERS


def test_a_prefetched_basis_is_the_one_built_here(monkeypatch):
    """BasisPrefetch (core.proxy's second full base shape): the worker's operator and
    eigenpairs are the ones this process builds, bit for bit, and land in the cache; a worker
    that fails stores nothing; no usable interpreter: no worker."""
    from core.laplacian import spectral_basis

    monkeypatch.setenv("SHAPECOLL_WORKERS", "2")
    m = meshes(1)[0]
    cache = SpectralCache("point_cloud")
    job = operator_pool.BasisPrefetch.start(m, "point_cloud", 12)
    assert job is not None and not cache.has_basis(m, 12)
    assert job.into(cache) and cache.has_basis(m, 12) and cache.stats["eigenbasis_n"] == 0
    here = spectral_basis(operator_pool.laplace_operator(m, kind="point_cloud"), 12)
    got = cache.basis(m, 12)
    assert same(got.operator, here.operator) and cache.operator(m) is got.operator
    assert np.array_equal(got.eigenvalues, here.eigenvalues) and np.array_equal(got.eigenvectors, here.eigenvectors)
    bad = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), name="flat one")
    job = operator_pool.BasisPrefetch.start(bad, "mesh", 2)
    assert job is not None and not job.into(cache) and not cache.has_basis(bad, 1)
    job = operator_pool.BasisPrefetch.start(m, "mesh", 4)
    job.cancel()
    assert job.proc.poll() is not None and not job.folder.exists()
    monkeypatch.setattr(operator_pool.sys, "executable", "/nonexistent/blender")
    assert operator_pool.BasisPrefetch.start(m, "mesh", 4) is None


def test_shares_give_the_late_starting_workers_less():
    """split_shares: every job once, in order; a worker's share is smaller by about its
    start-up time (in operators), at least one job each."""
    for n, procs, per_op in ((23, 2, 0.2), (23, 4, 0.2), (4, 3, 0.001), (40, 3, 1.0)):
        sh = operator_pool.split_shares(list(range(n)), procs, per_op, startup=1.0)
        assert sum(sh, []) == list(range(n)) and len(sh) == procs and all(len(s) >= 1 for s in sh)
        if per_op >= 0.2:
            assert abs(len(sh[0]) * per_op - (1.0 + len(sh[1]) * per_op)) <= per_op * procs
    assert [len(s) for s in operator_pool.split_shares(list(range(23)), 2, 0.2, startup=1.0)] == [14, 9]


def test_a_directory_prefetch_stores_the_operators_built_here(tmp_path, monkeypatch):
    """DirectoryPrefetch (python -m core match's B side): the worker reads the directory as
    read_collection does (the same arrays, handed over by meshes()) and its operators are the
    ones built here, bit for bit, as is the eigenbasis asked for; a mesh it did
    not read (content changed) is not given one; above max_vertices it builds nothing."""
    from core.collection import read_collection
    from core.mesh import write_obj
    from core.spectral import spectral_basis

    monkeypatch.setenv("SHAPECOLL_WORKERS", "2")
    ms = meshes(3)
    for i, m in enumerate(ms):
        write_obj(tmp_path / f"s{i}.obj", m)
    col = read_collection(tmp_path)
    pre = operator_pool.DirectoryPrefetch.start(str(tmp_path), "auto", 10 ** 6, basis=(1, 6))
    assert pre is not None
    arrays = pre.meshes()
    assert len(arrays) == 3 and all(np.array_equal(v, m.vertices) and np.array_equal(f, m.faces)
                                    for (v, f), m in zip(arrays, col.shapes))
    again = read_collection(tmp_path, arrays=arrays)
    assert [m.name for m in again.shapes] == [m.name for m in col.shapes]
    cache = SpectralCache("auto")
    other = Mesh(col.shapes[0].vertices * 1.01, col.shapes[0].faces, name="changed")
    assert pre.into(cache, col.shapes[1:] + [other]) == 2
    assert cache.stats["laplacian_n"] == 2
    for m in col.shapes[1:]:
        assert same(cache.operator(m), operator_pool.laplace_operator(m, kind="auto"))
    assert cache.stats["laplacian_n"] == 2  # found in the cache, not rebuilt
    assert cache.has_basis(col.shapes[1], 6) and not cache.has_basis(col.shapes[2], 6)
    want = spectral_basis(operator_pool.laplace_operator(col.shapes[1], kind="auto"), 6)
    got = cache.basis(col.shapes[1], 6)
    assert np.array_equal(got.eigenvalues, want.eigenvalues) and np.array_equal(got.eigenvectors, want.eigenvectors)
    assert cache.stats["eigenbasis_n"] == 0
    small = operator_pool.DirectoryPrefetch.start(str(tmp_path), "auto", ms[0].n_vertices - 1)
    assert small.into(SpectralCache("auto"), col.shapes) == 0
    monkeypatch.setenv("SHAPECOLL_WORKERS", "1")
    assert operator_pool.DirectoryPrefetch.start(str(tmp_path), "auto", 10 ** 6) is None
