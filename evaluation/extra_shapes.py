"""Extra unmatched shapes (the thesis's Figure 4.7): accuracy as one collection grows from
n to 2n.

ICT FaceKit, two faces (datasets.ict_face_collections): A has n expressions, B the same n
plus m extra expressions that have no partner in A (m = 0..n), B's shapes in a seeded
random order. Accuracy = share of A's n shapes matched to their true partner in B. Each
(n, draw) picks, with a seeded generator, which n expressions and which extras (the
extras for m are the first m of one seeded list, so a draw's curve adds shapes one by
one); each run starts from a seeded random initial base pair (not necessarily a true
pair, as in the thesis), certify=False (the PM-SDP certificate of a 20 x 40 alignment took
~290 s; the multi-start rounding is what every round uses anyway).

Expression pool: the 57 ARKit names of the data minus PupilDilate_L/_R, which do not move
the face region (their delta there is 0 and 0.005: both would be copies of the neutral
face). Mirror pairs (X_L/X_R, jawLeft/jawRight, mouthLeft/mouthRight) are nearly exact
mirror images of each other on a nearly symmetric face, hence near-ambiguous for an
intrinsic method: A's n expressions never hold both sides of a pair (as datasets.
EXPRESSIONS), and with --mirror-policy avoid (default) the extras are drawn first from
the expressions whose mirror is not in A (their mirror partners only when those run out,
which can happen for n = 20 near m = 20; results.json counts them per run). With
--mirror-policy allow the extras are any unused expressions (measured: it hurts at double
size, n = 20: 24% with allow vs 40% with avoid, same draws).
"""
from __future__ import annotations

import time

import numpy as np

from core.collection import Collection
from core.matching import match_collections

from . import datasets
from .matching_eval import (accuracy, add_common_arguments, core_version, is_true_pair, machine_note, new_cache,
                            settings_from)
from .report import pyplot

DESCRIPTION = "Figure 4.7: accuracy as one collection grows from n to 2n with unmatched extra shapes (ICT faces)"

DEFAULT_DRAWS = {5: 10, 20: 4}


def add_arguments(p) -> None:
    add_common_arguments(p)
    p.add_argument("--sizes", type=int, nargs="+", default=[5, 20], help="n values (default 5 20)")
    p.add_argument("--draws", type=int, default=None,
                   help="seeded random draws per n (default 10 for n=5, 4 for n=20, 3 otherwise)")
    p.add_argument("--m-step", type=int, default=None,
                   help="step between extra-shape counts m (default max(1, n // 4): 0..5 for n=5, 0,5,..,20 for n=20)")
    p.add_argument("--mirror-policy", choices=("avoid", "allow"), default="avoid")
    p.add_argument("--seed", type=int, default=0)


def mirror_of(name: str) -> str | None:
    """The mirror-image expression's name (X_L <-> X_R, jawLeft <-> jawRight, mouthLeft <-> mouthRight)."""
    for a, b in (("_L", "_R"), ("_R", "_L")):
        if name.endswith(a):
            return name[: -len(a)] + b
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if name.endswith(a):
            return name[: -len(a)] + b
    return None


def expression_pool(tolerance: float = 0.05) -> list[str]:
    """The data's expressions that move the face region by more than `tolerance` (file order)."""
    base = datasets.face_vertices({})
    return [e for e in datasets.ict_expression_names()
            if np.abs(datasets.face_vertices({}, e) - base).max() > tolerance]


def draw_expressions(pool: list[str], n: int, rng: np.random.Generator, policy: str) -> tuple[list[str], list[str]]:
    """(A's n expressions with no mirror pair among them, the ordered list of n extras)."""
    chosen: list[str] = []
    for e in rng.permutation(pool):
        if mirror_of(e) not in chosen:
            chosen.append(str(e))
        if len(chosen) == n:
            break
    if len(chosen) < n:
        raise ValueError(f"the pool of {len(pool)} expressions has fewer than {n} without mirror pairs")
    rest = [str(e) for e in rng.permutation(pool) if e not in chosen]
    if policy == "avoid":
        rest = [e for e in rest if mirror_of(e) not in chosen] + [e for e in rest if mirror_of(e) in chosen]
    if len(rest) < n:
        raise ValueError(f"not enough extra expressions: {len(rest)} < {n}")
    return chosen, rest[:n]


def collections(chosen: list[str], extras: list[str], rng: np.random.Generator):
    """(A with `chosen`, B with chosen + extras in a seeded order, partner (n,): B index per A shape)."""
    n = len(chosen)
    colA, colB, _ = datasets.ict_face_collections(expressions=chosen + extras)
    order = rng.permutation(len(colB))  # B position k holds shape order[k]
    A = Collection(colA.shapes[:n], name=f"ictA_{n}")
    B = Collection([colB.shapes[i] for i in order], name=f"ictB_{len(colB)}")
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    return A, B, inv[:n]


def m_values(n: int, step: int | None = None) -> list[int]:
    """The extra-shape counts run() uses for size n: 0, step, .., n (step max(1, n // 4))."""
    step = step or max(1, n // 4)
    ms = list(range(0, n + 1, step))
    return ms if ms[-1] == n else ms + [n]


def draw_run(n: int, draw: int, m: int, pool: list[str], seed: int = 0, policy: str = "avoid"):
    """(A, B, partner, initial base pair) of run()'s draw `draw` at size n with m extras
    (m one of m_values(n)): the same expressions, order and seeded initial base pair."""
    rng = np.random.default_rng([seed, n, draw])
    chosen, extras = draw_expressions(pool, n, rng, policy)
    for mm in m_values(n):
        base = (int(rng.integers(n)), int(rng.integers(n + mm)))
        if mm == m:
            break
    A, B, partner = collections(chosen, extras[:m], np.random.default_rng([seed, n, draw, m]))
    return A, B, partner, base


def run(args, out) -> int:
    settings = settings_from(args)
    out.record("core_version", core_version())  # before the run: the code that runs
    sizes = [5] if args.quick else args.sizes
    cache = new_cache(args, settings)
    pool = expression_pool()
    t_all = time.perf_counter()
    runs, rows = [], []
    for n in sizes:
        draws = args.draws or (1 if args.quick else DEFAULT_DRAWS.get(n, 3))
        step = args.m_step or (n if args.quick else max(1, n // 4))
        ms = list(range(0, n + 1, step))
        if ms[-1] != n:
            ms.append(n)
        for draw in range(draws):
            rng = np.random.default_rng([args.seed, n, draw])
            chosen, extras = draw_expressions(pool, n, rng, args.mirror_policy)
            for m in ms:
                t0 = time.perf_counter()
                A, B, partner = collections(chosen, extras[:m], np.random.default_rng([args.seed, n, draw, m]))
                base = (int(rng.integers(n)), int(rng.integers(n + m)))
                r = match_collections(A, B, settings, cache=cache, initial_base=base, certify=False)
                runs.append({
                    "n": n, "m": m, "draw": draw, "expressions": chosen, "extras": extras[:m],
                    "mirror_extras": sum(mirror_of(e) in chosen for e in extras[:m]),
                    "initial_base": list(base), "initial_true": is_true_pair(base, partner),
                    "accuracy": accuracy(r.matches, partner), "alignment_error": r.alignment_error,
                    "final_base_true": is_true_pair(r.base_pair, partner), "inner_product": r.inner_product,
                    "dimension": r.dimension, "seconds": time.perf_counter() - t0,
                })
                print(f"extra_shapes: n={n} draw {draw} m={m}: accuracy {runs[-1]['accuracy']:.3f} "
                      f"({runs[-1]['seconds']:.1f} s)", flush=True)
        for m in ms:
            g = [r for r in runs if r["n"] == n and r["m"] == m]
            acc = np.array([r["accuracy"] for r in g])
            rows.append([n, n + m, m, len(g), f"{acc.mean():.3f}", f"{acc.min():.3f}", f"{acc.max():.3f}",
                         f"{np.mean([r['final_base_true'] for r in g]):.2f}",
                         f"{np.mean([r['alignment_error'] for r in g]):.4f}",
                         ",".join(sorted({r['inner_product'][0] for r in g})),
                         ",".join(map(str, sorted({r['dimension'] for r in g}))),
                         sum(r["mirror_extras"] for r in g)])
    seconds = time.perf_counter() - t_all
    out.record("runs", runs)
    out.record("pool", pool)
    out.record("settings", settings.to_dict())
    out.record("mirror_policy", args.mirror_policy)
    out.table(
        "Matching accuracy with unmatched extra shapes in B (ICT faces; thesis Figure 4.7)",
        ["n (size of A)", "size of B", "extras m", "runs", "mean accuracy", "min", "max", "final base true",
         "mean e", "inner product (c/a)", "d", "mirror extras used"],
        rows,
        note=(f"accuracy = share of A's n shapes matched to their partner; seeded draws of the expressions and "
              f"of the initial base pair; mirror policy {args.mirror_policy!r}; inner_product="
              f"{settings.inner_product!r}; certify=False. Thesis: 5 shapes hurt badly, 20+ mildly "
              "(65-85% at double size). " + machine_note(seconds)),
    )
    plot(runs, sizes, out.figure_path("accuracy_vs_size"))
    return 0


def plot(runs: list[dict], sizes: list[int], path) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for n in sizes:
        ms = sorted({r["m"] for r in runs if r["n"] == n})
        accs = [[r["accuracy"] for r in runs if r["n"] == n and r["m"] == m] for m in ms]
        x = [(n + m) / n for m in ms]
        mean = [np.mean(a) for a in accs]
        line, = ax.plot(x, mean, marker="o", label=f"n = {n} (B: {n}..{n + ms[-1]} shapes)")
        ax.fill_between(x, [min(a) for a in accs], [max(a) for a in accs], color=line.get_color(), alpha=0.15)
    ax.set_xlabel("size of B / size of A  (|B| = n + m)")
    ax.set_ylabel("matching accuracy (mean; band: min-max over draws)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Extra unmatched shapes in B (ICT faces)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
