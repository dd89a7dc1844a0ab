"""Robustness to the initial base pair (the thesis's Tables 4.1 / 4.2).

For every initial base pair (a, b) (or a seeded sample), core.matching.match_collections
(A, B, initial_base=(a, b), certify=False) is run; runs are split into corresponding
initial pairs (a and b are true partners) and non-corresponding ones, and for each group
we report the average matching accuracy, the average normalized alignment error e and
the share of runs whose re-selected final base pair is a true pair. One SpectralCache per
data set, so each eigenbasis is computed once.

Data sets: Sumner cat vs lion (10 poses each: 100 initial pairs) and two ICT FaceKit faces
x 20 expressions (400 initial pairs). The thesis's face set has 40 expressions; ICT gives
at most 28 one-sided ones (datasets.EXPRESSIONS), so the face row is not the same data.
Note on e: core.matching normalises by ||P|| + ||Q X|| after scaling both embeddings to
unit RMS norm; the thesis's e uses its own scaling, so compare e within this table only.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from core.matching import match_collections

from . import datasets
from .matching_eval import (accuracy, add_common_arguments, core_version, identity_partner, is_true_pair,
                            machine_note, new_cache, pct, seeded_pairs, settings_from)

DESCRIPTION = "Tables 4.1/4.2: accuracy, alignment error, re-selected base pair, for every initial base pair"

DATASETS = ("cat_lion", "ict_faces")

# the thesis's reference rows: (accuracy, e, share of final base pairs correct); None: not given
THESIS = {
    "cat_lion": {"label": "Sumner cat vs lion, 10 poses",
                 "true": (1.0, 0.195, 1.0), "false": (1.0, None, None)},
    "ict_faces": {"label": "face blend shapes, two faces x 40 expressions",
                  "true": (0.9988, 0.154, 1.0), "false": (0.9925, None, None)},
}


def add_arguments(p) -> None:
    add_common_arguments(p)
    p.add_argument("--datasets", nargs="+", choices=DATASETS, default=list(DATASETS))
    p.add_argument("--pairs", type=int, default=None,
                   help="a seeded sample of this many initial base pairs per data set, half corresponding "
                        "(default: all of them)")
    p.add_argument("--ict-expressions", type=int, default=20, help="expressions per ICT face (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pair sample")


def load(name: str, quick: bool, n_expressions: int):
    """(A, B, partner, label)."""
    if name == "cat_lion":
        A, B, _ = datasets.cat_lion()
        return A, B, identity_partner(len(A)), f"cat vs lion ({len(A)} poses)"
    n = 10 if quick else n_expressions
    A, B, _ = datasets.ict_face_collections(n)
    return A, B, identity_partner(len(A)), f"ICT faces ({n} expressions)"


def summarise(runs: list[dict]) -> tuple:
    """(n runs, mean accuracy, min accuracy, runs at 100%, mean e, share final base true)."""
    if not runs:
        return 0, float("nan"), float("nan"), 0, float("nan"), float("nan")
    acc = np.array([r["accuracy"] for r in runs])
    err = np.array([r["alignment_error"] for r in runs])
    fin = np.array([r["final_base_true"] for r in runs], float)
    n100 = int((acc >= 1 - 1e-12).sum())
    return len(runs), float(acc.mean()), float(acc.min()), n100, float(err.mean()), float(fin.mean())


def run(args, out) -> int:
    settings = settings_from(args)
    out.record("core_version", core_version())  # before the run: the code that runs
    rows, record = [], {}
    for name in args.datasets:
        t0 = time.perf_counter()
        A, B, partner, label = load(name, args.quick, args.ict_expressions)
        count = 4 if args.quick and args.pairs is None else args.pairs
        pairs = seeded_pairs(len(A), len(B), partner, count, args.seed)
        cache = new_cache(args, settings)
        runs = []
        for k, (a, b) in enumerate(pairs):
            t1 = time.perf_counter()
            r = match_collections(A, B, settings, cache=cache, initial_base=(a, b), certify=False)
            runs.append({
                "initial_base": [a, b], "initial_true": is_true_pair((a, b), partner),
                "accuracy": accuracy(r.matches, partner), "alignment_error": r.alignment_error,
                "final_base": list(r.base_pair), "final_base_true": is_true_pair(r.base_pair, partner),
                "inner_product": r.inner_product, "dimension": r.dimension,
                "base_history": [list(h) for h in r.base_history], "seconds": time.perf_counter() - t1,
            })
            if (k + 1) % 50 == 0:
                print(f"robustness: {label}: {k + 1}/{len(pairs)} pairs ({time.perf_counter() - t0:.0f} s)",
                      file=sys.stderr, flush=True)
        seconds = time.perf_counter() - t0
        record[name] = {"label": label, "n_pairs": len(pairs), "seconds": seconds,
                        "cache_stats": dict(cache.stats), "runs": runs}
        ref = THESIS[name]
        for kind, title in (("true", "corresponding"), ("false", "non-corresponding")):
            group = [r for r in runs if r["initial_true"] == (kind == "true")]
            n, macc, minacc, n100, merr, fin = summarise(group)
            ips = {ip: sum(r["inner_product"] == ip for r in group) for ip in ("conformal", "area")}
            dims = sorted({r["dimension"] for r in group})
            tacc, terr, tfin = ref[kind]
            rows.append([label, title, n, pct(macc), pct(minacc), f"{n100}/{n}", f"{merr:.4f}" if n else "n/a",
                         pct(fin), f"{ips['conformal']}/{ips['area']}", ",".join(map(str, dims)),
                         pct(tacc), "n/a" if terr is None else f"{terr:.3f}", pct(tfin) if tfin is not None else "n/a"])
        print(f"robustness: {label}: {len(pairs)} initial pairs in {seconds:.1f} s "
              f"(eigenbases {cache.stats['eigenbasis_n']} in {cache.stats['eigenbasis_s']:.1f} s)", flush=True)
    out.record("datasets", record)
    out.record("settings", settings.to_dict())
    total = sum(v["seconds"] for v in record.values())
    out.table(
        "Robustness to the initial base pair (thesis Tables 4.1/4.2)",
        ["data", "initial pairs", "runs", "mean accuracy", "min accuracy", "runs at 100%", "mean e",
         "final base pair true", "inner product (conf/area)", "d", "thesis accuracy", "thesis e",
         "thesis final base true"],
        rows,
        note=(f"match_collections(A, B, initial_base=(a, b), certify=False), inner_product="
              f"{settings.inner_product!r}, k1={settings.k1}, k2={'inf' if settings.k2 is None else settings.k2}. "
              "Thesis rows: cat vs lion 10 poses; its face row is two faces x 40 expressions "
              "(here ICT FaceKit, the count in the data column). e is core.matching's normalized alignment "
              "error (unit-RMS embeddings, divided by ||P|| + ||QX||): compare within the column, not with "
              "the thesis's. "
              + machine_note(total)),
    )
    return 0
