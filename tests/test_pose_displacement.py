"""core.pose_displacement: the matched poses' displacements join the deblurred analogy map.

The synthetic test always runs; the ICT faces (issue 12: dense map score_p2p <= 0.0095;
tests/test_correspondence.py::test_ict_faces_map_is_accurate asserts it on 10 expressions)
need ../shared/data and run with SHAPECOLL_SLOW_TESTS=1: no matching (the true matches,
base pair (13, 13), the one the matching ends on), but 20 shapes' differences and two dense
maps (~3.5 min at load 11-14).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from core import pose_displacement  # noqa: E402
from core.collection import Collection  # noqa: E402
from core.correspondence import correspond  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.mesh import Mesh  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from test_correspondence import isometric_pair, oracle_match  # noqa: E402

SLOW = pytest.mark.skipif(os.environ.get("SHAPECOLL_SLOW_TESTS") != "1",
                          reason="slow (20 ICT expressions, two dense maps): set SHAPECOLL_SLOW_TESTS=1")


def test_rigid_motions_leave_no_displacement_and_the_block_has_unit_rms():
    A, _, _ = isometric_pair(n_shapes=3)
    X, faces = A.shapes[0].vertices, A.shapes[0].faces
    Q, _ = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    moved = Collection([A.shapes[0], Mesh(X @ Q.T + 2.0, faces, name="turned")], name="rigid")
    mass = np.full(len(X), 1.0 / len(X))
    assert np.abs(pose_displacement.rigid_displacements(moved, [1], 0, mass)).max() < 1e-9
    F = pose_displacement.rigid_displacements(A, [1, 2], 0, mass)
    assert F.shape == (len(X), 6)
    assert abs(np.sum(mass[:, None] * F ** 2) - 1.0) < 1e-9


@SLOW
def test_ict_faces_map_with_displacements_meets_issue_12():
    """Two ICT identities x 20 expressions, true matches, base pair (13, 13): the plain
    deblurred map (weight 0) measured 0.0100, with the displacements 0.0061 (score_p2p's
    mean Euclidean error / sqrt(area))."""
    import ict
    from core.metrics import euclidean_error

    A, B, perm = ict.ict_face_collections(n_expressions=20, seed=0)
    settings, cache = MethodSettings(), SpectralCache()
    match = oracle_match(A, B, settings, cache, base=(13, 13))
    err = {}
    for w in (0.0, None):
        old = pose_displacement.DISPLACEMENT_WEIGHT
        pose_displacement.DISPLACEMENT_WEIGHT = old if w is None else w
        try:
            pm = correspond(A, B, match, settings, cache=cache).base_map
        finally:
            pose_displacement.DISPLACEMENT_WEIGHT = old
        err[w] = float(euclidean_error(A.shapes[13], pm.triangles, pm.barycentric, perm).mean())
    print(f"ICT (13, 13), true matches: plain {err[0.0]:.4f}, with displacements {err[None]:.4f}")
    assert err[None] <= 0.0070 and err[None] < err[0.0] - 0.002, err
