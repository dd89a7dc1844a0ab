"""The inputs of the scaling sweeps (evaluation.scaling): ICT collections of n expressions
(single expressions, then seeded two-expression blends) and their faces resampled to a
vertex count, as arrays.
"""
from __future__ import annotations

import numpy as np

from core.resampling import resampled


BLEND_WEIGHT = 0.7  # expression weight of the two-expression blends (collection sizes > 28)


# ---------------------------------------------------------------------------------------
# inputs


def expression_specs(n: int, seed: int = 0) -> list[list[tuple[str, float]]]:
    """n shapes as [(expression, weight), ...]: datasets.EXPRESSIONS at weight 1 first, then
    seeded distinct pairs of them at BLEND_WEIGHT each (see the module docstring)."""
    from . import datasets

    ex = datasets.EXPRESSIONS
    specs = [[(e, 1.0)] for e in ex[:n]]
    if n > len(ex):
        pairs = [(i, j) for i in range(len(ex)) for j in range(i + 1, len(ex))]
        if n - len(ex) > len(pairs):
            raise ValueError(f"at most {len(ex) + len(pairs)} shapes, asked for {n}")
        order = np.random.default_rng(seed).permutation(len(pairs))[: n - len(ex)]
        specs += [[(ex[pairs[k][0]], BLEND_WEIGHT), (ex[pairs[k][1]], BLEND_WEIGHT)] for k in order]
    return specs


def spec_name(spec: list[tuple[str, float]]) -> str:
    return "+".join(e if w == 1.0 else f"{w:g}*{e}" for e, w in spec)


def face_arrays(specs, target_vertices: int | None = None, seed: int = 0) -> dict:
    """The two ICT collections as arrays: {va (n, nv, 3), fa (m, 3), vb, fb, perm (nv,),
    names}. A / B are the identities of datasets.ict_face_collections (A: +2.5 id0, B: -2.5 id0
    + 2 id1) in the expressions `specs`; target_vertices resamples the face (resampled()
    computed on A's first shape, applied to all); B's vertex order is shuffled with `seed`,
    perm[j] = vertex of A for vertex j of B."""
    from . import datasets

    base = datasets.face_vertices({})
    faces = datasets.face_faces()
    deltas = {e: datasets.face_vertices({}, e) - base for spec in specs for e, _ in spec}
    ida, idb = datasets.face_vertices({0: 2.5}), datasets.face_vertices({0: -2.5, 1: 2.0})
    va = [ida + sum(w * deltas[e] for e, w in spec) for spec in specs]
    vb = [idb + sum(w * deltas[e] for e, w in spec) for spec in specs]
    if target_vertices is not None:
        rs = resampled(va[0], faces, int(target_vertices))
        va, vb, faces = [rs.apply(v) for v in va], [rs.apply(v) for v in vb], rs.faces
    vb, fb, perm = datasets.shuffled(vb, faces, seed)
    return {"va": np.stack(va), "fa": faces, "vb": np.stack(vb), "fb": fb, "perm": perm,
            "names": np.array([spec_name(s) for s in specs])}
