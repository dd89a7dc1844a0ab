"""The matching experiments of the evaluation suite (robustness, extra_shapes,
inner_products) and their shared helpers: synthetic checks (always run) and --quick-sized
runs on real data (skipped when ../shared/data is absent)."""
import argparse
import json

import numpy as np
import pytest

from conftest import require_data
from core.collection import Collection
from core.embedding import spd_distance_matrix
from core.laplacian import SpectralCache
from core.matching import match_collections
from core.mesh import Mesh
from core.settings import MethodSettings
from evaluation import __main__ as evmain
from evaluation import extra_shapes, inner_products, robustness
from evaluation.matching_eval import (EmbeddingCache, accuracy, match_fixed, seeded_pairs,
                                      symmetric_conformal)
from evaluation.report import Output
from synthetic_shapes import icosphere

AXES = [(1.0, 1.0, 1.0), (1.8, 1.0, 1.0), (1.0, 1.7, 0.8), (1.3, 1.3, 0.6), (0.7, 1.5, 1.6), (2.2, 0.9, 1.2)]


def ellipsoid_pair():
    """Two 'characters' (a sphere and a bumpy sphere, the second's vertices shuffled), each
    scaled by AXES: shape i of A matches shape i of B."""
    s = icosphere(3)
    v, f = s.vertices, s.faces
    w = v * (1 + 0.12 * np.sin(3 * v[:, :1]) * np.cos(2 * v[:, 1:2]))
    perm = np.random.default_rng(5).permutation(len(v))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    A = Collection([Mesh(v * a, f, name=f"a{i}") for i, a in enumerate(AXES)], name="A")
    B = Collection([Mesh((w * a)[perm], inv[f], name=f"b{i}") for i, a in enumerate(AXES)], name="B")
    return A, B


@pytest.fixture(scope="module")
def synthetic():
    A, B = ellipsoid_pair()
    settings = MethodSettings(k1=20)
    cache = SpectralCache()
    return A, B, settings, cache, EmbeddingCache(A, B, settings, cache)


def test_conformal_spd_is_a_distance_on_R(synthetic):
    """S = D^1/2 R D^-1/2 is symmetric and its SPD distance is the one of eig(R1 R2^-1)."""
    emb = synthetic[4]
    diffs = emb.diffs(0, 0)
    S = symmetric_conformal(diffs)
    assert all(np.allclose(x, x.T) for x in S)
    assert np.allclose(S[0], np.eye(len(S[0])))  # the base shape
    keep = diffs.basis.eigenvalues > 1e-9 * diffs.basis.eigenvalues.max()
    keep[: diffs.basis.n_zero] = False
    R1, R2 = (diffs.conformal[i][np.ix_(keep, keep)] for i in (2, 4))
    lam = np.linalg.eigvals(R1 @ np.linalg.inv(R2)).real
    direct = np.sqrt(np.sum(np.log(lam) ** 2))
    D = spd_distance_matrix(S, eps=0.0)
    assert D[2, 4] == pytest.approx(direct, rel=1e-6)


@pytest.mark.parametrize("ip, combination", [("area", "area+SPD"), ("conformal", "conformal+Euclidean")])
def test_fixed_pipeline_with_energy_rule_is_core_matching(synthetic, ip, combination):
    """match_fixed with the energy rule reproduces core.matching (same inner product, no SDP)."""
    A, B, settings, cache, emb = synthetic
    st = MethodSettings(k1=settings.k1, inner_product=ip)
    for base in [(0, 0), (1, 3), (5, 2)]:
        core = match_collections(A, B, st, cache=cache, initial_base=base, certify=False)
        mine = match_fixed(emb, base, combination, None)
        assert mine.matches == core.matches, (base, mine.matches, core.matches)
        assert mine.base_pair == core.base_pair and mine.dimension == core.dimension
        assert mine.error == pytest.approx(core.alignment_error, rel=1e-9)
        assert accuracy(mine.matches, np.arange(len(A))) == 1.0


def test_seeded_pairs_and_expression_draws():
    partner = np.arange(10)
    p = seeded_pairs(10, 10, partner, 6, seed=3)
    assert p == seeded_pairs(10, 10, partner, 6, seed=3) and len(set(p)) == 6
    assert sum(a == b for a, b in p) == 3
    assert len(seeded_pairs(10, 10, partner, None, 0)) == 100
    assert extra_shapes.mirror_of("mouthSmile_L") == "mouthSmile_R"
    assert extra_shapes.mirror_of("jawRight") == "jawLeft" and extra_shapes.mirror_of("jawOpen") is None
    pool = [f"e{i}_L" for i in range(8)] + [f"e{i}_R" for i in range(8)] + ["jawOpen", "mouthClose"]
    chosen, extras = extra_shapes.draw_expressions(pool, 5, np.random.default_rng(1), "avoid")
    assert len(chosen) == 5 and not any(extra_shapes.mirror_of(e) in chosen for e in chosen)
    assert not set(chosen) & set(extras) and len(extras) == 5
    # 18 names, 5 chosen: at least 13 - 5 = 8 have no mirror in A, so the 5 extras avoid them
    assert not any(extra_shapes.mirror_of(e) in chosen for e in extras)


# ---------------------------------------------------------------- real data (--quick-sized runs)

def run_experiment(name, argv, tmp_path):
    args = evmain.build_parser().parse_args([name, "--out", str(tmp_path)] + argv)
    out = Output(args.out, name)
    assert evmain._module(name).run(args, out) == 0
    out.close()
    return json.loads((tmp_path / name / "results.json").read_text()), (tmp_path / name / "tables.md").read_text()


@pytest.fixture(scope="module")
def eig_dir(tmp_path_factory):
    """One eigenbasis folder for the cat/lion runs of this module."""
    return str(tmp_path_factory.mktemp("eig"))


def test_robustness_cat_lion(tmp_path, eig_dir):
    require_data("sumner_cat_lion")
    res, md = run_experiment("robustness", ["--datasets", "cat_lion", "--pairs", "2", "--cache-dir", eig_dir],
                             tmp_path)
    runs = res["datasets"]["cat_lion"]["runs"]
    assert len(runs) == 2 and sum(r["initial_true"] for r in runs) == 1
    assert all(0.0 <= r["accuracy"] <= 1.0 and 0.0 <= r["alignment_error"] < 1.0 for r in runs)
    # as core's tests establish for all 100 pairs: every pose matched, final base a true pair
    assert all(r["accuracy"] == 1.0 and r["final_base_true"] for r in runs), runs
    assert "| cat vs lion (10 poses) | corresponding |" in md and "non-corresponding" in md
    assert "0.195" in md  # the thesis's reference beside ours


def test_inner_products_cat_lion(tmp_path, eig_dir):
    require_data("sumner_cat_lion")
    res, md = run_experiment("inner_products", ["--datasets", "cat_lion", "--dimensions", "3", "6", "--pairs", "2",
                                                "--cache-dir", eig_dir], tmp_path)
    combos = res["datasets"]["cat_lion"]["combinations"]
    assert set(combos) == set(inner_products.COMBINATIONS)
    for per in combos.values():
        assert set(per) == {"3", "6", "energy"}
        assert all(0.0 <= v["accuracy"] <= 1.0 for v in per.values())
    # area differences match cat/lion at d=6 and with the energy rule (which lands on 6 here)
    assert combos["area+SPD"]["6"]["accuracy"] == 1.0
    assert combos["area+SPD"]["energy"]["accuracy"] == 1.0
    assert (tmp_path / "inner_products" / "accuracy_vs_dimension.png").stat().st_size > 10_000
    assert "energy rule" in md


def test_extra_shapes_quick(tmp_path):
    require_data("ict_facekit")
    res, md = run_experiment("extra_shapes", ["--quick"], tmp_path)
    runs = res["runs"]
    assert [(r["n"], r["m"]) for r in runs] == [(5, 0), (5, 5)]
    assert all(0.0 <= r["accuracy"] <= 1.0 for r in runs)
    assert runs[0]["accuracy"] == 1.0  # no extras: the 5 expressions are matched
    assert len(runs[1]["extras"]) == 5 and not set(runs[1]["extras"]) & set(runs[1]["expressions"])
    assert "PupilDilate_L" not in res["pool"] and len(res["pool"]) == 55
    assert (tmp_path / "extra_shapes" / "accuracy_vs_size.png").exists()
