"""Descriptors, the descriptor-based functional map and the map search's pieces (no data needed)."""
import numpy as np

from core import descriptors
from core.descriptor_map import DescriptorSystem, commutator_normal_matrix
from core.laplacian import laplace_operator, spectral_basis
from core.map_search import similarity_alignment, spectral_residual
from core.mesh import Mesh
from synthetic_shapes import blob, rigid_shuffled_copy


def _basis(mesh, k=40):
    return spectral_basis(laplace_operator(mesh), k)


def test_commutator_normal_matrix_is_the_energy():
    rng = np.random.default_rng(0)
    k, T = 5, 4
    X, Y, w = rng.normal(size=(T, k, k)), rng.normal(size=(T, k, k)), rng.random(T)
    H = commutator_normal_matrix(X, Y, w)
    for _ in range(3):
        C = rng.normal(size=(k, k))
        e = sum(wt * np.sum((C @ x - y @ C) ** 2) for x, y, wt in zip(X, Y, w))
        np.testing.assert_allclose(C.ravel() @ H @ C.ravel(), e, rtol=1e-10)


def test_signatures_are_invariant_to_rigid_motion_scale_and_order():
    m = blob(3)
    copy, perm = rigid_shuffled_copy(m, seed=1, scale=3.0)
    ba, bb = _basis(m), _basis(copy)
    for f in (descriptors.wave_kernel_signature, descriptors.heat_kernel_signature):
        da, db = f(ba, 20, 40), f(bb, 20, 40)
        assert da.shape == (m.n_vertices, 20) and np.isfinite(da).all() and (da > 0).all()
        np.testing.assert_allclose(db, da[perm], rtol=1e-5, atol=1e-8 * da.max())


def test_orientation_operators_change_sign_in_a_mirror():
    """A reflection keeps every intrinsic quantity (same basis, same descriptors) and flips
    the orientation term; reversing the winding of the faces does not (outward_faces)."""
    m = blob(2)
    mirror = Mesh(m.vertices * [-1.0, 1.0, 1.0], m.faces, name="mirror")
    rewound = Mesh(m.vertices, m.faces[:, ::-1], name="rewound")
    ba, bm, br = _basis(m, 20), _basis(mirror, 20), _basis(rewound, 20)
    D = descriptors.wave_kernel_signature(ba, 6, 20)
    Oa = descriptors.orientation_operators(ba, D, 12)
    scale = np.abs(Oa).max()
    assert scale > 0
    np.testing.assert_allclose(descriptors.orientation_operators(bm, D, 12), -Oa, atol=1e-8 * scale)
    np.testing.assert_allclose(descriptors.orientation_operators(br, D, 12), Oa, atol=1e-8 * scale)
    # O_f is skew-adjoint (div of n x grad f vanishes) up to the per-face quadrature
    assert np.linalg.norm(Oa + np.transpose(Oa, (0, 2, 1))) < 0.1 * np.linalg.norm(Oa)


def test_descriptor_map_of_a_copy_is_the_ground_truth_map():
    """Between a shape and its turned, shuffled copy the fit recovers the functional map of
    the true correspondence (diagonal +-1 up to the few near-degenerate eigenpairs)."""
    m = blob(3)
    copy, perm = rigid_shuffled_copy(m, seed=2)
    ba, bb = _basis(m), _basis(copy)
    sysm = DescriptorSystem(ba, bb, descriptors.wave_kernel_signature(ba), descriptors.wave_kernel_signature(bb), 12)
    C = sysm.solve(12)
    truth = bb.eigenvectors[:, :12].T @ (bb.operator.mass[:, None] * ba.eigenvectors[perm, :12])
    assert np.linalg.norm(C - truth) < 0.1 * np.linalg.norm(truth)
    assert sysm.solve(8).shape == (8, 8)


def test_spectral_residual_tells_a_smooth_map_from_a_torn_one():
    m = blob(3)
    b = _basis(m, 30)
    phi, w = b.on_vertices(), b.operator.mass
    assert spectral_residual(phi, phi, w) < 1e-10
    rng = np.random.default_rng(0)
    assert spectral_residual(phi[rng.permutation(len(phi))], phi, w) > 0.9
    assert spectral_residual(phi[np.zeros(len(phi), int)], phi, w) == 1.0  # collapsed to one vertex


def test_similarity_alignment_ignores_wrong_pairs():
    rng = np.random.default_rng(1)
    X = rng.normal(size=(400, 3))
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    Y = 2.0 * X @ R.T + [1.0, -2.0, 0.5]
    bad = rng.random(400) < 0.3
    Y[bad] = rng.normal(size=(bad.sum(), 3)) * 3
    s, R2, t = similarity_alignment(X, Y)
    assert abs(s - 2.0) < 1e-6 and np.allclose(R2, R, atol=1e-6) and np.linalg.det(R2) > 0


def test_modes_of_a_copy_pair_up_through_the_true_map():
    """Localized vibration modes of a shape and of its turned, shuffled copy, paired through
    the true map by their displacement magnitudes: every mode finds its twin."""
    from core.map_search import matched_modes
    from core.modal import mode_magnitudes, vibration_modes

    m = blob(3)
    copy, perm = rigid_shuffled_copy(m, seed=4, scale=1.5)
    ma = mode_magnitudes(vibration_modes(m, 6, basis_size=40, localize=True))
    mb = mode_magnitudes(vibration_modes(copy, 6, basis_size=40, localize=True))
    assert ma.shape == (6, m.n_vertices) and (ma >= 0).all()
    samples = np.arange(0, copy.n_vertices, 3)
    rb, ra, corr = matched_modes(ma, mb, perm[samples], samples)
    assert len(rb) == 6 and corr.min() > 0.99
    np.testing.assert_allclose(mb[rb] / np.linalg.norm(mb[rb], axis=1, keepdims=True),
                               ma[ra][:, perm] / np.linalg.norm(ma[ra], axis=1, keepdims=True), atol=1e-3)
