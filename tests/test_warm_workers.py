"""core.warm_workers: workers started ahead give what this process computes, bit for bit, and
whatever they cannot do is done here."""
import dataclasses
import time

import numpy as np
import pytest

import synthetic_shapes
from core import operator_pool, warm_workers
from core.laplacian import SpectralCache, spectral_basis
from core.mesh import Mesh
from core.procrustes import procrustes_match


def meshes(n: int) -> list[Mesh]:
    base = synthetic_shapes.blob(3)
    rng = np.random.default_rng(0)
    return [Mesh(base.vertices * rng.uniform(0.7, 1.4, 3), base.faces, name=f"blob{i}") for i in range(n)]


def same_operator(a, b) -> bool:
    return ((a.stiffness != b.stiffness).nnz == 0 and np.array_equal(a.mass, b.mass) and a.kind == b.kind
            and np.array_equal(a.weld, b.weld) and a.n_components == b.n_components and a.scale == b.scale)


def same_result(a, b) -> bool:
    """Two ProcrustesResults equal in every field but the timings."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name != "timings_s" and not (np.array_equal(x, y, equal_nan=True) if isinstance(x, (np.ndarray, float))
                                          else x == y):
            return False
    return True


def embedding_pair(seed: int = 3):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(5, 10))
    Q = np.linalg.qr(rng.normal(size=(5, 5)))[0] @ P[:, rng.permutation(10)] + 0.02 * rng.normal(size=(5, 10))
    return P, Q


@pytest.fixture
def warm(monkeypatch):
    monkeypatch.setenv("SHAPECOLL_WORKERS", "2")
    yield warm_workers
    warm_workers.stop()


def test_warm_workers_build_and_certify_what_is_built_here(warm, monkeypatch):
    assert warm.start(solver=True) == 2 and warm.idle_count() == 1 and warm.idle_count(solver=True) == 1
    assert all(w.answer(120) == "ready" for w in warm._idle)  # imports done (a loaded machine takes seconds)
    ms = meshes(5)
    jobs, here = [], []
    real = warm_workers.WarmWorker.submit
    monkeypatch.setattr(warm_workers.WarmWorker, "submit", lambda w, job: jobs.append(job) or real(w, job))
    build = operator_pool.laplace_operator  # this process slower than the worker: the worker claims more
    monkeypatch.setattr(operator_pool, "laplace_operator",
                        lambda m, kind: here.append(m.name) or time.sleep(0.5) or build(m, kind=kind))
    ops = operator_pool.build_operators(ms, "point_cloud", workers=2)
    monkeypatch.setattr(operator_pool, "laplace_operator", build)
    assert [j["do"] for j in jobs] == ["operators"] and jobs[0]["order"] == [4, 3, 2, 1, 0]
    assert here[0] == "blob0" and 1 <= len(here) < 5  # this process from the first, the worker from the last
    assert all(same_operator(a, build(m, kind="point_cloud")) for a, m in zip(ops, ms))
    assert warm.idle_count() == 1  # back among the idle ones
    # BasisPrefetch takes the same worker (not the solver's): the basis built here, bit for bit
    cache = SpectralCache("point_cloud")
    job = operator_pool.BasisPrefetch.start(ms[1], "point_cloud", 12)
    assert type(job.proc).__name__ == "WarmJob" and job.proc.worker.solver is False and warm.idle_count() == 0
    assert warm.take() is None and warm.idle_count(solver=True) == 1  # the solver's is kept for the certificate
    assert job.into(cache)
    here = spectral_basis(operator_pool.laplace_operator(ms[1], kind="point_cloud"), 12)
    got = cache.basis(ms[1], 12)
    assert np.array_equal(got.eigenvectors, here.eigenvectors) and np.array_equal(got.eigenvalues, here.eigenvalues)
    # the certificate in the worker that imported cvxpy: procrustes_match's result in every field
    P, Q = embedding_pair()
    cert = warm.certificate(P, Q)
    assert np.isfinite(cert.lower_bound) and same_result(cert, procrustes_match(P, Q, certify=True))
    procs = [w.proc for w in warm._idle]
    assert warm.idle_count() == 1 and warm.idle_count(solver=True) == 1 and len(procs) == 2
    warm.stop()
    assert warm.idle_count() == warm.idle_count(solver=True) == 0 and all(p.poll() is not None for p in procs)


def test_what_no_worker_can_do_is_done_here(warm, monkeypatch):
    """A worker that died: the certificate is computed here (the same result) and the worker
    is dropped; a cancelled job ends its worker; a basis thread gives the cache's basis; on a
    loaded machine or with SHAPECOLL_WORKERS=1 nothing starts."""
    P, Q = embedding_pair(4)
    assert warm.start(n=1, solver=True) == 2
    solver = [w for w in warm._idle if w.solver][0]
    solver.proc.kill()
    solver.proc.wait()
    assert warm.take(solver=True) is None and warm.idle_count() == 1
    assert same_result(warm.certificate(P, Q), procrustes_match(P, Q, certify=True))
    m = meshes(1)[0]
    job = operator_pool.BasisPrefetch.start(m, "mesh", 4)
    assert type(job.proc).__name__ == "WarmJob"
    job.cancel()
    assert job.proc.worker.proc.poll() is not None and warm.idle_count() == 0
    cache = SpectralCache("mesh")
    assert operator_pool.BasisThread(m, cache, 6).into(cache) and cache.has_basis(m, 6)
    here = spectral_basis(operator_pool.laplace_operator(m, kind="mesh"), 6)
    assert np.array_equal(cache.basis(m, 6).eigenvectors, here.eigenvectors)
    monkeypatch.setenv("SHAPECOLL_WORKERS", "1")
    assert warm.start() == 0
    monkeypatch.setenv("SHAPECOLL_WORKERS", "2")
    monkeypatch.setenv("SHAPECOLL_WARM_WORKERS", "0")
    assert warm.start() == 0 and warm.take() is None
    monkeypatch.delenv("SHAPECOLL_WARM_WORKERS")
    monkeypatch.delenv("SHAPECOLL_WORKERS")
    monkeypatch.setattr(operator_pool, "core_free", lambda: False)
    assert warm.start() == 0 and warm.take() is None


def test_a_proxy_decimated_in_a_warm_worker_is_the_one_decimated_here(warm):
    """core.proxy_prefetch: collection_proxy takes the decimation started in a warm worker
    (the same proxy bit for bit) and the worker goes back to the idle ones; one started and
    never claimed is dropped by forget(); a worker that died only means the decimation is
    done here."""
    from core import proxy, proxy_prefetch
    from core.collection import Collection

    col = Collection(meshes(3), [], name="blobs")
    here = proxy.collection_proxy(col, 300, above=0)
    assert warm.start(n=1, solver=False) == 1
    assert proxy_prefetch.start(col.shapes[0], 300) and warm.idle_count() == 0
    assert proxy_prefetch.start(col.shapes[0], 300)  # running already: not started twice
    got = proxy.collection_proxy(col, 300, above=0)
    assert proxy_prefetch.claim(col.shapes[0], 300) is None and warm.idle_count() == 1
    assert np.array_equal(got.vertices, here.vertices) and len(np.unique(got.vertices)) == 300
    assert all(np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
               for a, b in zip(got.collection.shapes, here.collection.shapes))
    assert proxy_prefetch.start(col.shapes[1], 300)
    proxy_prefetch.forget()
    assert warm.idle_count() == 1 and proxy_prefetch.claim(col.shapes[1], 300) is None
    assert proxy_prefetch.start(col.shapes[0], 300)
    worker = proxy_prefetch._started[next(iter(proxy_prefetch._started))].job.worker
    worker.proc.kill()
    worker.proc.wait()
    got = proxy.collection_proxy(col, 300, above=0)
    assert np.array_equal(got.vertices, here.vertices) and warm.idle_count() == 0
    assert not proxy_prefetch.start(col.shapes[0], 300)  # no idle worker: nothing started


def test_operators_a_warm_worker_claimed_and_did_not_write_are_built_here(warm, monkeypatch):
    """A warm worker that dies in a shared build (build_operators, claims): what it claimed and
    did not write is built here, the same operators."""
    assert warm.start(n=1, solver=False) == 1
    real_submit, real_claim = warm_workers.WarmWorker.submit, operator_pool.claim

    def submit_then_die(w, job):
        out = real_submit(w, job)
        w.proc.kill()
        return out

    monkeypatch.setattr(warm_workers.WarmWorker, "submit", submit_then_die)
    # the last mesh taken by the worker before it died (as this process sees it)
    monkeypatch.setattr(operator_pool, "claim", lambda folder, i: i != 3 and real_claim(folder, i))
    ms = meshes(4)
    ops = operator_pool.build_operators(ms, "point_cloud", workers=2)
    assert all(same_operator(a, operator_pool.laplace_operator(m, kind="point_cloud")) for a, m in zip(ops, ms))
    assert warm.idle_count() == 0  # the dead worker is dropped


def test_a_certificate_job_runs_later_and_can_be_cancelled(warm):
    """certificate_job: the worker taken but given nothing until start(); result() is
    procrustes_match's bit for bit with its seconds; cancel() before start gives the worker
    back, after start ends it."""
    P, Q = embedding_pair(5)
    assert warm.start(n=0, solver=True) == 1
    job = warm.certificate_job(P, Q)
    assert job is not None and warm.idle_count(solver=True) == 0 and warm.certificate_job(P, Q) is None
    job.cancel()  # not started: back among the idle ones
    assert warm.idle_count(solver=True) == 1
    job = warm.certificate_job(P, Q).start()
    assert same_result(job.result(), procrustes_match(P, Q, certify=True)) and job.seconds > 0
    assert warm.idle_count(solver=True) == 1
    job = warm.certificate_job(P, Q).start()
    worker = job._worker
    job.cancel()
    assert worker.proc.poll() is not None and warm.idle_count(solver=True) == 0
