"""Search for the dense map between two single shapes, judged without ground truth.

A functional map fitted from descriptors alone (core.descriptor_map) is fragile between two
different characters: on cat/lion the same energy gives mean errors from 0.02 to 0.27
depending on the basis size it is solved at and on the descriptor family, and no fixed
choice is right for every pair. So several candidates are made and one is kept by a
criterion that needs no ground truth:

1. intrinsic candidates: the descriptor fit for each family (WKS, HKS) and each size k in
   SIZES, each refined by ZoomOut (core.intermap.zoomout) up to k_search functions, on a
   seeded sample of B's vertices (and of A's allowed images) to keep it cheap;
2. aligned candidates: for the best few, the similarity transform (rotation with det +1,
   uniform scale, translation) that best carries B's sampled vertices onto their images,
   fitted robustly (trimmed least squares), then B's vertices to their nearest A vertices
   in that alignment, refined by ZoomOut in the same way. The alignment is computed from
   the intrinsic map, so it turns with the shapes (a turned target gives the same map); it
   is proper (no reflection), so it cannot keep a mirror-flipped map; and the nearest
   neighbours in 3-D repair the parts that an intrinsic map gets wrong between shapes of
   different proportions (cat/lion pose 05: 0.11-0.19 intrinsic, 0.020 aligned);
3. modal candidates (when the displacement magnitudes of localized vibration modes are
   given, core.modal): each mode moves one part (a leg one way, the tail, the head), and
   the same part of two different animals moves in the same way, in any pose: through the
   true lion -> cat map the magnitudes of matched modes correlate at 0.92-0.94 even when
   the two are posed differently. Through the best candidates' maps the modes of B are
   paired one-to-one with those of A (the assignment maximising the summed correlation;
   pairs under MODE_MATCH_MIN dropped), the paired magnitudes join WKS as descriptors, the
   fit and ZoomOut run again at MODAL_SIZES, and the pairing is redone through the best
   new map until it stops changing. A map that is only roughly right pairs the parts right,
   and the paired parts then pull it right (with the oracle pairing, cat-reference / lion-05
   goes from 0.16 to 0.027; paired through the candidates' maps, the pairs found are all
   right but the fits at different sizes range 0.03-0.15, so the criterion decides).
4. the criterion, `spectral_residual`: the share of the energy of A's first k_search
   eigenfunctions, pulled back to B through the candidate's vertex map, that B's first
   k_search eigenfunctions cannot represent. A map that is smooth and onto pulls smooth
   functions back to smooth functions (residual small); flipped or torn parts pull back
   discontinuities (residual large). On cat/lion (three poses, 24 intrinsic candidates
   each) it ranks candidates with Spearman 0.68-0.85 against the true error and picks the
   best one in two poses of three.
   The N_RESCORED best by this sampled residual are then read again on every vertex of B
   (one ZoomOut iteration at k_search) and judged by the same residual there: the sampled
   one is noisy between close candidates (cat-reference / lion-05: rank correlation with the
   true error -0.12 sampled, 0.16 on every vertex; the kept map 0.119 -> 0.057).
The intrinsic alone wins where the two shapes are posed differently (the alignment is then
a poor guess), the aligned one where they stand alike; the criterion decides per pair.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from . import descriptors, intermap
from .descriptor_map import DescriptorSystem
from .laplacian import SpectralBasis
from .mesh import Mesh

SIZES = (6, 8, 10, 12, 15, 20, 25, 30)
FAMILIES = ("wks", "hks")
K_SEARCH = 50            # ZoomOut size of the candidates and of the criterion
ZOOMOUT_STEP = 5
SAMPLES_B = 1200         # B vertices the candidates are refined and judged on
SAMPLES_A = 2000         # A vertices they may map to during the search
N_ALIGNED = 3            # intrinsic candidates that also get an aligned variant
ALIGN_KEEP = 0.6         # share of points the trimmed similarity fit keeps
ALIGN_ROUNDS = 10
K_ALIGNED_START = 20     # size of the functional map read from an aligned nearest-neighbour map
MODAL_STARTS = 2         # best candidates the modal descriptors are matched through
MODAL_ROUNDS = 2         # re-matchings of the modes through the map they gave
MODAL_SIZES = (8, 10, 12, 15)
MODE_MATCH_MIN = 0.5     # a mode pair is used when its magnitudes correlate at least this much
N_RESCORED = 6           # best candidates judged again on every vertex of B


@dataclass
class MapCandidate:
    """name ("wks k=10", "hks k=8 + aligned"); C (k_search, k_search) A -> B functions after
    ZoomOut; vertex (n_samples,) the A vertex of each sampled B vertex; residual: the
    criterion on the samples (lower is better); size: the descriptor fit's basis size;
    full_residual: the criterion on every vertex of B (the rescored candidates only)."""

    name: str
    C: np.ndarray
    vertex: np.ndarray
    residual: float
    size: int = 0
    aligned: bool = False
    full_residual: float | None = None

    def to_json(self) -> dict:
        return {"name": self.name, "residual": float(self.residual), "size": int(self.size),
                "aligned": bool(self.aligned),
                "full_residual": None if self.full_residual is None else float(self.full_residual)}


@dataclass
class SearchResult:
    """best: the kept MapCandidate; candidates: all of them, in the order made; samples_B:
    the B vertices they were judged on; C_full (k_search, k_search) and vertex_full (n_B,):
    the kept candidate's functional map and vertex map re-read on every vertex of B;
    timings_s: seconds of the descriptor fits, the alignments, the candidates' ZoomOut and
    the full-resolution rescoring."""

    best: MapCandidate
    candidates: list
    samples_B: np.ndarray
    C_full: np.ndarray | None = None
    vertex_full: np.ndarray | None = None
    timings_s: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"best": self.best.to_json(), "candidates": [c.to_json() for c in self.candidates],
                "n_samples_B": int(len(self.samples_B)),
                "timings_s": {k: float(v) for k, v in self.timings_s.items()}}


def spectral_residual(pulled: np.ndarray, phi_B: np.ndarray, weights: np.ndarray) -> float:
    """Share of the (mean-removed) energy of the pulled-back functions `pulled` (n, k) =
    phi_A[T] that the span of phi_B (n, k) misses, in the weights (n,) (B's areas, summing
    to 1); the constant function (column 0) is left out. 0 for a map whose pulled-back
    basis B's basis represents exactly; 1 when nothing is represented (or all collapsed)."""
    coef = phi_B.T @ (weights[:, None] * pulled)
    miss = pulled[:, 1:] - phi_B @ coef[:, 1:]
    centred = pulled[:, 1:] - (weights @ pulled[:, 1:])[None, :]
    total = float(np.sum(weights[:, None] * centred ** 2))
    if total <= 1e-300:
        return 1.0
    return min(float(np.sum(weights[:, None] * miss ** 2)) / total, 1.0)


def similarity_alignment(X: np.ndarray, Y: np.ndarray, keep: float = ALIGN_KEEP,
                         rounds: int = ALIGN_ROUNDS) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) with R a rotation (det +1): s R x + t ~ y for the rows of X, Y (n, 3),
    by least squares (Umeyama) on the share `keep` of pairs with the smallest residuals,
    re-chosen `rounds` times (trimmed least squares: wrong parts of a map do not pull the fit)."""
    w = np.ones(len(X))
    s, R, t = 1.0, np.eye(3), np.zeros(3)
    for _ in range(rounds):
        ww = w / w.sum()
        mx, my = ww @ X, ww @ Y
        Xc, Yc = X - mx, Y - my
        U, sig, Vt = np.linalg.svd((Xc * ww[:, None]).T @ Yc)
        D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)) or 1.0)])
        R = (U @ D @ Vt).T
        var = float(np.sum(ww[:, None] * Xc ** 2))
        s = float(np.trace(np.diag(sig) @ D)) / max(var, 1e-300)
        t = my - s * R @ mx
        r = np.linalg.norm(s * X @ R.T + t - Y, axis=1)
        w_new = (r <= np.quantile(r, keep)).astype(float)
        if np.array_equal(w_new, w):
            break
        w = w_new
    return s, R, t


def _zoomed(C: np.ndarray, phi_A, phi_B_s, w_B, k_search, cand_A, t: dict) -> tuple[np.ndarray, np.ndarray, float]:
    t0 = time.perf_counter()
    C, T = intermap.zoomout(C, phi_A, phi_B_s, w_B, k_search, ZOOMOUT_STEP, candidates_A=cand_A)
    t["zoomout"] += time.perf_counter() - t0
    return C, T, spectral_residual(phi_A[T, :k_search], phi_B_s[:, :k_search], w_B)


def family_descriptors(basis: SpectralBasis, family: str) -> np.ndarray:
    """(nw, 50) the family's signature ("wks" or "hks"), every second of N_DESCRIPTORS columns."""
    if family == "wks":
        return descriptors.wave_kernel_signature(basis)[:, ::2]
    if family == "hks":
        return descriptors.heat_kernel_signature(basis)[:, ::2]
    raise ValueError(f"unknown descriptor family {family!r} (use 'wks' or 'hks')")


def _standardized(f: np.ndarray) -> np.ndarray:
    """Rows of f (m, n) at zero mean and unit standard deviation."""
    f = f - f.mean(1, keepdims=True)
    return f / np.maximum(f.std(1, keepdims=True), 1e-300)


def matched_modes(mag_A: np.ndarray, mag_B: np.ndarray, vertex: np.ndarray, samples_B: np.ndarray,
                  min_corr: float = MODE_MATCH_MIN) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(modes of B, modes of A, correlations): the one-to-one pairing of the displacement
    magnitudes mag_A (m_A, n_A), mag_B (m_B, n_B) (per original vertex) that maximises the
    summed correlation of each B mode with an A mode read through the map `vertex` (the A
    vertex of each B vertex in samples_B), keeping pairs that correlate at least min_corr."""
    from scipy.optimize import linear_sum_assignment

    zb = _standardized(mag_B[:, samples_B])
    za = _standardized(mag_A[:, vertex])
    corr = zb @ za.T / zb.shape[1]
    rb, ra = linear_sum_assignment(-corr)
    keep = corr[rb, ra] >= min_corr
    return rb[keep], ra[keep], corr[rb, ra][keep]


def _on_welded(basis: SpectralBasis, f: np.ndarray) -> np.ndarray:
    """(nw, m) the rows of f (m, n_original) at each welded vertex's first original vertex."""
    op = basis.operator
    rep = np.zeros(op.n_welded, np.int64)
    rep[op.weld[::-1]] = np.arange(len(op.weld))[::-1]
    return f[:, rep].T


def search_map(mesh_A: Mesh, mesh_B: Mesh, basis_A: SpectralBasis, basis_B: SpectralBasis, *,
               sizes=SIZES, families=FAMILIES, k_search: int = K_SEARCH, n_aligned: int = N_ALIGNED,
               samples_A: int = SAMPLES_A, samples_B: int = SAMPLES_B, seed: int = 0,
               modes_A: np.ndarray | None = None, modes_B: np.ndarray | None = None,
               n_rescored: int = N_RESCORED, progress=None) -> SearchResult:
    """The candidates of the module docstring and the one kept: of the n_rescored with the
    lowest sampled residual, the one with the lowest residual on every vertex of B.
    basis_A, basis_B: eigenbases of mesh_A, mesh_B with at least k_search (and
    descriptors.DESCRIPTOR_EIGENPAIRS) functions; modes_A (m_A, n_A), modes_B (m_B, n_B):
    displacement magnitudes of localized vibration modes per original vertex
    (core.modal.mode_magnitudes), for the modal candidates (none when None). Maps go from
    B's vertices to A's."""
    from .correspondence import sample_rows
    from .pointmap import used_vertices, vertex_mass
    from .progress import report

    k_search = int(min(k_search, basis_A.k, basis_B.k))
    t = {"descriptor_fits": 0.0, "alignment": 0.0, "zoomout": 0.0, "mode_matching": 0.0, "rescoring": 0.0}
    phi_A, phi_B = basis_A.on_vertices(), basis_B.on_vertices()
    mass_B = vertex_mass(basis_B)
    used_A = used_vertices(mesh_A)
    sB = sample_rows(mesh_B.n_vertices, seed, samples_B)
    cand_A = used_A[sample_rows(len(used_A), seed + 1, samples_A)]
    phi_Bs = phi_B[sB]
    w_B = mass_B[sB] / mass_B[sB].sum()
    cands = []
    modal = modes_A is not None and modes_B is not None
    steps = len(families) * len(sizes) + n_aligned + (MODAL_STARTS * MODAL_ROUNDS * len(MODAL_SIZES) if modal else 0) + 1
    systems = {}
    for fam in families:
        t0 = time.perf_counter()
        system = systems[fam] = DescriptorSystem(basis_A, basis_B, family_descriptors(basis_A, fam),
                                                 family_descriptors(basis_B, fam), min(max(sizes), k_search))
        t["descriptor_fits"] += time.perf_counter() - t0
        for k in sizes:
            t0 = time.perf_counter()
            C0 = system.solve(k)
            t["descriptor_fits"] += time.perf_counter() - t0
            C, T, r = _zoomed(C0, phi_A, phi_Bs, w_B, k_search, cand_A, t)
            cands.append(MapCandidate(f"{fam} k={C0.shape[0]}", C, T, r, C0.shape[0]))
            report(progress, "two shapes: map search", len(cands) / steps)
    tree_A = cKDTree(mesh_A.vertices[used_A])
    for c in sorted(cands, key=lambda c: c.residual)[:n_aligned]:
        t0 = time.perf_counter()
        s, R, tr = similarity_alignment(mesh_B.vertices[sB], mesh_A.vertices[c.vertex])
        T1 = used_A[tree_A.query(s * mesh_B.vertices[sB] @ R.T + tr)[1]]
        k0 = min(K_ALIGNED_START, k_search)
        C0 = phi_Bs[:, :k0].T @ (w_B[:, None] * phi_A[T1, :k0])
        t["alignment"] += time.perf_counter() - t0
        C, T, r = _zoomed(C0, phi_A, phi_Bs, w_B, k_search, cand_A, t)
        cands.append(MapCandidate(c.name + " + aligned", C, T, r, c.size, True))
        report(progress, "two shapes: map search", len(cands) / steps)
    if modal:
        t0 = time.perf_counter()
        wks = systems.get("wks") or DescriptorSystem(basis_A, basis_B, family_descriptors(basis_A, "wks"),
                                                     family_descriptors(basis_B, "wks"), max(MODAL_SIZES))
        t["descriptor_fits"] += time.perf_counter() - t0
        for start in sorted(cands, key=lambda c: c.residual)[:MODAL_STARTS]:
            T, used = start.vertex, None
            for _ in range(MODAL_ROUNDS):
                t0 = time.perf_counter()
                rb, ra, _ = matched_modes(modes_A, modes_B, T, sB)
                t["mode_matching"] += time.perf_counter() - t0
                pairs = sorted(zip(rb.tolist(), ra.tolist()))
                if len(rb) == 0 or pairs == used:  # no modes, or the same pairs as the last round
                    break
                used = pairs
                t0 = time.perf_counter()
                system = wks.extended(_on_welded(basis_A, modes_A[ra]), _on_welded(basis_B, modes_B[rb]),
                                      max(MODAL_SIZES))
                t["descriptor_fits"] += time.perf_counter() - t0
                made = []
                for k in MODAL_SIZES:
                    t0 = time.perf_counter()
                    C0 = system.solve(k)
                    t["descriptor_fits"] += time.perf_counter() - t0
                    C, T2, r = _zoomed(C0, phi_A, phi_Bs, w_B, k_search, cand_A, t)
                    made.append(MapCandidate(f"{len(rb)} modes + wks k={C0.shape[0]} (through {start.name})",
                                             C, T2, r, C0.shape[0]))
                    report(progress, "two shapes: map search", len(cands) / steps)
                cands.extend(made)
                T = min(made, key=lambda c: c.residual).vertex
    t0 = time.perf_counter()
    full = {}
    phi_Ak, phi_Bk = phi_A[:, :k_search], phi_B[:, :k_search]
    for c in sorted(cands, key=lambda c: c.residual)[:max(int(n_rescored), 1)]:
        C = c.C  # one ZoomOut iteration at k_search on every vertex of B, then the criterion there
        T = intermap.pointwise_map(C, phi_Ak, phi_Bk, candidates_A=used_A)
        C = phi_Bk.T @ (mass_B[:, None] * phi_Ak[T])
        T = intermap.pointwise_map(C, phi_Ak, phi_Bk, candidates_A=used_A)
        c.full_residual = spectral_residual(phi_Ak[T], phi_Bk, mass_B)
        full[id(c)] = (phi_Bk.T @ (mass_B[:, None] * phi_Ak[T]), T)
        report(progress, "two shapes: map search", 1.0)
    t["rescoring"] = time.perf_counter() - t0
    best = min((c for c in cands if c.full_residual is not None), key=lambda c: c.full_residual)
    return SearchResult(best, cands, sB, *full[id(best)], t)
