"""Area vs conformal shape differences, SPD vs Euclidean distance: accuracy vs embedding
dimension d (fixed d instead of the energy rule).

Four (operator, distance) combinations on the MDS embedding (evaluation.matching_eval.
match_fixed; everything else as core.matching: unit-RMS scaling, multi-start Procrustes
rounding without the SDP, base pair re-selection):
- area+SPD            the thesis's choice for area operators (Riemannian, Bhatia eq. 6.14)
- area+Euclidean      Frobenius distance between the V's
- conformal+Euclidean the thesis's choice for conformal operators (Frobenius between the R's)
- conformal+SPD       R is not symmetric, but it is similar to the symmetric positive
  (semi)definite S = D^(1/2) R D^(-1/2) (the constant eigenfunctions' zero rows/columns
  dropped); the Riemannian distance of the S's is defined by the eigenvalues of R1 R2^-1,
  so it is a distance on the R's themselves (matching_eval.symmetric_conformal).
Data: a pose-varying pair (cat vs lion, 10 poses) and a body-varying pair (ICT FaceKit,
several identities in one expression on each side: datasets.ict_identity_collections).
Accuracy is averaged over a seeded sample of initial base pairs (half corresponding).
MDS of n shapes has at most n - 1 dimensions: larger d are left out ("-").
"""
from __future__ import annotations

import time

import numpy as np

from . import datasets
from .matching_eval import (COMBINATIONS, EmbeddingCache, accuracy, core_version, identity_partner, is_true_pair,
                            machine_note, match_fixed, new_cache, seeded_pairs, settings_from)
from .report import pyplot

DESCRIPTION = "area vs conformal differences, SPD vs Euclidean distance: accuracy vs embedding dimension"

DATASETS = ("cat_lion", "ict_identities")
BETA = 0.95


def add_arguments(p) -> None:
    p.add_argument("--datasets", nargs="+", choices=DATASETS, default=list(DATASETS))
    p.add_argument("--combinations", nargs="+", choices=list(COMBINATIONS), default=list(COMBINATIONS))
    p.add_argument("--dimensions", type=int, nargs="+", default=None, help="fixed d values (default 2..10)")
    p.add_argument("--pairs", type=int, default=None,
                   help="initial base pairs per data set, half corresponding (default 8)")
    p.add_argument("--identities", type=int, default=12,
                   help="ICT identities per side of the body-varying pair (default 12, so d up to 10 exists)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial pair sample")
    p.add_argument("--cache-dir", default=None, help="also keep eigenbases on disk here")


def load(name: str, quick: bool, n_identities: int):
    if name == "cat_lion":
        A, B, _ = datasets.cat_lion()
        return A, B, f"cat vs lion ({len(A)} poses)"
    n = 8 if quick else n_identities
    A, B, _ = datasets.ict_identity_collections(n_identities=n)
    return A, B, f"ICT identities ({n}, neutral vs jawOpen 0.5)"


def run(args, out) -> int:
    settings = settings_from(args)
    out.record("core_version", core_version())  # before the run: the code that runs
    dims = args.dimensions or ([2, 4, 6] if args.quick else list(range(2, 11)))
    n_pairs = args.pairs or (2 if args.quick else 8)
    t_all = time.perf_counter()
    results = {}
    rows_final, rows_first, rows_energy = [], [], []
    for name in args.datasets:
        t0 = time.perf_counter()
        A, B, label = load(name, args.quick, args.identities)
        partner = identity_partner(len(A))
        pairs = seeded_pairs(len(A), len(B), partner, n_pairs, args.seed)
        emb = EmbeddingCache(A, B, settings, new_cache(args, settings))
        res = {"label": label, "pairs": pairs, "combinations": {}}
        for combo in args.combinations:
            per = {}
            for d in dims + [None]:
                if d is not None and d > len(A) - 1:
                    continue
                runs = [match_fixed(emb, p, combo, d, BETA) for p in pairs]
                per["energy" if d is None else d] = {
                    "accuracy": float(np.mean([accuracy(r.matches, partner) for r in runs])),
                    "first_round_accuracy": float(np.mean([accuracy(r.first_round_matches, partner) for r in runs])),
                    "final_base_true": float(np.mean([is_true_pair(r.base_pair, partner) for r in runs])),
                    "error": float(np.mean([r.error for r in runs])),
                    "dimensions": [r.dimension for r in runs],
                    "energy_dimension_at_initial_base": [r.energy_dimensions[0] for r in runs],
                }
            res["combinations"][combo] = per
            en = per["energy"]
            cells = lambda key: [f"{per[d][key]:.3f}" if d in per else "-" for d in dims]  # noqa: E731
            rows_final.append([label, combo] + cells("accuracy") + [f"{en['accuracy']:.3f}"])
            rows_first.append([label, combo] + cells("first_round_accuracy") + [f"{en['first_round_accuracy']:.3f}"])
            d0 = en["energy_dimension_at_initial_base"]
            dfin = en["dimensions"]
            rows_energy.append([label, combo, f"{min(d0)}-{max(d0)} (median {np.median(d0):g})",
                                f"{min(dfin)}-{max(dfin)} (median {np.median(dfin):g})", f"{en['accuracy']:.3f}"])
            print(f"inner_products: {label} {combo} done ({time.perf_counter() - t0:.1f} s)", flush=True)
        res["seconds"] = time.perf_counter() - t0
        res["seconds_by_stage"] = dict(emb.seconds)
        results[name] = res
    seconds = time.perf_counter() - t_all
    out.record("datasets", results)
    out.record("dimensions", dims)
    out.record("settings", settings.to_dict())
    headers = ["data", "combination"] + [f"d={d}" for d in dims] + [f"energy rule (beta={BETA})"]
    common = (f"Mean over {n_pairs} seeded initial base pairs per data set (half corresponding); "
              f"k1={settings.k1}, k2={'inf' if settings.k2 is None else settings.k2}; Procrustes by multi-start "
              "rounding (no SDP).")
    out.table("Matching accuracy vs embedding dimension (with base pair re-selection)", headers, rows_final,
              note=common + " '-': d > n - 1 (MDS of n shapes has n - 1 dimensions).")
    out.table("Matching accuracy vs embedding dimension, first round only (initial base pair, no re-selection)",
              headers, rows_first, note=common)
    out.table(f"Where the energy rule (beta={BETA}, both collections, capped at 10) puts d", 
              ["data", "combination", "d at the initial base pairs", "d at the final base pairs",
               "accuracy with it"], rows_energy, note=machine_note(seconds))
    plot(results, dims, out.figure_path("accuracy_vs_dimension"))
    return 0


def plot(results: dict, dims: list[int], path) -> None:
    plt = pyplot()
    names = list(results)
    fig, axes = plt.subplots(1, len(names), figsize=(5.5 * len(names), 4.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        res = results[name]
        for k, (combo, per) in enumerate(res["combinations"].items()):
            ds = [d for d in dims if d in per]
            # overlapping curves stay visible: decreasing marker sizes, distinct line styles
            line, = ax.plot(ds, [per[d]["accuracy"] for d in ds], marker="os^D"[k % 4], markersize=10 - 2 * (k % 4),
                            linestyle=("-", "--", "-.", ":")[k % 4], linewidth=2.5 - 0.4 * (k % 4), label=combo)
            en = per["energy"]
            ax.plot([np.median(en["dimensions"])], [en["accuracy"]], marker="*", markersize=14,
                    color=line.get_color(), linestyle="none")
        ax.set_title(res["label"])
        ax.set_xlabel("embedding dimension d (star: energy rule, median d)")
        ax.set_ylabel("matching accuracy")
        ax.set_ylim(-0.02, 1.04)
        ax.set_xticks(dims)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
