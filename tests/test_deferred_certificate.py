"""core.pipeline builds the dense map beside the matching's certificate (core.matching's
defer_certificate, the certificate in its warm worker, core.warm_workers): the same results bit
for bit as the map built after the certificate, and built again when the certificate changes
the matching it was built on."""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from conftest import require_data  # noqa: E402
from core import dense_base, matching, pipeline, proxy, warm_workers  # noqa: E402
from core.alignment import result_for  # noqa: E402
from core.collection import Collection, read_collection  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.settings import MethodSettings  # noqa: E402

REAL_CORRESPOND = pipeline.correspond
N_SHAPES = 4  # poses per side: enough for a determined matching, a dense map in seconds


@pytest.fixture(scope="module")
def cat_lion():
    d = require_data("sumner_cat_lion")
    A, B = read_collection(d / "cat-poses"), read_collection(d / "lion-poses")
    return tuple(Collection(c.shapes[:N_SHAPES], c.intra_maps[:N_SHAPES], name=c.name) for c in (A, B))


@pytest.fixture
def warm(monkeypatch):
    """Warm workers up (the certificate's among them); cat/lion matched on small proxies, so
    that core.proxy's wrapping of the deferred certificate is on the path too."""
    monkeypatch.setenv("SHAPECOLL_WORKERS", "2")
    monkeypatch.setattr(proxy, "PROXY_ABOVE", 0)
    monkeypatch.setattr(proxy, "PROXY_VERTICES", 1500)
    monkeypatch.setattr(dense_base, "MAX_CANDIDATES", 1)  # one map per run (searches_base: pair_distances read)
    assert warm_workers.start(n=1, solver=True) == 2
    yield warm_workers
    warm_workers.stop()


def run(A, B, monkeypatch, defer: bool):
    """run_pipeline(A, B) with a fresh cache, with (defer) or without the dense map beside the
    certificate; (result, [matches each dense map was built on])."""
    built = []
    real_correspond, real_match = REAL_CORRESPOND, proxy.match_with_proxies

    def correspond(A_, B_, m, *a, **k):
        built.append(list(m.matches))
        return real_correspond(A_, B_, m, *a, **k)

    monkeypatch.setattr(pipeline, "correspond", correspond)
    monkeypatch.setattr(pipeline, "match_with_proxies",
                        lambda *a, **k: real_match(*a, **{**k, "defer_certificate": defer}))
    res = pipeline.run_pipeline(A, B, MethodSettings(), cache=SpectralCache())
    assert warm_workers.idle_count(solver=True) == 1  # the certificate's worker back among the idle ones
    return res, built


def without_times(x):
    if isinstance(x, dict):
        return {k: without_times(v) for k, v in x.items() if k not in ("timings_s", "certificate_s")}
    if isinstance(x, list):
        return [without_times(v) for v in x]
    return x


def assert_same_results(a, b, extra_note: str | None = None):
    ja, jb = without_times(a.to_json()), without_times(b.to_json())
    if extra_note is not None:
        assert extra_note in ja["match"]["notes"]
        ja["match"]["notes"].remove(extra_note)
    assert ja == jb
    for x, y in ((a.base_map, b.base_map), (a.correspondence, b.correspondence)):
        for f in ("triangles", "barycentric", "vertex", "C"):
            if hasattr(x, f):
                assert np.array_equal(getattr(x, f), getattr(y, f)), f
    assert a.match.relaxation_lower_bound == b.match.relaxation_lower_bound and np.isfinite(
        a.match.relaxation_lower_bound)
    assert a.timings_s["certificate"] > 0


REBUILT = ("certificate (PM-SDP): it changed the matching the dense map was being built on beside it; the map "
           "was built again on the certified one")


def test_the_map_beside_the_certificate_is_the_map_after_it(cat_lion, warm, monkeypatch):
    A, B = cat_lion
    spec, built_spec = run(A, B, monkeypatch, defer=True)
    plain, built_plain = run(A, B, monkeypatch, defer=False)
    assert len(built_plain) == 1 and len(built_spec) == 1  # the certificate left the matching as it was
    assert spec.match.deferred is None and spec.match.matches == [(i, i) for i in range(N_SHAPES)]
    assert_same_results(spec, plain)


def test_a_certificate_that_changes_the_matching_rebuilds_the_map(cat_lion, warm, monkeypatch):
    """A certificate whose answer swaps two matched poses (a stand-in: the real one agrees on
    cat/lion): the map built beside it is dropped and built again on the certified matching,
    giving what the run without the map beside it gives (but for the note saying so)."""
    real = matching._certify

    def swapping(chosen, cert=None):
        real(chosen, cert)
        a = np.array(chosen.procrustes.assignment)
        a[[-1, -2]] = a[[-2, -1]]
        bound = chosen.procrustes.lower_bound
        chosen.procrustes = result_for(chosen.P, chosen.Q, a)
        chosen.procrustes.lower_bound = bound

    monkeypatch.setattr(matching, "_certify", swapping)
    A, B = cat_lion
    spec, built_spec = run(A, B, monkeypatch, defer=True)
    plain, built_plain = run(A, B, monkeypatch, defer=False)
    assert len(built_spec) == 2 and built_spec[0] != built_spec[1] and built_spec[1] == built_plain[0]
    assert spec.match.matches == plain.match.matches != [(i, i) for i in range(N_SHAPES)]
    assert_same_results(spec, plain, REBUILT)


def test_a_cancel_beside_the_certificate_stops_it(cat_lion, warm, monkeypatch):
    """progress raising Cancelled in the dense map (beside the certificate) ends the run and
    cancels the certificate (its worker ended, or idle again when it was done already)."""
    from core.errors import Cancelled
    from core.progress import MAP_STAGES

    solver = [w for w in warm._idle if w.solver][0]
    cancels = []
    real = matching.DeferredCertificate.cancel
    monkeypatch.setattr(matching.DeferredCertificate, "cancel", lambda self: cancels.append(self) or real(self))

    def progress(stage, fraction):
        if stage in MAP_STAGES:
            raise Cancelled("stop")

    A, B = cat_lion
    with pytest.raises(Cancelled):
        pipeline.run_pipeline(A, B, MethodSettings(), cache=SpectralCache(), progress=progress)
    assert len(cancels) == 1
    assert solver.proc.poll() is not None or warm.idle_count(solver=True) == 1
