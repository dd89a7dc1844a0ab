"""Shared helpers of the matching experiments (robustness, extra_shapes, inner_products).

Ground truth is given as `partner` (n_A,): the index in B of the true partner of each
shape of A (-1: none). Accuracy is the share of A's shapes matched to their partner
(A is the smaller collection, or both have the same size).

The fixed-dimension pipeline (`match_fixed`) runs core.matching.match_collections with
its embedding + alignment step (core.matching.align_embeddings) replaced (its align=):
the (operator, distance) combination and the embedding dimension are given instead of
chosen, built from core.embedding / core.procrustes / core.shape_difference; MDS,
unit-RMS scaling, multi-start Procrustes rounding (no SDP certificate) as in core. The
base pair re-selection loop stays core's own, whatever rule it has at the time.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .datasets import REPO  # noqa: F401  (puts the checkout on sys.path)

from core.collection import Collection  # noqa: E402
from core.embedding import (classical_mds, common_dimension, frobenius_distance_matrix,  # noqa: E402
                            spd_distance_matrix)
from core.laplacian import SpectralCache  # noqa: E402
import core.matching as core_matching  # noqa: E402
from core.matching import MAX_DIMENSION  # noqa: E402
from core.procrustes import procrustes_match  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from core.shape_difference import ShapeDifferences, inverse_eigenvalues, shape_differences  # noqa: E402

INNER_PRODUCTS = ("auto", "conformal", "area")


# ---------------------------------------------------------------- bookkeeping

def add_common_arguments(parser) -> None:
    """--inner-product and --cache-dir, shared by the matching experiments."""
    parser.add_argument("--inner-product", choices=INNER_PRODUCTS, default=MethodSettings().inner_product,
                        help=f"shape differences used for matching (default: the MethodSettings default, "
                             f"{MethodSettings().inner_product!r})")
    parser.add_argument("--cache-dir", default=None,
                        help="also keep eigenbases on disk here (a re-run reuses them)")


def settings_from(args, **overrides) -> MethodSettings:
    """MethodSettings with args.inner_product (when present) and `overrides`."""
    kw = {}
    ip = getattr(args, "inner_product", None)
    if ip:
        kw["inner_product"] = ip
    kw.update(overrides)
    return MethodSettings(**kw)


def new_cache(args, settings: MethodSettings | None = None) -> SpectralCache:
    kind = (settings or MethodSettings()).laplacian
    return SpectralCache(kind, directory=getattr(args, "cache_dir", None))


def machine_note(seconds: float | None = None) -> str:
    """'command ...; OMP_NUM_THREADS=..; load average ..' (+ the time taken)."""
    cmd = " ".join([os.path.basename(sys.executable), "-m", "evaluation"] + sys.argv[1:])
    la = os.getloadavg()
    s = (f"command: `{cmd}`; OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}; "
         f"load average (1/5/15 min) {la[0]:.2f}/{la[1]:.2f}/{la[2]:.2f} on {os.cpu_count()} cpus")
    if seconds is not None:
        s += f"; took {seconds:.1f} s"
    return s


def core_version() -> dict:
    """git HEAD of the checkout and a hash of core/matching.py as it is on disk (the
    matching rule may change between commits; results.json says which one ran)."""
    import hashlib
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "core"], cwd=root, capture_output=True,
                               text=True, timeout=10).stdout.split("\n")
    except (OSError, subprocess.SubprocessError):
        head, dirty = "", []
    with open(os.path.join(root, "core", "matching.py"), "rb") as fh:
        h = hashlib.blake2b(fh.read(), digest_size=8).hexdigest()
    return {"git_head": head, "core_modified": [ln[3:] for ln in dirty if ln.strip()], "core_matching_hash": h}


def accuracy(matches, partner) -> float:
    """Share of the matches (i_A, j_B) with partner[i_A] == j_B, over len(matches)."""
    partner = np.asarray(partner)
    if not len(matches):
        return float("nan")
    return float(np.mean([partner[a] == b for a, b in matches]))


def is_true_pair(pair, partner) -> bool:
    return bool(np.asarray(partner)[pair[0]] == pair[1])


def identity_partner(n: int) -> np.ndarray:
    return np.arange(n)


def pct(x: float) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{100 * x:.2f}%"


def seeded_pairs(n_a: int, n_b: int, partner, count: int | None, seed: int,
                 balanced: bool = True) -> list[tuple[int, int]]:
    """Initial base pairs: all n_a * n_b (count None or >= all), else a seeded sample of
    `count`, half true pairs and half not when `balanced` (as far as they exist)."""
    allp = [(a, b) for a in range(n_a) for b in range(n_b)]
    if count is None or count >= len(allp):
        return allp
    rng = np.random.default_rng(seed)
    if not balanced:
        idx = rng.choice(len(allp), count, replace=False)
        return sorted(allp[i] for i in idx)
    true = [p for p in allp if is_true_pair(p, partner)]
    false = [p for p in allp if not is_true_pair(p, partner)]
    nt = min(len(true), (count + 1) // 2)
    nf = min(len(false), count - nt)
    pick = [true[i] for i in rng.choice(len(true), nt, replace=False)]
    pick += [false[i] for i in rng.choice(len(false), nf, replace=False)]
    return sorted(pick)


# ---------------------------------------------------------------- fixed-dimension pipeline

# name -> (operator, distance)
COMBINATIONS = {
    "area+SPD": ("area", "spd"),
    "area+Euclidean": ("area", "euclidean"),
    "conformal+Euclidean": ("conformal", "euclidean"),
    "conformal+SPD": ("conformal", "spd"),
}


def symmetric_conformal(diffs: ShapeDifferences) -> list[np.ndarray]:
    """The conformal operators made symmetric by the similarity S = D^(1/2) R D^(-1/2),
    restricted to the non-constant eigenfunctions (the zero rows/columns of R dropped).

    R = D^+ F^T D_N F (or D^+ Psi^T Pi^T W_N Pi Psi in the k2 limit), so S = D^(-1/2) F^T
    D_N F D^(-1/2) is symmetric positive (semi)definite, and since S1 S2^-1 = D^(1/2) R1 R2^-1
    D^(-1/2), the Riemannian SPD distance between S1 and S2 is the one defined by the
    eigenvalues of R1 R2^-1: the conformal+SPD distance depends on R only. Returns
    (k1 - n_zero, k1 - n_zero) matrices; S for the base shape is the identity."""
    dinv = inverse_eigenvalues(diffs.basis)
    keep = dinv > 0
    s = np.sqrt(dinv[keep])
    out = []
    for R in diffs.conformal:
        Rk = R[np.ix_(keep, keep)]
        S = (Rk / s[:, None]) * s[None, :]  # S_ij = sqrt(lam_i) R_ij / sqrt(lam_j)
        asym = np.linalg.norm(S - S.T) / max(np.linalg.norm(S), 1e-300)
        if asym > 1e-6:
            raise ValueError(f"conformal operator of base {diffs.base} is not similar to a symmetric "
                             f"one (relative asymmetry {asym:.2e})")
        out.append(0.5 * (S + S.T))
    return out


def distances(diffs: ShapeDifferences, combination: str) -> np.ndarray:
    """(n, n) distances between a collection's operators for one of COMBINATIONS."""
    operator, distance = COMBINATIONS[combination]
    if operator == "area":
        ops = diffs.area
    elif distance == "spd":
        ops = symmetric_conformal(diffs)
    else:
        ops = diffs.conformal
    return spd_distance_matrix(ops) if distance == "spd" else frobenius_distance_matrix(ops)


def _scaled(X: np.ndarray) -> np.ndarray:
    rms = np.sqrt((X ** 2).sum() / X.shape[1])
    return X / rms if rms > 0 else X


@dataclass
class FixedRun:
    """One match_fixed run: matches (i_A, j_B), the final base pair, its alignment error
    and dimension, the base pairs tried, the first round's matches (initial base pair, no
    re-selection) and the energy rule's d at each round's base pairs."""

    matches: list[tuple[int, int]]
    base_pair: tuple[int, int]
    error: float
    dimension: int
    history: list[tuple[int, int]]
    first_round_matches: list[tuple[int, int]]
    energy_dimensions: list[int] = field(default_factory=list)


class EmbeddingCache:
    """Shape differences (through core.matching's cache, by collection and base) and their
    MDS embeddings per (operator set, combination), each computed once."""

    def __init__(self, A: Collection, B: Collection, settings: MethodSettings, cache: SpectralCache):
        self.cols = (A, B)
        self.settings = settings
        self.cache = cache
        self._emb: dict = {}
        self.seconds = {"embedding": 0.0}

    def diffs(self, side: int, base: int) -> ShapeDifferences:
        """Shape differences of side 0 (A) or 1 (B) w.r.t. `base` (not cached here)."""
        return shape_differences(self.cols[side], base, self.settings, self.cache)

    def embedding(self, diffs: ShapeDifferences, combination: str) -> tuple[np.ndarray, np.ndarray]:
        """(coords (n, n), MDS eigenvalues (n,)) of one collection's differences."""
        key = (id(diffs), combination)
        if key not in self._emb:
            t0 = time.perf_counter()
            self._emb[key] = (diffs,) + classical_mds(distances(diffs, combination))  # keep diffs alive
            self.seconds["embedding"] += time.perf_counter() - t0
        return self._emb[key][1:]


def match_fixed(emb: EmbeddingCache, initial_base: tuple[int, int], combination: str,
                dimension: int | None, beta: float = 0.95) -> FixedRun:
    """Match emb's A and B (same size) with `combination` at a fixed embedding `dimension`
    (None: the energy rule with `beta`, capped like core.matching).

    Runs core.matching.match_collections (certify=False: multi-start rounding, no SDP)
    with only its embedding + alignment step replaced: distances by `combination`, MDS,
    the first `dimension` coordinates, unit-RMS scaling, core.procrustes.procrustes_match,
    error as core.matching's. Base pair re-selection and the final choice are core's."""
    A, B = emb.cols
    if len(A) != len(B):
        raise ValueError(f"match_fixed needs collections of the same size, got {len(A)} and {len(B)}")
    if dimension is not None and not 1 <= dimension <= len(A) - 1:
        raise ValueError(f"dimension {dimension} out of range for {len(A)} shapes (1..{len(A) - 1})")
    calls = []

    def align(diffs_small, diffs_large, inner_product, beta_, certify=False, **_):
        ca, ea = emb.embedding(diffs_small, combination)
        cb, eb = emb.embedding(diffs_large, combination)
        d_energy = common_dimension(ea, eb, beta, MAX_DIMENSION)
        d = d_energy if dimension is None else int(dimension)
        P, Q = _scaled(ca[:, :d].T), _scaled(cb[:, :d].T)
        res = procrustes_match(P, Q, certify=False)
        calls.append((res, d_energy))
        e = core_matching.normalized_error(P, Q, res)
        return core_matching.Alignment(inner_product, d, P, Q, res, e, score=e, starts=[res.assignment])

    settings = MethodSettings(**{**emb.settings.to_dict(), "inner_product": COMBINATIONS[combination][0],
                                 "beta": beta})
    r = core_matching.match_collections(A, B, settings, cache=emb.cache, initial_base=initial_base,
                                        certify=False, align=align)
    first = [(i, int(calls[0][0].assignment[i])) for i in range(len(A))]
    return FixedRun(list(r.matches), tuple(r.base_pair), float(r.alignment_error), int(r.dimension),
                    [tuple(h) for h in r.base_history], first, [c[1] for c in calls])
