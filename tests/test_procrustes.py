"""Procrustes matching (PM-SDP relaxation + rounding) on synthetic point clouds (always run)."""
import numpy as np
import pytest

from core.procrustes import brute_force_procrustes, objective_of, procrustes_match


def random_orthogonal(d, rng, reflect=False):
    q, r = np.linalg.qr(rng.normal(size=(d, d)))
    q = q * np.sign(np.diag(r))
    if reflect and np.linalg.det(q) > 0:
        q[:, 0] *= -1
    return q


def cloud_pair(n1, n2, d, noise, seed, reflect=False):
    """P (d, n1), Q (d, n2) with Q[:, truth[i]] = R P[:, i] + noise; extra Q points are random."""
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(d, n1))
    R = random_orthogonal(d, rng, reflect)
    truth = rng.permutation(n2)[:n1]
    Q = rng.normal(size=(d, n2))
    Q[:, truth] = R @ P
    Q += noise * rng.normal(size=Q.shape)
    return P, Q, R, truth


@pytest.mark.parametrize("n,d,seed", [(12, 3, 0), (15, 5, 1), (10, 6, 2)])
def test_recovers_known_rotation_and_permutation(n, d, seed):
    P, Q, R, truth = cloud_pair(n, n, d, 0.02, seed, reflect=seed % 2 == 1)
    res = procrustes_match(P, Q)
    assert np.array_equal(res.assignment, truth)
    assert np.allclose(res.R, R, atol=0.05)
    assert np.allclose(res.R @ res.R.T, np.eye(d), atol=1e-10)
    # X is a partial permutation consistent with the assignment
    assert res.X.shape == (n, n) and np.all(res.X.sum(0) == 1) and np.all(res.X.sum(1) <= 1)
    # the relaxation is tight: its optimum (a lower bound) equals the rounded objective
    # (solver tolerance is relative to the size of the terms, ||P||^2 + ||Q||^2)
    scale = (P ** 2).sum() + (Q ** 2).sum()
    assert abs(res.gap) <= 1e-4 * scale


def test_reflections_are_allowed():
    P, Q, R, truth = cloud_pair(9, 9, 3, 0.0, 7, reflect=True)
    assert np.linalg.det(R) < 0
    res = procrustes_match(P, Q)
    assert np.array_equal(res.assignment, truth)
    assert res.objective == pytest.approx(0.0, abs=1e-8)


@pytest.mark.parametrize("n1,n2,d,noise,seed", [(6, 6, 3, 0.3, 3), (7, 7, 4, 0.5, 4), (5, 7, 3, 0.3, 5),
                                                 (6, 6, 2, 1.0, 6), (7, 7, 3, 0.8, 8)])
def test_rounded_equals_brute_force_small(n1, n2, d, noise, seed):
    P, Q, _, _ = cloud_pair(n1, n2, d, noise, seed)
    best, a_bf, R_bf = brute_force_procrustes(P, Q)
    assert objective_of(R_bf, P, Q, a_bf) == pytest.approx(best)
    # all candidate pairs kept so the relaxation bounds the full problem
    res = procrustes_match(P, Q, candidates=n2)
    assert res.objective == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert np.array_equal(res.assignment, a_bf)
    # certificate: lower bound <= optimum (solver tolerance), and report how tight it is
    scale = (P ** 2).sum() + (Q ** 2).sum()
    assert res.lower_bound <= best + 1e-4 * scale
    assert res.gap >= -1e-4 * scale


def test_partial_matching_into_larger_cloud():
    P, Q, R, truth = cloud_pair(8, 14, 4, 0.01, 11)
    res = procrustes_match(P, Q)
    assert np.array_equal(res.assignment, truth)
    assert len(set(res.assignment.tolist())) == 8
    assert abs(res.gap) <= 1e-4 * ((P ** 2).sum() + (Q ** 2).sum())


def test_bad_shapes_rejected():
    with pytest.raises(ValueError, match="more points"):
        procrustes_match(np.zeros((3, 5)), np.zeros((3, 4)))
    with pytest.raises(ValueError):
        procrustes_match(np.zeros((3, 5)), np.zeros((2, 6)))


def test_a_stalling_one_block_sdp_falls_back_to_columns_and_says_so():
    """12 noisy points in 3-D: the one-block form (<= 12 points) stops at ONE_BLOCK_MAX_ITERS
    without converging (it needs ~2000 SCS iterations here), the per-column form at
    FALLBACK_EPS converges and gives a bound below the rounded objective; sdp_status names
    both tries. A clean cloud converges in one block."""
    from core import procrustes

    P, Q, _, _ = cloud_pair(12, 12, 3, 0.5, 2)
    res = procrustes_match(P, Q)
    assert "12 column(s) per block: optimal_inaccurate after 1000 iterations" in res.sdp_status
    assert "then 1 per block at tolerance 3e-05: optimal after" in res.sdp_status
    assert procrustes.ONE_BLOCK_MAX_ITERS == 1000 and procrustes.FALLBACK_EPS == 3e-5
    scale = (P ** 2).sum() + (Q ** 2).sum()
    assert np.isfinite(res.lower_bound) and res.lower_bound <= res.objective + 1e-4 * scale
    P, Q, _, _ = cloud_pair(12, 12, 3, 0.02, 0)
    res = procrustes_match(P, Q)
    assert res.sdp_status.startswith("12 column(s) per block: optimal after") and "then" not in res.sdp_status


_SOLVER_IMPORT_PROBE = r"""
import json, sys
import numpy as np
import core.solver_import as si
inside = si.DEFER_SCIPY
si.DEFER_SCIPY = True  # as python -m core sets it
cp = si.cvxpy()
during = sorted(m for m in ("scipy.signal", "scipy.stats") if m in sys.modules)
x = cp.Variable(2)
prob = cp.Problem(cp.Minimize(cp.sum_squares(x - np.array([1.0, 2.0]))), [x >= 0])
prob.solve(solver="SCS", eps_abs=1e-9, eps_rel=1e-9)
import cvxpy.lin_ops.canon_backend as cb
import cvxpy.lin_ops.tree_mat as tm
conv = cb.convolve(np.array([1.0, 2.0]), np.array([1.0, -1.0]))  # the deferred wrappers call scipy's
conv2 = tm.fftconvolve(np.array([1.0, 2.0]), np.array([1.0, -1.0]))
import scipy.signal
print(json.dumps({"inside": inside, "during": during, "x": list(map(float, x.value)), "conv": np.ravel(conv).tolist(), "conv2": np.ravel(conv2).tolist(),
                  "real": hasattr(scipy.signal, "butter")}))
"""


def test_cvxpy_imported_without_scipy_signal_and_stats_still_solves():
    """core.solver_import: cvxpy is imported without scipy.signal / scipy.stats, solves, a
    convolution by the names cvxpy took still reaches scipy.signal's, and a later import of
    scipy.signal gets the real module (not the stand-in)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run([sys.executable, "-c", _SOLVER_IMPORT_PROBE], cwd=Path(__file__).resolve().parents[1],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["inside"] is False  # the default (Blender, Python callers): cvxpy imported as it is
    assert res["during"] == []
    np.testing.assert_allclose(res["x"], [1.0, 2.0], atol=1e-5)
    np.testing.assert_allclose(res["conv"], [1.0, 1.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(res["conv2"], [1.0, 1.0, -2.0], atol=1e-12)
    assert res["real"]


def test_refine_starts_is_refine_bit_for_bit():
    """core.batch_refine.refine_starts gives every start exactly refine's (objective, R,
    assignment), for d = 1..10, equal and unequal sizes, with and without allowed pairs."""
    from core.batch_refine import refine_starts
    from core.procrustes import random_rotations, refine, sign_flip_starts, signature_assignment

    rng = np.random.default_rng(1)
    compared = 0
    for case in range(60):
        d, n1 = int(rng.integers(1, 11)), int(rng.integers(2, 16))
        n2 = n1 + int(rng.integers(0, 4)) * (case % 2)
        P = rng.normal(size=(d, n1)) * rng.uniform(0.1, 3, size=(d, 1))
        Q = rng.normal(size=(d, n2))
        if case % 3 == 0:
            Q[:, :n1] = random_orthogonal(d, rng) @ P + 0.05 * rng.normal(size=(d, n1))
        allowed = None
        if case % 7 == 0:
            allowed = rng.random((n1, n2)) < 0.7
            allowed[np.arange(n1), np.arange(n1)] = True
        starts = (sign_flip_starts(d, limit=16) + [signature_assignment(P, Q)] + random_rotations(d, 6, case)
                  + [rng.permutation(n2)[:n1]])
        new = refine_starts(P, Q, starts, allowed=allowed)
        for s, got in zip(starts, new):
            want = refine(P, Q, R=s, allowed=allowed) if s.ndim == 2 else refine(P, Q, assignment=s, allowed=allowed)
            assert got[0] == want[0] and np.array_equal(got[1], want[1]) and np.array_equal(got[2], want[2])
            compared += 1
    assert compared > 1000


_SOLVER_IMPORT_FALLBACK_PROBE = r"""
import json, sys
import core.solver_import as si
si.DEFER_SCIPY = True
si.DEFERRED = {"scipy.signal": ("convolve",), "scipy.stats": ()}  # fftconvolve and entropy missing
cp = si.cvxpy()
import scipy.signal, scipy.stats
print(json.dumps({"problem": hasattr(cp, "Problem"), "real": hasattr(scipy.signal, "butter") and hasattr(scipy.stats, "norm")}))
"""


def test_cvxpy_import_falls_back_when_stand_ins_lack_a_name():
    """core.solver_import: if cvxpy's import needs a name the stand-ins do not carry, the
    partial import is discarded and cvxpy is imported with the real scipy modules."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run([sys.executable, "-c", _SOLVER_IMPORT_FALLBACK_PROBE], cwd=Path(__file__).resolve().parents[1],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"problem": True, "real": True}
