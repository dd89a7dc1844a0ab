"""Tolerance of the correspondence stage to wrong matches (METHOD.md steps 7-8).

    .venv/bin/python -m evaluation wrong_matches [--quick] [--draws K] [--rhm] [--base-corruptible]

The true matching of cat/lion (10 pairs; cat = A source, lion = B target) and of two ICT
faces (20 expressions, B's vertices shuffled) is corrupted on purpose, then handed to
core.correspondence.correspond (default settings: deblurred map, no RHM unless
--rhm); the base map (B's base shape -> A's base shape) is scored.

Corruption of a draw (seeded by the draw): a base pair is drawn among the true pairs and the
other pairs are put in a random order; level p corrupts the first k = round(p n) of them
(nested: a higher level keeps the lower level's wrong pairs), by permuting their B sides with a
seeded random derangement (every corrupted pair is wrong, the matching stays injective). A
single corrupted pair (k = 1, e.g. 10 % of 10) cannot be deranged: its B side is replaced by a
random other B shape (the matching is then not injective). The base pair is NOT corrupted by
default: the matching stage picks as base the pair it is most sure of (METHOD.md step 6), and
with a wrong base pair the inter-map relates two shapes that do not correspond whatever the
other pairs say; --base-corruptible lets the base pair be among the corrupted ones (it is then
the first of the order to be corrupted).

Scores: mean geodesic error / sqrt(area) on A's base shape (core.metrics.geodesic_error, heat
method) and the share under 0.05; on cat/lion over all lion vertices against lion2cat_pyfm.txt,
with ../shared/tools/score_p2p.py's Euclidean numbers (mean, < 0.05, < 0.10) beside them; on the
ICT faces (perm from the builder) over a fixed seeded sample of ICT_GEODESIC_SAMPLES vertices of
B (one heat solve per vertex; all 9409 take ~100 s per map), plus the Euclidean error over all.
Thesis: good maps at 80 % matching accuracy on FAUST and at 40 % on the 40-face set.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from . import datasets
from .p2p import run_score_p2p

DESCRIPTION = "map quality when 0-60 % of the matches are deliberately wrong (cat/lion, ICT faces)"

LEVELS = (0, 10, 20, 30, 40, 50, 60)
QUICK_LEVELS = (0, 50)
DRAWS = {"cat_lion": 3, "ict": 2}
ICT_EXPRESSIONS = 20
ICT_GEODESIC_SAMPLES = 1500


@dataclass
class GivenMatch:
    """What core.correspondence.correspond reads from a MatchResult: matches (a, b), the base
    pair (one of the matches) and the shape differences of each collection w.r.t. its base."""

    matches: list[tuple[int, int]]
    base_pair: tuple[int, int]
    differences_a: object
    differences_b: object
    pair_distances: list[float] = field(default_factory=list)


def add_arguments(parser) -> None:
    parser.add_argument("--draws", type=int, default=None,
                        help=f"seeded draws per level (default cat/lion {DRAWS['cat_lion']}, ICT {DRAWS['ict']}; quick 1)")
    parser.add_argument("--levels", type=int, nargs="+", default=None, help="wrong-match percentages")
    parser.add_argument("--rhm", action="store_true", help="refine with Reversible Harmonic Maps (slow)")
    parser.add_argument("--base-corruptible", action="store_true", help="let the base pair be corrupted too")
    parser.add_argument("--datasets", nargs="+", default=None, choices=["cat_lion", "ict"],
                        help="default both (quick: cat_lion)")


def corruption_order(n: int, draw: int, base_corruptible: bool = False) -> tuple[int, list[int]]:
    """(base, order): the base pair index and the order in which pairs get corrupted (seeded)."""
    rng = np.random.default_rng(5_000 + draw)
    base = int(rng.integers(n))
    others = [int(i) for i in rng.permutation([i for i in range(n) if i != base])]
    return base, ([base] + others if base_corruptible else others)


def corrupted_matching(n: int, order: list[int], k: int, seed: int) -> list[tuple[int, int]]:
    """The identity matching i <-> i of n pairs with the first k of `order` made wrong
    (module docstring): (a, b) pairs in order of a."""
    b_of = np.arange(n)
    bad = list(order[:k])
    rng = np.random.default_rng(seed)
    if k == 1:
        b_of[bad[0]] = int(rng.choice([j for j in range(n) if j != bad[0]]))
    elif k >= 2:
        while True:  # random derangement of the corrupted pairs' B sides (rejection; p ~ 1/e)
            p = rng.permutation(k)
            if not np.any(p == np.arange(k)):
                break
        b_of[bad] = np.asarray(bad)[p]
    return [(i, int(b_of[i])) for i in range(n)]


def load_case(name: str):
    """(A, B, gt_b, gt_a, gt_path): ground truth B vertex gt_b[i] <-> A vertex gt_a[i]."""
    if name == "cat_lion":
        A, B, lion2cat = datasets.cat_lion()
        gt_path = datasets.data_dir("sumner_cat_lion") / "lion2cat_pyfm.txt"
        return A, B, np.arange(len(lion2cat)), lion2cat, gt_path
    A, B, perm = datasets.ict_face_collections(ICT_EXPRESSIONS, seed=0)
    return A, B, np.arange(len(perm)), perm, None


def run_case(name: str, levels, draws: int, args, out) -> list[dict]:
    from core import metrics
    from core.correspondence import correspond
    from core.laplacian import SpectralCache
    from core.settings import MethodSettings
    from core.shape_difference import shape_differences

    A, B, gt_b, gt_a, gt_path = load_case(name)
    n = len(A)
    settings = MethodSettings(refine="rhm" if args.rhm else None)
    cache = SpectralCache(settings.laplacian)
    sample = None
    if name == "ict":
        sample = np.sort(np.random.default_rng(0).choice(len(gt_b), ICT_GEODESIC_SAMPLES, replace=False))
    recs = []
    for draw in range(draws):
        base, order = corruption_order(n, draw, args.base_corruptible)
        da = shape_differences(A, base, settings, cache)
        db_of = {}  # B's base shape -> its differences (a corrupted base pair moves it)
        for p in levels:
            k = int(round(p / 100 * n))
            if k > len(order):
                raise ValueError(f"{name}: cannot corrupt {k} of {n} pairs with the base pair kept")
            matches = corrupted_matching(n, order, k, seed=7_000 + 100 * draw + k)
            wrong = sum(a != b for a, b in matches)
            base_b = dict(matches)[base]
            if base_b not in db_of:
                db_of[base_b] = shape_differences(B, base_b, settings, cache)
            t0 = time.perf_counter()
            res = correspond(A, B, GivenMatch(matches, (base, base_b), da, db_of[base_b]), settings, cache=cache)
            t_corr = time.perf_counter() - t0
            pm = res.base_map
            mA = A.shapes[pm.source_index]
            rows = gt_b if sample is None else gt_b[sample]
            truth = gt_a if sample is None else gt_a[sample]
            geo = metrics.summary(metrics.geodesic_error(mA, pm.triangles[rows], pm.barycentric[rows], truth))
            euc = metrics.summary(metrics.euclidean_error(mA, pm.triangles[gt_b], pm.barycentric[gt_b], gt_a))
            sp = run_score_p2p(mA.name, pm, gt_path) if gt_path is not None else None
            rec = {"dataset": name, "draw": draw, "level": p, "k": k, "wrong": wrong, "accuracy": 1 - wrong / n,
                   "base_pair": (base, base_b), "used_base": tuple(res.base_pair), "matches": matches,
                   "geodesic": geo, "euclidean": euc, "score_p2p": sp, "seconds": t_corr,
                   "solve_size": res.solve_size}
            recs.append(rec)
            print(f"wrong_matches: {name} draw {draw} {p:>2d}% ({wrong} wrong) base {rec['base_pair']}: "
                  f"geodesic {geo['mean']:.4f} <0.05 {geo['share_below_0_05']:.3f}"
                  + (f" | score_p2p {sp[0]:.4f} {sp[1]:.3f} {sp[2]:.3f}" if sp else "")
                  + f" ({t_corr:.1f} s)", file=sys.stderr, flush=True)
    return recs


def _mean_max(values) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.4f} (max {v.max():.4f})" if len(v) > 1 else f"{v.mean():.4f}"


def run(args, out) -> int:
    names = args.datasets or (["cat_lion"] if args.quick else ["cat_lion", "ict"])
    levels = tuple(args.levels or (QUICK_LEVELS if args.quick else LEVELS))
    t_start = time.perf_counter()
    all_recs = {}
    for name in names:
        draws = int(args.draws or (1 if args.quick else DRAWS[name]))
        t0 = time.perf_counter()
        recs = run_case(name, levels, draws, args, out)
        elapsed = time.perf_counter() - t0
        all_recs[name] = recs
        load = os.getloadavg()
        rows = []
        for p in levels:
            rs = [r for r in recs if r["level"] == p]
            row = [p, "/".join(sorted({str(r["wrong"]) for r in rs})), f"{100 * np.mean([r['accuracy'] for r in rs]):.0f}",
                   _mean_max([r["geodesic"]["mean"] for r in rs]),
                   f"{np.mean([r['geodesic']['share_below_0_05'] for r in rs]):.3f}"]
            if name != "cat_lion":
                row.append(_mean_max([r["euclidean"]["mean"] for r in rs]))
            else:  # score_p2p.py prints the same Euclidean error (over all vertices)
                sp = [r["score_p2p"] for r in rs if r["score_p2p"]]
                row.append(" / ".join(f"{np.mean([s[i] for s in sp]):.4g}" for i in range(3)) if sp else "n/a")
            row.append(f"{np.mean([r['seconds'] for r in rs]):.1f}")
            rows.append(row)
        title = ("cat (A) / lion (B), 10 poses" if name == "cat_lion"
                 else f"ICT faces, {ICT_EXPRESSIONS} expressions (geodesic error on {ICT_GEODESIC_SAMPLES} sampled vertices)")
        headers = ["wrong %", "wrong pairs", "matching accuracy %", "mean geodesic error", "geodesic < 0.05"]
        headers.append("score_p2p.py (Euclidean) mean / <0.05 / <0.10" if name == "cat_lion"
                       else "mean Euclidean error (all vertices)")
        headers.append("correspond s")
        out.table(f"Wrong matches: {title}", headers, rows,
                  f"Mean over {draws} seeded draws (max over draws in brackets); base pair "
                  f"{'may be corrupted' if args.base_corruptible else 'kept correct'}; "
                  f"refine {'rhm' if args.rhm else 'none'}. Thesis: good maps at 80 % matching accuracy on FAUST and 40 % "
                  f"on the 40-face set. `{out.results['command']}`: {name} {elapsed:.0f} s, load average "
                  f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}.")
    out.record("runs", all_recs)
    out.record("seconds", time.perf_counter() - t_start)
    out.record("load_average", os.getloadavg())
    plot(all_recs, levels, out.figure_path("error_vs_wrong"))
    return 0


def plot(all_recs: dict, levels, path) -> None:
    from .report import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    labels = {"cat_lion": "cat/lion", "ict": f"ICT faces ({ICT_EXPRESSIONS})"}
    for c, (name, recs) in enumerate(all_recs.items()):
        color = f"C{c}"
        for key, style, what in (("geodesic", "-o", "geodesic"), ("euclidean", ":", "Euclidean")):
            v = [np.array([r[key]["mean"] for r in recs if r["level"] == p]) for p in levels]
            mean = np.array([x.mean() for x in v])
            if key == "geodesic":
                ax.errorbar(levels, mean, yerr=[mean - [x.min() for x in v], [x.max() for x in v] - mean],
                            fmt=style, color=color, capsize=3, label=f"{labels[name]}, {what} (mean, min-max)")
            else:
                ax.plot(levels, mean, style, color=color,
                        label=f"{labels[name]}, {what}" + (" (= score_p2p.py)" if name == "cat_lion" else ""))
    ax.set_xlabel("deliberately wrong matches (%)")
    ax.set_ylabel("mean error / sqrt(area)")
    ax.set_title("Base map quality vs wrong matches")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
