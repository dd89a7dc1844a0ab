"""core.proxy: matching large collections on decimated proxies, the dense map on the full meshes."""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from conftest import require_data  # noqa: E402
from core import proxy  # noqa: E402
from core.collection import Collection, read_collection  # noqa: E402
from core.correspondence import correspond  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.metrics import euclidean_error  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from core.shape_difference import shape_differences  # noqa: E402

PROXY = 2500  # cat 7207 / lion 5000 vertices -> 2500: well below the default's 6000 of 30K


@pytest.fixture(scope="module")
def cat_lion():
    d = require_data("sumner_cat_lion")
    gt = np.loadtxt(d / "lion2cat_pyfm.txt", dtype=np.int64)
    return read_collection(d / "cat-poses"), read_collection(d / "lion-poses"), gt


def test_proxy_is_a_subset_of_the_vertices_shared_by_every_shape(cat_lion):
    A, _, _ = cat_lion
    assert proxy.collection_proxy(A) is None  # 7207 welded vertices: below PROXY_ABOVE, matched as it is
    p = proxy.collection_proxy(A, PROXY, above=0)
    assert len(p.collection) == len(A) and len(np.unique(p.vertices)) == PROXY
    for s, ps in zip(A.shapes, p.collection.shapes):
        assert np.array_equal(ps.vertices, s.vertices[p.vertices])  # kept vertices, unmoved
        assert np.array_equal(ps.faces, p.collection.shapes[0].faces)
    assert len(np.unique(p.collection.shapes[0].faces)) == PROXY
    # shapes with their own faces (other topologies) are not proxied
    s1 = A.shapes[1]
    other = Collection([A.shapes[0], s1.__class__(s1.vertices, s1.faces[::-1])], [None, np.arange(s1.n_vertices)])
    assert proxy.collection_proxy(other, PROXY, above=0) is None


def test_cat_lion_matched_on_proxies_mapped_on_the_full_meshes(cat_lion, monkeypatch):
    """Proxies of 2500 vertices: every pose matched, shape differences lifted to the full base
    shapes close to the full meshes' own, and the analogy map from them as good as from the full
    matching (lion -> cat 0.0213 measured, guided 0.0202; full matching 0.0244 / 0.0222)."""
    A, B, gt = cat_lion
    monkeypatch.setattr(proxy, "PROXY_VERTICES", PROXY)
    monkeypatch.setattr(proxy, "PROXY_ABOVE", 0)
    settings, cache = MethodSettings(), SpectralCache()
    m = proxy.match_with_proxies(A, B, settings, cache=cache)
    assert m.matches == [(i, i) for i in range(10)]
    assert any("proxies" in n for n in m.notes)
    t = m.timings_s
    assert t["proxy"] > 0 and t["shape_differences"] >= t["proxy"] + t["laplacians"] + t["eigenbases"] - 1e-6
    assert t["total"] == pytest.approx(t["shape_differences"] + t["alignment"] + t["certificate"])
    for col, d in ((A, m.differences_a), (B, m.differences_b)):
        assert d.basis.operator.weld.shape[0] == col.shapes[d.base].n_vertices  # the full base shape's basis
        full = shape_differences(col, d.base, settings, cache)
        k = 20
        err = max(np.linalg.norm(full.conformal[i][:k, :k] - d.conformal[i][:k, :k]) /
                  np.linalg.norm(full.conformal[i][:k, :k]) for i in range(len(col)) if i != d.base)
        assert err < 0.4, (col.name, err)  # measured 0.26 (cat), 0.14 (lion)
        assert np.array_equal(d.area[d.base], np.eye(d.basis.k))
    # the analogy map (guides off) is the one that reads the lifted differences
    pm = correspond(A, B, m, settings, cache=cache, guides="off").base_map
    err = euclidean_error(A.shapes[m.base_pair[0]], pm.triangles, pm.barycentric, gt).mean()
    assert err < 0.0225, err
    # a match-only run (python -m core match) keeps the proxies' differences: same matching
    m2 = proxy.match_with_proxies(A, B, settings, cache=cache, lift=False)
    assert m2.matches == m.matches and m2.base_pair == m.base_pair
    assert m2.differences_a.basis.operator.weld.shape[0] == PROXY
