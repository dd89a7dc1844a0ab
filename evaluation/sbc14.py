"""Matching accuracy of SBC14 vs ours for collection sizes 5, 10, 20, 40 on the ICT faces.

    .venv/bin/python -m evaluation sbc14 [--quick] [--draws K] [--sizes 5 10 20 40]

Data: two ICT FaceKit identities x n expressions (datasets.ict_face_collections). The
expressions of a draw are a seeded random subset of EXPRESSIONS_40 (below, fixed order);
side B's shapes are put in a seeded random order (and its vertices shuffled) so that nothing
can lean on indices; both methods get the same seeded random initial base pair.
Ours: core.matching.match_collections with the default MethodSettings (seed = draw), except
that collections of more than --certify-max-n (default 20) shapes are matched with
certify=False (multi-start rounding only, no PM-SDP certificate on the final round): at n = 40
the energy rule gives d = 10 and the certificate alone took 838 s of an 883 s match (one draw,
load average ~8; accuracy 100 % with it). SBC14: evaluation.sbc14_baseline (diffusion maps of
the conformal shape-difference distances + affine CPD + linear assignment) from the same random
initial base pair as ours (SBC14 has no base re-selection), and, to separate the base choice
from the alignment, from a true base pair (A's initial base shape and its partner), with the
identity CPD start (as published) and with every sign-flip start (a stronger variant).
Accuracy = share of A's shapes matched to their true partner.
Thesis (A. Cohen 2020): SBC14 35 / 36 / 63 / 90 % at 20 / 25 / 35 / 40 shapes; its method
above 99.4 % (99.88 % at 40).
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from . import datasets, matching_eval
from .sbc14_baseline import sbc14_match

DESCRIPTION = "matching accuracy vs SBC14 (diffusion maps + affine CPD) for 5-40 ICT faces"

# the 28 of datasets.EXPRESSIONS, then one side of each L/R pair not used there, then the
# mirror partners (of expressions already in) with the largest deltas: 33 names avoid both
# sides of a pair, 40 cannot. PupilDilate_* is left out (no motion on the face region).
EXPRESSIONS_40 = tuple(datasets.EXPRESSIONS) + (
    "eyeLookIn_L", "eyeLookOut_R", "eyeLookUp_L", "eyeWide_R",
    "mouthRight", "jawRight", "mouthSmile_R", "cheekPuff_R", "noseSneer_R", "mouthStretch_R",
    "mouthUpperUp_L", "mouthDimple_R",
)
assert len(set(EXPRESSIONS_40)) == 40

SIZES = (5, 10, 20, 40)
DRAWS = 3
QUICK_SIZES = (5, 10)
QUICK_DRAWS = 1
# thesis numbers (%), METHOD.md "Reference figures"
THESIS_SBC14 = {20: 35.0, 25: 36.0, 35: 63.0, 40: 90.0}
THESIS_OURS = {40: 99.88}
# (label, inner product, CPD starts, base pair: "initial" = the random one ours starts from,
# "true" = A's initial base shape and its true partner in B)
VARIANTS = (("SBC14", "conformal", "identity", "initial"),
            ("SBC14, true base pair", "conformal", "identity", "true"),
            ("SBC14, true base pair + sign starts", "conformal", "signs", "true"))
CERTIFY_MAX_N = 20  # larger collections: match_collections(certify=False), see module docstring


def add_arguments(parser) -> None:
    parser.add_argument("--draws", type=int, default=None, help=f"seeded draws per size (default {DRAWS}; quick {QUICK_DRAWS})")
    parser.add_argument("--certify-max-n", type=int, default=CERTIFY_MAX_N,
                        help=f"largest collection matched with the PM-SDP certificate (default {CERTIFY_MAX_N})")
    parser.add_argument("--sizes", type=int, nargs="+", default=None,
                        help=f"collection sizes (default {' '.join(map(str, SIZES))}; quick {' '.join(map(str, QUICK_SIZES))})")


def draw_collections(n: int, draw: int):
    """(A, B, truth_b, base, names): A shape i <-> B shape j with truth_b[j] == i; base an
    initial base pair; all seeded by (n, draw)."""
    from core.collection import Collection

    if not 2 <= n <= len(EXPRESSIONS_40):
        raise ValueError(f"collection size must be in [2, {len(EXPRESSIONS_40)}], got {n}")
    rng = np.random.default_rng(10_000 + 100 * n + draw)
    pick = np.sort(rng.choice(len(EXPRESSIONS_40), n, replace=False))
    names = [EXPRESSIONS_40[i] for i in pick]
    A, B0, _ = datasets.ict_face_collections(expressions=names, seed=draw)
    order = rng.permutation(n)  # B shape j is expression order[j]
    B = Collection([B0.shapes[k] for k in order], [], name=B0.name)
    base = (int(rng.integers(n)), int(rng.integers(n)))
    return A, B, order, base, names


def accuracy(matches, truth_b) -> float:
    """Share of matches (a, b) with truth_b[b] == a (truth_b a permutation: B shape -> A shape)."""
    return matching_eval.accuracy(matches, np.argsort(truth_b))  # partner of A's shape a: argsort


def _fmt(accs) -> str:
    a = 100 * np.asarray(accs)
    return f"{a.mean():.1f} (min {a.min():.0f})" if len(a) > 1 else f"{a.mean():.1f}"


def run(args, out) -> int:
    from core.laplacian import SpectralCache
    from core.matching import match_collections
    from core.settings import MethodSettings

    datasets.data_dir("ict_facekit")
    sizes = tuple(args.sizes or (QUICK_SIZES if args.quick else SIZES))
    draws = int(args.draws or (QUICK_DRAWS if args.quick else DRAWS))
    t_start = time.perf_counter()
    rows_detail, per_size = [], {}
    raw = []
    for n in sizes:
        for draw in range(draws):
            A, B, truth_b, base, names = draw_collections(n, draw)
            settings = MethodSettings(seed=draw)
            cache = SpectralCache(settings.laplacian)
            certify = n <= args.certify_max_n
            t0 = time.perf_counter()
            ours = match_collections(A, B, settings, cache=cache, initial_base=base, certify=certify)
            t_ours = time.perf_counter() - t0
            true_base = (base[0], int(np.flatnonzero(truth_b == base[0])[0]))
            rec = {"n": n, "draw": draw, "expressions": names, "b_order": truth_b, "initial_base": base,
                   "ours": {"accuracy": accuracy(ours.matches, truth_b), "matches": ours.matches,
                            "dimension": ours.dimension, "inner_product": ours.inner_product,
                            "base_pair": ours.base_pair, "seconds": t_ours, "certify": certify}}
            for label, ip, starts, which in VARIANTS:
                t0 = time.perf_counter()
                sb = sbc14_match(A, B, settings, base_pair=base if which == "initial" else true_base, cache=cache,
                                 inner_product=ip, starts=starts)
                rec[label] = {"accuracy": accuracy(sb.matches, truth_b), "matches": sb.matches,
                              "dimension": sb.dimension, "seconds": time.perf_counter() - t0,
                              "cpd_iterations": sb.cpd.iterations}
            raw.append(rec)
            per_size.setdefault(n, []).append(rec)
            rows_detail.append([n, draw, f"{base}", f"{100 * rec['ours']['accuracy']:.0f}",
                                f"{ours.dimension} {ours.inner_product[:4]}{'' if certify else ', no cert.'}",
                                f"{t_ours:.1f}"]
                               + [f"{100 * rec[v[0]]['accuracy']:.0f}" for v in VARIANTS]
                               + [str(rec[VARIANTS[0][0]]["dimension"])])
            print(f"sbc14: n={n} draw={draw} base={base} ours {100 * rec['ours']['accuracy']:.0f}% "
                  f"({t_ours:.1f} s) " + " ".join(f"{v[0]} {100 * rec[v[0]]['accuracy']:.0f}%" for v in VARIANTS),
                  file=sys.stderr, flush=True)
    elapsed = time.perf_counter() - t_start
    load = os.getloadavg()
    cmd = out.results["command"]
    rows = []
    for n, recs in per_size.items():
        rows.append([n, len(recs), _fmt([r["ours"]["accuracy"] for r in recs])]
                    + [_fmt([r[v[0]]["accuracy"] for r in recs]) for v in VARIANTS]
                    + [f"{THESIS_SBC14[n]:.0f}" if n in THESIS_SBC14 else "-",
                       f"{THESIS_OURS[n]:.2f}" if n in THESIS_OURS else "> 99.4" if n >= 20 else "-"])
    note = (f"Accuracy in % (mean over draws, min). Thesis SBC14 reference: 35 / 36 / 63 / 90 % at "
            f"20 / 25 / 35 / 40 shapes; thesis method > 99.4 %. Expressions: seeded subsets of EXPRESSIONS_40 "
            f"(evaluation/sbc14.py). `{cmd}`: {elapsed:.0f} s, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, "
            f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}.")
    note += (f" Ours without the PM-SDP certificate for n > {args.certify_max_n}."
             if any(n > args.certify_max_n for n in per_size) else "")
    out.table("Matching accuracy: ours vs SBC14 (ICT faces, two identities x n expressions)",
              ["n", "draws", "ours %"] + [f"{v[0]} %" for v in VARIANTS] + ["thesis SBC14 %", "thesis ours %"],
              rows, note)
    out.table("Per draw",
              ["n", "draw", "initial base", "ours %", "ours d, kind", "ours s"]
              + [f"{v[0]} %" for v in VARIANTS] + ["SBC14 d"], rows_detail)
    out.record("draws", raw)
    out.record("expressions_40", list(EXPRESSIONS_40))
    out.record("seconds", elapsed)
    out.record("load_average", load)
    plot(per_size, out.figure_path("accuracy_vs_n"))
    return 0


def plot(per_size: dict, path) -> None:
    from .report import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5.2))
    ns = sorted(per_size)
    series = [("ours", "ours", "o")] + [(v[0], v[0], "s^v"[i % 3]) for i, v in enumerate(VARIANTS)]
    for k, (label, key, marker) in enumerate(series):
        acc = [100 * np.array([r[key]["accuracy"] for r in per_size[n]]) for n in ns]
        mean = np.array([a.mean() for a in acc])
        lo = mean - [a.min() for a in acc]
        hi = [a.max() for a in acc] - mean
        x = np.array(ns, float) + 0.35 * (k - (len(series) - 1) / 2)  # side by side
        ax.errorbar(x, mean, yerr=[lo, hi], marker=marker, capsize=3, label=label)
    tn = sorted(THESIS_SBC14)
    ax.plot(tn, [THESIS_SBC14[n] for n in tn], "k--x", label="thesis: SBC14")
    ax.plot(list(THESIS_OURS), list(THESIS_OURS.values()), "k*", markersize=10, label="thesis: its method")
    ax.set_xlabel("collection size n (shapes per side)")
    ax.set_ylabel("matching accuracy (%)")
    ax.set_ylim(-2, 102)
    ax.set_title("ICT faces: ours vs SBC14 (mean, min-max over draws)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
