"""Matching two shape collections: synthetic collections (always run) and real data."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, require_data
from core.collection import Collection, read_collection
from core.errors import Cancelled
from core.laplacian import SpectralCache
from core.matching import match_collections
from core.mesh import Mesh, write_obj
from core.settings import MethodSettings
from core.shape_difference import shape_differences
from evaluation.datasets import write_collection_obj
from test_laplacian import icosphere

AXES = [(1.0, 1.0, 1.0), (1.8, 1.0, 1.0), (1.0, 1.7, 0.8), (1.3, 1.3, 0.6), (0.7, 1.5, 1.6), (2.2, 0.9, 1.2)]


def ellipsoids(warp: bool, seed: int | None = None, maps: bool = False) -> tuple[Collection, np.ndarray]:
    """A family of ellipsoids (shape i scaled by AXES[i]); warp: a different 'character'
    (bumpy sphere); seed: shuffle the vertex order; maps: every shape gets its own vertex
    order and an intra-map to shape 0. Returns (collection, perm: vertex of the plain
    sphere for each vertex of shape 0)."""
    v, f = icosphere(3)
    if warp:
        v = v * (1 + 0.12 * np.sin(3 * v[:, :1]) * np.cos(2 * v[:, 1:2]))
    perm = np.arange(len(v))
    if seed is not None:
        perm = np.random.default_rng(seed).permutation(len(v))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    shapes, imaps = [], []
    rng = np.random.default_rng(99)
    for i, a in enumerate(AXES):
        vi, fi = (v * a)[perm], inv[f]
        if maps and i > 0:
            p2 = rng.permutation(len(v))  # shape i's vertex j is shape 0's vertex p2[j]
            inv2 = np.empty_like(p2)
            inv2[p2] = np.arange(len(p2))
            vi, fi = vi[p2], inv2[fi]
            imaps.append(p2)
        else:
            imaps.append(None)
        shapes.append(Mesh(vi, fi, name=f"{'warp' if warp else 'plain'}{i}"))
    return Collection(shapes, imaps, name="warped" if warp else "plain"), perm


def accuracy(matches, truth=lambda a: a):
    return sum(truth(a) == b for a, b in matches)


@pytest.mark.parametrize("ip", ["conformal", "area", "auto"])
def test_synthetic_ellipsoids_all_bases(ip):
    A, _ = ellipsoids(False)
    B, _ = ellipsoids(True, seed=3)
    cache = SpectralCache()
    st = MethodSettings(inner_product=ip, k1=20)
    for base in [(0, 0), (0, 4), (3, 1), (5, 2)]:
        r = match_collections(A, B, st, cache=cache, initial_base=base, certify=base == (0, 0))
        assert accuracy(r.matches) == len(AXES), (ip, base, r.matches)
        assert r.inner_product in ("conformal", "area", "extrinsic")
        if ip != "auto":
            assert r.inner_product == ip
    json.dumps(r.to_json())


def test_intra_maps_give_the_same_differences():
    A, _ = ellipsoids(False)
    Am, _ = ellipsoids(False, maps=True)
    st = MethodSettings(k1=15)
    d1 = shape_differences(A, 0, st, SpectralCache())
    d2 = shape_differences(Am, 0, st, SpectralCache())
    for i in range(len(AXES)):
        assert np.allclose(d1.area[i], d2.area[i], atol=1e-8)
        assert np.allclose(d1.conformal[i], d2.conformal[i], atol=1e-8)
    # base: identity-like; zero eigenvalue handled (conformal leading row/column zero)
    assert np.allclose(d1.area[0], np.eye(15))
    assert np.allclose(d1.conformal[0], np.diag([0.0] + [1.0] * 14))
    assert np.allclose(d1.conformal[3][0], 0) and np.allclose(d1.conformal[3][:, 0], 0, atol=1e-8)
    # the k2 -> inf limit is close to a large finite k2 for low-frequency behaviour
    d3 = shape_differences(A, 0, MethodSettings(k1=15, k2=120), SpectralCache())
    for i in range(1, len(AXES)):
        assert np.linalg.norm(d3.area[i] - d1.area[i]) < 0.1 * np.linalg.norm(d1.area[i])


def test_shapes_meshed_unlike_the_base_use_a_finite_k2():
    """A non-bijective intra-map (a shape remeshed on its own, nearest-vertex map) makes the
    k2 -> inf limit measure the remeshing, so such a shape gets k2 = k1 (core.shape_difference);
    bijections (shared or re-ordered triangulations) keep the limit."""
    from scipy.spatial import cKDTree

    from core.shape_difference import finite_k2

    st = MethodSettings(k1=15)
    assert finite_k2(np.array([2, 0, 1]), 3, st) is None
    assert finite_k2(np.array([2, 0, 0]), 3, st) == 15
    assert finite_k2(np.array([2, 0, 1, 1]), 3, st) == 15
    assert finite_k2(np.array([2, 0, 0]), 3, MethodSettings(k1=15, k2=30)) == 30
    v3, f3 = icosphere(3)
    v2, f2 = icosphere(2)
    near = cKDTree(v3).query(v2)[1]  # shape 1 (coarser) -> its nearest vertex of shape 0
    col = Collection([Mesh(v3, f3, name="fine"), Mesh(v2 * [1.6, 1.0, 0.8], f2, name="coarse"),
                      Mesh(v3 * [0.8, 1.3, 1.0], f3, name="fine2")], [None, near, None], name="mixed")
    cache = SpectralCache()
    d = shape_differences(col, 0, st, cache)
    fin = shape_differences(col, 0, MethodSettings(k1=15, k2=15), cache)
    assert np.allclose(d.area[1], fin.area[1]) and np.allclose(d.conformal[1], fin.conformal[1])
    assert not np.allclose(d.area[2], fin.area[2])  # shape 2 shares shape 0's mesh: the limit


def test_progress_and_cancel():
    A, _ = ellipsoids(False)
    B, _ = ellipsoids(True)
    seen = []

    def progress(stage, fraction):
        seen.append((stage, fraction))
        assert 0.0 <= fraction <= 1.0
        if stage.startswith("alignment"):
            raise Cancelled("user pressed Esc")

    with pytest.raises(Cancelled):
        match_collections(A, B, MethodSettings(k1=15), progress=progress)
    assert any(s.startswith("shape differences") for s, _ in seen)


def test_cli_match_writes_result(tmp_path):
    A, _ = ellipsoids(False)
    B, _ = ellipsoids(True, seed=5)
    write_collection_obj(A, tmp_path / "a")
    write_collection_obj(B, tmp_path / "b")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "core", "match", str(tmp_path / "a"), str(tmp_path / "b"),
                           "-o", str(out), "--inner-product", "auto", "--seed", "3"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "result.json").read_text())
    for key in ("matches", "base_pair", "alignment_error", "dimension", "inner_product",
                "relaxation_lower_bound", "optimality_gap", "timings_s"):
        assert key in res
    assert res["matches"] == [[i, i] for i in range(len(AXES))]
    assert "shape differences" in proc.stderr  # progress display
    # bad input: a clear one-line error naming the directory, exit status 2
    (tmp_path / "one").mkdir()
    write_obj(tmp_path / "one" / "x.obj", A.shapes[0])
    proc = subprocess.run([sys.executable, "-m", "core", "match", str(tmp_path / "one"), str(tmp_path / "b"),
                           "-o", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "one" in proc.stderr and "at least 2" in proc.stderr


# ---------------------------------------------------------------- real data

@pytest.fixture(scope="module")
def cat_lion():
    d = require_data("sumner_cat_lion")
    return read_collection(d / "cat-poses"), read_collection(d / "lion-poses"), SpectralCache()


def test_cat_lion_every_initial_base_pair(cat_lion):
    """cat-k <-> lion-k for all 10 poses, for each of the 100 initial base pairs.
    (Rounds use multi-start rounding; the SDP certificate is checked in the next test.)"""
    A, B, cache = cat_lion
    failures = []
    finals = set()
    for a in range(10):
        for b in range(10):
            r = match_collections(A, B, cache=cache, initial_base=(a, b), certify=False)
            if accuracy(r.matches) != 10:
                failures.append(((a, b), r.matches))
            finals.add(r.base_pair)
    assert not failures, failures
    assert all(a == b for a, b in finals), finals  # the final base pair is always a true pair


def test_cat_lion_certificate_and_subset(cat_lion):
    A, B, cache = cat_lion
    r = match_collections(A, B, cache=cache, initial_base=(3, 7))
    assert accuracy(r.matches) == 10
    assert np.isfinite(r.relaxation_lower_bound)
    scale = 2 * 10  # ||P||^2 + ||Q||^2 for unit-RMS embeddings of 10 points
    assert abs(r.optimality_gap) <= 1e-3 * scale, r.optimality_gap
    assert r.base_pair[0] == r.base_pair[1]
    js = r.to_json()
    json.dumps(js)
    # 3 lion poses removed (lion-03, -06, -09 by file order): the 7 remaining all matched right
    # (other drop sets measured: {0,4,7} and {5,6,9} 7/7, {1,2,3} only 4/7: see the report)
    keep = [0, 1, 3, 4, 6, 7, 9]
    Bs = Collection([B.shapes[i] for i in keep], name="lion7")
    r7 = match_collections(A, Bs, cache=cache, initial_base=(2, 5))
    assert len(r7.matches) == 7
    assert all(a == keep[b] for a, b in r7.matches), r7.matches
    assert len({a for a, _ in r7.matches}) == 7


def test_ict_faces_twenty_expressions():
    import ict

    A, B, perm = ict.ict_face_collections(n_expressions=20, seed=0)
    r = match_collections(A, B, MethodSettings(seed=1))
    assert accuracy(r.matches) == 20, r.matches
    assert r.base_pair[0] == r.base_pair[1]
    # the relaxation is tight: |gap| within the solver tolerance (relative to ||P||^2 + ||Q||^2 = 40)
    assert abs(r.optimality_gap) <= 1e-3 * 40, r.optimality_gap


def test_ict_identities_auto_choice_recorded():
    import ict

    A, B, perm = ict.ict_identity_collections(n_identities=8, seed=0)
    r = match_collections(A, B, MethodSettings(seed=2), certify=False)
    assert accuracy(r.matches) == 8, r.matches
    assert set(r.alignment_errors) == set(r.selection_scores) == {"conformal", "area", "extrinsic"}
    scores = {k: v.score for k, v in r.selection_scores.items()}
    weights = r.inner_product_weights
    assert r.inner_product == max(weights, key=weights.get) and abs(sum(weights.values()) - 1) < 1e-9
    assert weights[min(scores, key=scores.get)] == max(weights.values())  # the lowest score weighs most
    assert r.inner_product in r.inner_product_reason
    js = r.to_json()
    assert js["determined"] is True and set(js["selection_scores"]) == set(scores)
    for v in js["selection_scores"].values():
        assert v["score"] == pytest.approx(v["alignment_error"] / v["null_error"], rel=1e-4)


def test_auto_keeps_the_kind_that_transfers_on_ict_expressions():
    """The auto rule's point, on real data: from base pair (0, 0) of the 20-expression ICT
    pair, one round with area differences matches at most half right while conformal
    matches nearly all; auto keeps conformal and ends 20/20. (On cat/lion it keeps area,
    which is the better one there: evaluation/auto_rule.py prints both.)"""
    import ict

    from core.matching import align_embeddings
    from core.shape_difference import shape_differences

    A, B, perm = ict.ict_face_collections(n_expressions=20, seed=0)
    settings, cache = MethodSettings(), SpectralCache()
    da, db = shape_differences(A, 0, settings, cache), shape_differences(B, 0, settings, cache)
    acc = {k: int(np.sum(align_embeddings(da, db, k, settings.beta, certify=False).procrustes.assignment
                         == np.arange(20))) for k in ("conformal", "area")}
    assert acc["area"] <= 10 and acc["conformal"] >= 17, acc
    r = match_collections(A, B, settings, cache=cache, initial_base=(0, 0), certify=False)
    assert r.inner_product == "conformal", r.inner_product_reason
    assert accuracy(r.matches) == 20, r.matches


def test_dimension_floor():
    from core.embedding import MIN_DIMENSION, common_dimension

    one_axis = np.array([100.0, 1.0, 0.5, 0.2, 0.1, 0.0])  # 95 % of the energy on one axis
    assert common_dimension(one_axis, one_axis, 0.95) == MIN_DIMENSION == 3
    assert common_dimension(one_axis[:3], one_axis[:3], 0.95) == 2  # capped at n - 1
    spread = np.ones(9)
    assert common_dimension(spread, spread, 0.95, max_dim=10) == 8


def test_ict_draw_dominated_by_one_axis():
    """A 10-expression ICT draw whose shape space has 95 % of its energy on one axis: at the
    energy rule's d = 1 it matched 5/10; with the dimension floor, all 10."""
    ict_dir = require_data("ict_facekit")  # noqa: F841 (skip when absent)
    from evaluation.sbc14 import accuracy as share_right, draw_collections

    A, B, truth, base, _ = draw_collections(10, 1)
    r = match_collections(A, B, MethodSettings(seed=1), initial_base=base, certify=False)
    assert r.dimension >= 3
    assert share_right(r.matches, truth) == 1.0, r.matches


def test_two_shapes_per_side_is_undetermined(tmp_path):
    """With 2 shapes per side every assignment aligns exactly (e = 0): the result says it is
    undetermined instead of presenting e = 0 as confidence, and the CLI warns in one line."""
    A, _ = ellipsoids(False)
    B, _ = ellipsoids(True, seed=5)
    A2, B2 = Collection(A.shapes[:2], name="a2"), Collection(B.shapes[:2], name="b2")
    r = match_collections(A2, B2, MethodSettings(k1=15), certify=False)
    assert r.determined is False and len(r.matches) == 2
    js = r.to_json()
    assert js["determined"] is False and js["alignment_error"] is None
    assert "undetermined" in js["notes"][0]
    assert match_collections(A, B, MethodSettings(k1=15), certify=False).to_json()["determined"] is True
    write_collection_obj(A2, tmp_path / "a")
    write_collection_obj(B2, tmp_path / "b")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "core", "match", str(tmp_path / "a"), str(tmp_path / "b"),
                           "-o", str(out), "--k1", "15"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    warn = [ln for ln in proc.stderr.splitlines() if "warning" in ln and "undetermined" in ln]
    assert len(warn) == 1, proc.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["determined"] is False and res["alignment_error"] is None


def test_collection_of_identical_shapes_is_refused():
    from core.errors import CollectionError

    A, _ = ellipsoids(False)
    same = Collection([A.shapes[1]] * 4, name="frozen")
    with pytest.raises(CollectionError, match="frozen: all 4 shapes are identical"):
        match_collections(same, A, MethodSettings(k1=15))
    with pytest.raises(CollectionError, match="identical"):
        match_collections(A, same, MethodSettings(k1=15))
