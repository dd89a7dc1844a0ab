"""Dense correspondence after matching (core.correspondence, core.pipeline, core.cli_correspond).

Synthetic tests always run: a bumpy ellipsoid collection mapped to an isometric copy of
itself (rotated, vertices shuffled) must come back nearly exact. The cat/lion test needs
../shared/data and skips with a message when it is absent; heavier numbers are printed by
benchmarks/bench_correspondence.py.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import synthetic_shapes  # noqa: E402
from core.collection import Collection  # noqa: E402
from core.correspondence import correspond, map_between  # noqa: E402
from core.errors import ShapeCollError  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.mesh import Mesh  # noqa: E402
from core.settings import MethodSettings  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def icosphere(level: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere (vertices (n, 3), faces (m, 3)), 10 * 4^level + 2 vertices (tests/synthetic_shapes.py)."""
    m = synthetic_shapes.icosphere(level)
    return m.vertices, m.faces


def bumpy_shapes(n_shapes: int = 6, level: int = 3, seed: int = 0) -> list[np.ndarray]:
    """Vertices of n_shapes asymmetric bumpy ellipsoids sharing the icosphere's faces: three
    Gaussian bumps at fixed random directions, their heights varying from shape to shape."""
    v, _ = icosphere(level)
    rng = np.random.default_rng(seed)
    dirs = rng.standard_normal((3, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    base = v * np.array([1.0, 0.75, 0.55])
    out = []
    for s in range(n_shapes):
        h = np.array([0.35, 0.25, 0.18]) * (1 + 0.6 * rng.uniform(-1, 1, 3))
        r = np.ones(len(v))
        for d, hk, wk in zip(dirs, h, (0.25, 0.2, 0.15)):
            r += hk * np.exp(-np.sum((v - d) ** 2, 1) / wk)
        out.append(base * r[:, None])
    return out


def isometric_pair(n_shapes: int = 6, level: int = 3, seed: int = 0):
    """(A, B, perm): B's shapes are A's rotated with shuffled vertices; perm[b] = A vertex of B vertex b."""
    _, faces = icosphere(level)
    va = bumpy_shapes(n_shapes, level, seed)
    rng = np.random.default_rng(seed + 1)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    perm = rng.permutation(len(va[0]))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    A = Collection([Mesh(v, faces, name=f"A{i}") for i, v in enumerate(va)], name="synthA")
    B = Collection([Mesh((v @ Q.T)[perm] + 0.3, inv[faces], name=f"B{i}") for i, v in enumerate(va)], name="synthB")
    return A, B, perm


def oracle_match(A, B, settings, cache, base=(0, 0), matches=None):
    """A MatchResult-like object with the true matches (no matching run): what correspond needs."""
    from core.shape_difference import shape_differences

    matches = matches or [(i, i) for i in range(min(len(A), len(B)))]
    return SimpleNamespace(matches=matches, base_pair=base, pair_distances=[0.0] * len(matches),
                           differences_a=shape_differences(A, base[0], settings, cache),
                           differences_b=shape_differences(B, base[1], settings, cache), settings={})


def relative_error(mesh_A: Mesh, pm, true_vertex) -> np.ndarray:
    """Euclidean error on A / sqrt(area) (a lower bound of the geodesic error)."""
    return np.linalg.norm(pm.points(mesh_A) - mesh_A.vertices[true_vertex], axis=1) / np.sqrt(mesh_A.total_area())


@pytest.fixture(scope="module")
def synth():
    A, B, perm = isometric_pair()
    settings = MethodSettings(k1=30)
    cache = SpectralCache()
    return A, B, perm, settings, cache, oracle_match(A, B, settings, cache)


def test_isometric_copy_comes_back_nearly_exact(synth):
    A, B, perm, settings, cache, match = synth
    res = correspond(A, B, match, settings, cache=cache)
    err = relative_error(A.shapes[0], res.base_map, perm)
    assert res.base_map.n == B.shapes[0].n_vertices
    np.testing.assert_allclose(res.base_map.barycentric.sum(1), 1.0, atol=1e-12)
    assert np.median(err) < 0.01 and err.mean() < 0.02, (err.mean(), np.median(err))
    assert np.mean(res.base_map.vertex == perm) > 0.9
    # C maps the constant function to the constant function
    assert abs(res.C[0, 0]) > 0.9
    assert set(res.timings_s) >= {"intermap_solve", "icp", "zoomout", "pointmap", "total"}
    assert "conformal" in res.distortion and "area" in res.distortion


def test_nearest_baseline_and_pairs_all(synth):
    A, B, perm, settings, cache, match = synth
    res = correspond(A, B, match, settings, cache=cache, method="nearest", pairs="all")
    assert len(res.maps) == len(match.matches)
    assert [(m.source_index, m.target_index) for m in res.maps][0] == (0, 0)
    for pm in res.maps:
        err = relative_error(A.shapes[pm.source_index], pm, perm)
        assert np.median(err) < 0.02
    # a nearest-neighbour map lands on vertices: one barycentric weight is 1
    assert np.allclose(res.base_map.barycentric.max(1), 1.0)


def test_function_transfer_correlates(synth):
    A, B, perm, settings, cache, match = synth
    res = correspond(A, B, match, settings, cache=cache)
    f = np.sin(3 * A.shapes[0].vertices[:, 0]) + A.shapes[0].vertices[:, 1] ** 2  # smooth on A
    pulled = res.base_map.pull_back(A.shapes[0], f)
    truth = f[perm]
    assert np.corrcoef(pulled, truth)[0, 1] > 0.99


def test_map_between_composes_with_intra_maps():
    """Non-identity intra-maps on A: the composed map lands on shape i's own triangles."""
    A, B, perm = isometric_pair(n_shapes=4, level=2, seed=3)
    # re-order shape 2 of A's vertices and give its intra-map (vertex of shape 0 per vertex)
    rng = np.random.default_rng(7)
    p2 = rng.permutation(A.shapes[2].n_vertices)
    inv2 = np.empty_like(p2)
    inv2[p2] = np.arange(len(p2))
    s2 = Mesh(A.shapes[2].vertices[p2], inv2[A.shapes[2].faces], name="A2_shuffled")
    A2 = Collection([A.shapes[0], A.shapes[1], s2, A.shapes[3]], [None, None, p2, None], name="synthA_maps")
    settings = MethodSettings(k1=25)
    cache = SpectralCache()
    match = oracle_match(A2, B, settings, cache)
    res = correspond(A2, B, match, settings, cache=cache)
    pm = map_between(A2, B, res, 2, 3)
    assert (pm.source_index, pm.target_index) == (2, 3)
    # truth: B vertex b -> A vertex perm[b] on shape 0 = vertex inv2[perm[b]] of shape 2
    err = relative_error(s2, pm, inv2[perm])
    assert np.median(err) < 0.02, np.median(err)
    with pytest.raises(ShapeCollError):
        map_between(A2, B, res, 9, 0)


def test_bad_matches_raise_clear_errors(synth):
    A, B, perm, settings, cache, match = synth
    with pytest.raises(ShapeCollError, match="no matching result"):
        correspond(A, B, None, settings, cache=cache)
    with pytest.raises(ShapeCollError, match="no matched pairs"):
        correspond(A, B, SimpleNamespace(**{**vars(match), "matches": []}), settings, cache=cache)
    with pytest.raises(ShapeCollError, match="out of range"):
        correspond(A, B, SimpleNamespace(**{**vars(match), "base_pair": (40, 0)}), settings, cache=cache)
    bad = [x.copy() for x in match.differences_a.area]
    bad[1][0, 0] = np.nan
    da = SimpleNamespace(**{**vars(match.differences_a), "area": bad})
    with pytest.raises(ShapeCollError, match="non-finite"):
        correspond(A, B, SimpleNamespace(**{**vars(match), "differences_a": da}), settings, cache=cache)


def test_ground_truth_of_wrong_length_is_rejected(tmp_path):
    from core.cli_correspond import read_ground_truth

    p = tmp_path / "gt.txt"
    np.savetxt(p, np.arange(10), fmt="%d")
    with pytest.raises(ShapeCollError, match="10 entries"):
        read_ground_truth(str(p), 12, 100)
    with pytest.raises(ShapeCollError, match="out of range"):
        read_ground_truth(str(p), 10, 5)
    b, a = read_ground_truth(str(p), 10, 100)
    assert np.array_equal(a, np.arange(10))


def test_cli_match_correspond_and_evaluate(tmp_path):
    """match --correspond writes p2p npz files the reference scorer reads; evaluate scores them."""
    from core.mesh import write_obj

    A, B, perm = isometric_pair(n_shapes=5, level=3, seed=0)
    for col, d in ((A, tmp_path / "A"), (B, tmp_path / "B")):
        d.mkdir()
        for i, s in enumerate(col.shapes):
            write_obj(d / f"s{i:02d}.obj", s)
    gt = tmp_path / "gt.txt"
    np.savetxt(gt, perm, fmt="%d")
    out = tmp_path / "out"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-m", "core", "match", str(tmp_path / "A"), str(tmp_path / "B"),
                        "-o", str(out), "--correspond", "--pairs", "all"],
                       cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    payload = json.loads((out / "result.json").read_text())
    corr = payload["correspondence"]
    assert "conformal" in corr["distortion"] and "area" in corr["distortion"]
    files = corr["files"]
    assert len(files) == len(payload["matches"])
    for name in files:
        d = np.load(out / name)
        assert set(d.files) == {"triangles", "barycentric", "vertex"}
        assert d["triangles"].shape == (B.shapes[0].n_vertices,)
    i, j = corr["base_pair"]
    a_mesh = tmp_path / "A" / f"s{i:02d}.obj"
    scorer = REPO.parent / "shared" / "tools" / "score_p2p.py"
    if scorer.exists() and payload["matches"] == [[k, k] for k in range(5)]:
        s = subprocess.run([sys.executable, str(scorer), str(a_mesh), str(out / f"p2p_B{j}_A{i}.npz"), str(gt)],
                           capture_output=True, text=True, timeout=120)
        mean = float(s.stdout.split()[0])
        assert mean < 0.02, s.stdout
    png = tmp_path / "curves.png"
    e = subprocess.run([sys.executable, "-m", "core", "evaluate", str(a_mesh), str(out / f"p2p_B{j}_A{i}.npz"),
                        str(gt), "-o", str(png), "--euclidean"], cwd=REPO, env=env, capture_output=True,
                       text=True, timeout=300)
    assert e.returncode == 0, e.stderr[-2000:]
    assert png.exists() and png.stat().st_size > 1000
    # a ground truth of the wrong length: one clear line, exit status 2
    bad = tmp_path / "bad.txt"
    np.savetxt(bad, perm[:-3], fmt="%d")
    e = subprocess.run([sys.executable, "-m", "core", "evaluate", str(a_mesh), str(out / f"p2p_B{j}_A{i}.npz"),
                        str(bad)], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert e.returncode == 2 and "entries" in e.stderr


def test_cat_lion_deblurred_beats_nearest_and_regularizer_helps():
    """Real data (oracle matches, base pair 0): the deblurred map beats spectral nearest
    neighbours, and the full analogy energy (guides off) beats the same pipeline without the
    regularizer."""
    from conftest import require_data
    from core.collection import read_collection
    from core.metrics import euclidean_error

    d = require_data("sumner_cat_lion")
    A, B = read_collection(d / "cat-poses"), read_collection(d / "lion-poses")
    gt = np.loadtxt(d / "lion2cat_pyfm.txt", dtype=np.int64)
    settings = MethodSettings()
    cache = SpectralCache()
    match = oracle_match(A, B, settings, cache)
    mA = A.shapes[0]
    out = {}
    for name, kw in (("nearest", dict(method="nearest")), ("deblurred", {}),
                     ("analogy", dict(guides="off")), ("no_regularizer", dict(regularizer=False, guides="off"))):
        pm = correspond(A, B, match, settings, cache=cache, **kw).base_map
        out[name] = euclidean_error(mA, pm.triangles, pm.barycentric, gt).mean()
    assert out["deblurred"] < out["nearest"], out
    assert out["analogy"] < out["no_regularizer"], out
    assert out["deblurred"] < 0.05, out


def test_ict_faces_map_is_accurate():
    """Real data: two ICT identities x 10 expressions (B shuffled), oracle matches. The
    deblurred map's mean Euclidean error (a lower bound of the geodesic one, which the
    benchmark reports; score_p2p.py's number) meets issue 12's 0.0095 of sqrt(area):
    measured 0.0072 with the matched poses' displacements (core.pose_displacement), 0.0110
    without."""
    import ict
    from core.metrics import euclidean_error

    A, B, perm = ict.ict_face_collections(n_expressions=10, seed=0)
    settings = MethodSettings()
    cache = SpectralCache()
    match = oracle_match(A, B, settings, cache, base=(3, 3))
    res = correspond(A, B, match, settings, cache=cache)
    pm = res.base_map
    e = euclidean_error(A.shapes[3], pm.triangles, pm.barycentric, perm)
    assert e.mean() <= 0.0095, e.mean()
    f = np.sin(0.3 * A.shapes[3].vertices[:, 0]) + 0.01 * A.shapes[3].vertices[:, 1] ** 2
    assert np.corrcoef(pm.pull_back(A.shapes[3], f), f[perm])[0, 1] > 0.99
