"""ICT FaceKit test collections, importable by tests: evaluation/datasets.py's builders,
skipping the calling test (via require_data) when ../shared/data/ict_facekit is absent.

    colA, colB, perm = ict_face_collections(n_expressions=20, seed=0)
        the same expressions on two identities; shape i of A matches shape i of B;
        perm (n_B,) gives, for each vertex of B, its vertex in A.
    colA, colB, perm = ict_identity_collections(n_identities=8, seed=0)
        body-varying variant: several identities in ONE expression per side.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation import datasets  # noqa: E402
from evaluation.datasets import EXPRESSIONS, FACE_VERTICES  # noqa: E402,F401


def ict_dir() -> Path:
    """../shared/data/ict_facekit, or skip the calling pytest test when it is absent."""
    from conftest import require_data  # tests/ is on sys.path under pytest

    return require_data("ict_facekit")


def face_vertices(identity_weights, expression=None, expression_weight=1.0, directory=None):
    return datasets.face_vertices(identity_weights, expression, expression_weight, directory or ict_dir())


def face_faces(directory=None):
    return datasets.face_faces(directory or ict_dir())


_shuffled = datasets.shuffled


def ict_face_collections(n_expressions: int = 20, seed: int = 0, **kw):
    return datasets.ict_face_collections(n_expressions, seed, directory=ict_dir(), **kw)


def ict_identity_collections(n_identities: int = 8, seed: int = 0, **kw):
    return datasets.ict_identity_collections(n_identities, seed, directory=ict_dir(), **kw)
