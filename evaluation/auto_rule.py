"""The evidence behind `--inner-product auto` (issue #3): per collection pair and base pair,
the conformal and the area embeddings aligned side by side.

For each dataset and a few base pairs: dimension d, normalized alignment error e (what the
auto rule compares), the error of a random assignment (R fitted by orthogonal Procrustes to
a seeded random permutation, mean of 300: the chance level, so that e / e_chance tells a
real agreement from a low-dimensional coincidence), and the matching accuracy at that base
pair with each kind. Then match_collections with "auto" from each base pair, and which kind
it kept.

Datasets: cat/lion (one body per collection, pose varies), the ICT faces (two identities x
20 expressions: pose varies), and two body-varying ICT pairs (several identities in one
expression per side).
"""
from __future__ import annotations

import numpy as np

from core.laplacian import SpectralCache
from core.matching import align_embeddings, match_collections
from core.settings import MethodSettings
from core.shape_difference import shape_differences

from . import datasets

DESCRIPTION = "why --inner-product auto picks what it picks: both embeddings' errors, chance level, accuracy"
KINDS = ("conformal", "area")


def add_arguments(parser) -> None:
    parser.add_argument("--bases", type=int, default=3, help="base pairs per dataset (seeded; default 3)")


def chance_error(P: np.ndarray, Q: np.ndarray, seed: int = 0, draws: int = 300) -> float:
    """Mean normalized error of aligning P (d, n1) to a random n1-subset/permutation of Q's
    columns with the best rotation: the error an unrelated assignment reaches."""
    rng = np.random.default_rng(seed)
    errs = []
    for _ in range(draws):
        X = Q[:, rng.permutation(Q.shape[1])[: P.shape[1]]]
        U, _, Vt = np.linalg.svd(X @ P.T)
        errs.append(np.linalg.norm(U @ Vt @ P - X) / (np.linalg.norm(P) + np.linalg.norm(X)))
    return float(np.mean(errs))


def _datasets(quick: bool):
    A, B, _ = datasets.cat_lion()
    yield "cat/lion (poses)", A, B
    A, B, _ = datasets.ict_face_collections(10 if quick else 20)
    yield f"ICT 2 identities x {len(A)} expressions (poses)", A, B
    A, B, _ = datasets.ict_identity_collections(8)
    yield "ICT 8 identities, neutral vs jawOpen 0.5 (bodies)", A, B
    if not quick:
        A, B, _ = datasets.ict_identity_collections(12, expression_a="jawOpen", expression_b="mouthLeft",
                                                    expression_b_weight=1.0)
        yield "ICT 12 identities, jawOpen vs mouthLeft (bodies)", A, B


def run(args, out) -> int:
    settings = MethodSettings()
    rows, picks, raw = [], [], []
    n_bases = 1 if args.quick else args.bases
    for name, A, B in _datasets(args.quick):
        cache = SpectralCache()
        rng = np.random.default_rng(0)
        bases = [(0, 0)] + [(int(rng.integers(len(A))), int(rng.integers(len(B)))) for _ in range(n_bases - 1)]
        for base in bases:
            da = shape_differences(A, base[0], settings, cache)
            db = shape_differences(B, base[1], settings, cache)
            row = [name, str(base)]
            rec = {"dataset": name, "base": base}
            for kind in KINDS:
                al = align_embeddings(da, db, kind, settings.beta, certify=False)
                acc = float(np.mean(al.procrustes.assignment == np.arange(len(A))))
                ch = chance_error(al.P, al.Q)
                row += [al.dimension, al.error, al.error / ch, acc]
                rec[kind] = {"dimension": al.dimension, "error": al.error, "chance": ch, "accuracy": acc}
            rows.append(row)
            r = match_collections(A, B, settings, cache=cache, initial_base=base, certify=False)
            acc = float(np.mean([a == b for a, b in r.matches]))
            picks.append([name, str(base), r.inner_product, acc, r.inner_product_reason])
            rec["auto"] = {"chosen": r.inner_product, "accuracy": acc, "reason": r.inner_product_reason}
            raw.append(rec)
    out.table("Conformal vs area embeddings at one base pair (one alignment round, no re-selection)",
              ["dataset", "base", "conf d", "conf e", "conf e/chance", "conf acc",
               "area d", "area e", "area e/chance", "area acc"], rows,
              note="e: normalized alignment error ||RP - QX|| / (||P|| + ||QX||) of unit-RMS embeddings; "
                   "chance: the same for a random assignment; acc: share matched right.")
    out.table("What auto keeps (full match_collections from that initial base pair)",
              ["dataset", "initial base", "chosen", "accuracy", "reason"], picks)
    out.record("rows", raw)
    return 0
