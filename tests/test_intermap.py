"""The functional inter-map (core.intermap): synthetic, fast, always run."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import intermap  # noqa: E402
from core.errors import ShapeCollError  # noqa: E402


def _orthogonal_fixing_constant(k, rng, signs_only=False):
    """(k, k) orthogonal C0 with C0 e0 = e0 (maps the constant function to itself)."""
    if signs_only:
        return np.diag(np.r_[1.0, rng.choice([-1.0, 1.0], k - 1)])
    Q, _ = np.linalg.qr(rng.standard_normal((k - 1, k - 1)))
    C0 = np.eye(k)
    C0[1:, 1:] = Q
    return C0


def _operators(k, n, rng):
    """n random symmetric 'area' and non-symmetric 'conformal' operators near the identity."""
    V, R = [], []
    for _ in range(n):
        X = rng.standard_normal((k, k)) * 0.1
        V.append(np.eye(k) + X @ X.T)
        R.append(np.eye(k) + 0.1 * rng.standard_normal((k, k)))
    return V, R


def _exact_analogies(k, rng, signs_only):
    """A map C0 fixing constants and 5 operator pairs with V_i^B = C0 V_i^A C0^T exactly:
    (C0, VA, VB, RA, RB, eigenvalues (k,) with lambda_0 = 0, constant coefficients e0)."""
    C0 = _orthogonal_fixing_constant(k, rng, signs_only=signs_only)
    VA, RA = _operators(k, 5, rng)
    VB = [C0 @ X @ C0.T for X in VA]
    RB = [C0 @ X @ C0.T for X in RA]
    lam = np.r_[0.0, np.sort(rng.uniform(1, 50, k - 1))]
    return C0, VA, VB, RA, RB, lam, np.eye(k)[0]


@pytest.mark.parametrize("regularizer", [False, True])
def test_exact_analogies_recover_the_map(regularizer):
    """If V_i^B = C0 V_i^A C0^T exactly, the minimiser is C0 (scale and sign fixed)."""
    rng = np.random.default_rng(0)
    k = 12
    # with the regularizer the true map must commute with the Laplacians: use sign flips and
    # equal spectra (C0 diagonal); without it any orthogonal C0 fixing constants
    C0, VA, VB, RA, RB, lam, e0 = _exact_analogies(k, rng, signs_only=regularizer)
    C, e = intermap.functional_map(VA, VB, RA, RB, lam, lam, e0, e0, regularizer=regularizer)
    np.testing.assert_allclose(C, C0, atol=1e-6)
    assert e < 1e-10


def test_matrix_free_solver_matches_dense():
    """Lanczos on the normal operator (k = 20) gives the dense smallest eigenvector."""
    rng = np.random.default_rng(1)
    k = 20
    VA, RA = _operators(k, 4, rng)
    VB, RB = _operators(k, 4, rng)
    lamA = np.r_[0.0, np.sort(rng.uniform(1, 50, k - 1))]
    lamB = np.r_[0.0, np.sort(rng.uniform(1, 50, k - 1))]
    e0 = np.eye(k)[0]
    C, e = intermap.functional_map(VA, VB, RA, RB, lamA, lamB, e0, e0)
    terms = intermap.analogy_terms(VA, VB, RA, RB, lamA, lamB)
    H = intermap._normal_operator(terms, k)
    Hd = np.stack([H.matvec(c) for c in np.eye(k * k)], axis=1)
    w, U = np.linalg.eigh(Hd)
    u = U[:, 0].reshape(k, k)
    cos = abs(np.sum(u * C)) / np.linalg.norm(C)
    assert cos > 1 - 1e-6
    assert e == pytest.approx(w[0], rel=1e-6)
    # the operator is the normal operator of the stacked system: symmetric PSD
    np.testing.assert_allclose(Hd, Hd.T, atol=1e-12)
    assert w[0] > -1e-12


def test_terms_are_normalized():
    rng = np.random.default_rng(2)
    k = 8
    VA, RA = _operators(k, 3, rng)
    VB, RB = _operators(k, 3, rng)
    lam = np.r_[0.0, np.arange(1, k) * 3.0]
    terms = intermap.analogy_terms(VA, VB, RA, RB, lam, lam * 1.1, alpha=0.1)
    # each group has unit operator norm; the regularizer alpha
    K = lambda X, Y: np.kron(np.eye(k), X.T) - np.kron(Y, np.eye(k))  # row-major vec(C X - Y C)  # noqa: E731
    groups = [terms[:3], terms[3:6], terms[6:]]
    norms = [sum(w * np.sum(K(X, Y) ** 2) for w, X, Y in g) for g in groups]
    np.testing.assert_allclose(norms, [1.0, 1.0, 0.1], rtol=1e-10)
    C = rng.standard_normal((k, k))
    v = sum(w * K(X, Y).T @ K(X, Y) for w, X, Y in terms) @ C.ravel()
    np.testing.assert_allclose(intermap._normal_operator(terms, k).matvec(C.ravel()), v, atol=1e-10)


def test_scale_sign_and_degenerate_input():
    a = np.eye(4)[0]
    C = -2.0 * np.eye(4)
    np.testing.assert_allclose(intermap.fix_scale_sign(C, a, a), np.eye(4))
    with pytest.raises(ShapeCollError):
        intermap.fix_scale_sign(np.diag([0.0, 1, 1, 1]), a, a)
    with pytest.raises(ShapeCollError, match="empty"):
        intermap.analogy_terms([np.eye(3)], [np.eye(3)], [np.eye(3)], [np.eye(3)], np.zeros(3), np.zeros(3),
                               regularizer=False)


def test_spectral_icp_recovers_a_permutation():
    """Embeddings of one point set, shuffled and with a sign-flipped basis: ICP finds both."""
    rng = np.random.default_rng(3)
    n, k = 400, 6
    phi_A = rng.standard_normal((n, k))
    phi_A[:, 0] = 1.0
    perm = rng.permutation(n)
    S = np.diag(np.r_[1.0, -1.0, 1.0, -1.0, 1.0, 1.0])
    phi_B = phi_A[perm] @ S  # B's basis = A's on the shuffled points, some signs flipped
    C0 = S  # phi_B C0 = phi_A[perm]
    C_init = C0 + 0.05 * rng.standard_normal((k, k))
    C, T, it, change = intermap.spectral_icp(C_init, phi_A, phi_B, tol=1e-10, max_iter=30)
    assert np.array_equal(T, perm)
    np.testing.assert_allclose(C, C0, atol=1e-8)
    assert change < 1e-10 and it < 30


def test_multisize_keeps_the_largest_constant_preserving_size():
    rng = np.random.default_rng(4)
    k = 16
    C0, VA, VB, RA, RB, lam, e0 = _exact_analogies(k, rng, signs_only=True)
    C, ks, e, fid = intermap.multisize_functional_map(VA, VB, RA, RB, lam, lam, e0, e0, sizes=(4, 8, 12, 16))
    assert ks == 16 and fid[16] > 0.999
    np.testing.assert_allclose(C, C0, atol=1e-6)


def test_zoomout_grows_the_map():
    rng = np.random.default_rng(5)
    n, k = 300, 10
    phi = np.linalg.qr(rng.standard_normal((n, k)))[0] * np.sqrt(n)
    mass = np.full(n, 1.0 / n)
    C, T = intermap.zoomout(np.eye(4), phi, phi, mass, k, step=3)
    assert C.shape == (k, k)
    assert np.array_equal(T, np.arange(n))
    np.testing.assert_allclose(C, np.eye(k), atol=1e-8)


def test_constant_share_tells_a_map_from_a_collapsed_solution():
    """An orthogonal C that maps constant to constant has share 1; a unit-norm C that
    collapsed onto one non-constant entry, with a tiny but well-aligned constant column,
    passes the angle test yet fails the share test (the body-pair failure mode)."""
    k = 8
    rng = np.random.default_rng(0)
    const = np.zeros(k)
    const[0] = 1.0
    Q, _ = np.linalg.qr(rng.standard_normal((k - 1, k - 1)))
    C = np.eye(k)
    C[1:, 1:] = Q
    assert intermap.constant_share(C, const, const) == pytest.approx(1.0)
    collapsed = np.zeros((k, k))
    collapsed[1, 2] = 1.0
    collapsed[0, 0] = 0.03
    assert intermap.constant_fidelity(collapsed, const, const) > 0.9
    assert intermap.constant_share(collapsed, const, const) < intermap.CONSTANT_SHARE_MIN


def test_pointwise_map_reads_a_known_permutation_both_ways_for_orthogonal_C():
    """For an orthogonal C (phi_B C = phi_A[perm] exactly) the map read from C is perm, and
    restricting the candidates keeps the images among them."""
    rng = np.random.default_rng(6)
    n, k = 300, 8
    phi_A = rng.standard_normal((n, k))
    perm = rng.permutation(n)
    C0 = _orthogonal_fixing_constant(k, rng)
    phi_B = phi_A[perm] @ C0.T  # so phi_B C0 = phi_A[perm] and phi_A C0^T = phi_B[perm^-1]
    assert np.array_equal(intermap.pointwise_map(C0, phi_A, phi_B), perm)
    cand = np.sort(rng.choice(n, 100, replace=False))
    T = intermap.pointwise_map(C0, phi_A, phi_B, candidates_A=cand)
    assert np.isin(T, cand).all()
    assert np.array_equal(T[np.isin(perm, cand)], perm[np.isin(perm, cand)])
    with pytest.raises(ShapeCollError, match="bases have"):
        intermap.pointwise_map(np.eye(k + 1), phi_A, phi_B)


@pytest.mark.parametrize("deform", ["stretch", "bulge"])
def test_zoomout_cleans_a_noisy_map_between_non_isometric_shapes(deform):
    """A blob and a non-isometrically deformed, shuffled copy with a known map; every vertex
    of the initial map moved 3 rings away. ZoomOut 10 -> 40 functions must cut the mean
    error to under 0.35 of the initial one. (The adjoint query, nearest row of Phi_A to
    Phi_B C, reaches only 0.42 of it on the stretched copy: 0.0287 from 0.0690.)"""
    from core.laplacian import SpectralCache
    from core.mesh import Mesh
    from core.pointmap import vertex_mass

    import synthetic_shapes as ss

    A = ss.blob(3)
    v = A.vertices
    if deform == "stretch":
        B0 = Mesh(v * [1.0, 1.6, 1.0], A.faces)
    else:
        B0 = Mesh(v * (1 + 0.5 * np.exp(-4 * np.sum((v - [1.5, 0, 0]) ** 2, 1)))[:, None], A.faces)
    B, truth = ss.rigid_shuffled_copy(B0, seed=2)  # B vertex i corresponds to A vertex truth[i]
    cache = SpectralCache()
    phi_A = cache.basis(A, 40).on_vertices()[:, :40]
    bB = cache.basis(B, 40)
    phi_B, mass_B = bB.on_vertices()[:, :40], vertex_mass(bB)
    T0 = ss.noisy_vertex_map(A, truth, 1.0, 3, seed=1)

    def err(T):
        return np.linalg.norm(v[T] - v[truth], axis=1).mean() / np.sqrt(A.total_area())

    C0 = phi_B[:, :10].T @ (mass_B[:, None] * phi_A[T0, :10])
    C, T = intermap.zoomout(C0, phi_A, phi_B, mass_B, 40, step=5)
    assert C.shape == (40, 40)
    assert err(T) < 0.35 * err(T0), (err(T0), err(T))
