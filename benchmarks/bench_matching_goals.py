"""Every goal of issue 13 (matching), measured and printed as `GOAL <name>: <measured> (goal <target>) MET|MISSED`.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_matching_goals.py
        [--goals remeshed unchanged mixamo partial extra operators determined timing]
        [--sets cat_lion ict12 ...] [--pairs N] [--shuffle] [--shard I/K] [--work DIR] [--cache-dir DIR]
        [--mixamo-npz FILE] [--json FILE] [--pair-log FILE [--share-log]]

Goals (../shared/data; a goal whose data is absent is skipped with a line saying so):
- remeshed: every initial base pair of the independently remeshed sets (evaluation.datasets.
  remeshed_pair: cat/lion, ICT 12 and 20 expressions, each also with every B shape turned 90
  degrees) gives 100 % (--pairs N: a seeded sample of N pairs per set, half of them true pairs);
- unchanged: cat/lion and ICT 2 x 20 from every initial base pair, 100 %; mixamo: X Bot vs Y
  Bot, the 12 frames of tests/character_scenes.xbot_ybot (test_addon_mixamo's pair), sampled
  once by Blender into --mixamo-npz, every initial base pair 100 %, matched on decimated
  proxies as the add-on does (core.proxy; --mixamo-full: also on the full frames);
- partial: cat 10 vs lion 7, all 120 drop sets of 3 (one seeded initial pair each, as
  `python -m evaluation drop_sets`), mean >= 0.95; extra: `python -m evaluation extra_shapes`'s
  draws at n = 20, m = 20 (2n), mean >= 0.80;
- operators: each operator alone (conformal, area, extrinsic) and auto, on a sample of initial
  pairs per set (the data behind the caution about extrinsic differences);
- determined: 2 shapes per side give determined = False (both orders), identical shapes refused;
- timing: `python -m core match` cat/lion wall time in a fresh process (goal < 5 s idle), with
  the time of a fixed numpy workload run just before (ratio = match / reference).
Runs use certify=False except timing (the CLI's default). Eigenbases can be kept on disk with
--cache-dir (a re-run reuses them). A sweep shares one SpectralCache over its initial pairs, and
with it the shape differences per base and the rounds' alignments per base pair (core.round_memo,
bit-identical results), so it costs ~n bases + n^2 first rounds. --shuffle runs the pairs in a
seeded random order (a sweep stopped early has run a uniform sample), --shard I/K the I-th of K
interleaved shares (K processes run every pair), --pair-log appends one JSON line per pair;
--share-log skips the pairs that log has run or a live process has claimed there, and claims
each pair before running it (a resumed sweep; several processes on one log share one sweep).

Measured 2026-12-16 (commit 41db5a6, OMP_NUM_THREADS=1, 2 shared cores at load 5-9 unless said):
remeshed cat_lion 100/100, cat_lion_turned 100/100, ict12 144/144, ict12_turned 144/144, ict20
20/400 (mean 0.905: mouthRollUpper / mouthFrown_R swapped, see core.selection.snr_weight),
ict20_turned 1/40 of a --pairs 40 sample (0.901); unchanged cat_lion 100/100, ict20 400/400,
Mixamo 144/144 on the full frames and 144/144 on proxies; partial mean 0.9976 (118/120 all
right, min 6/7); extra_shapes n=20 at 2n 0.950 (1.00, 0.95, 0.95, 0.90); determined and
refusal met; timing at load 1.0: 4.07 s wall, matching total 2.80 s (reference 0.45 s, ratio
9.0; the rule before the two-round stop: 6.2 s wall, total 4.8 s at the same moment).

Measured 2026-12-18 with the marginal gate (core.selection.MARGINAL_GATE, commit b6fa539; load
7-12, samples): --pairs 8: unchanged cat_lion 8/8, ict20 8/8, remeshed cat_lion, cat_lion_turned,
ict12, ict12_turned 8/8 each; --pairs 12: mixamo proxies 12/12; partial mean 1.0000 (120/120
all right); extra_shapes draws 0-2 as before (1.00, 0.95, 0.95; the gate never fired there);
determined and refusal met. Soldier -> Michelle (not a goal of this script;
tests/test_matching_characters.py): 10/12, was 6/12.

Measured 2026-12-18 afternoon with core.shape_difference.finite_k2 (shapes meshed unlike their base
get the finite functional map; shared triangulations are computed as before): every initial base
pair (all n^2, 2026-12-18 evening; main e6ebc42 with core.round_memo and 9a74b64: on the 13 + 13 ICT
20 pairs both ran, the same accuracy and alignment error to the last bit; OMP_NUM_THREADS=1, nice
10, load 9-15, up to 7 processes sharing --pair-log with --share-log): remeshed cat_lion 100/100,
cat_lion_turned 100/100, ict12 144/144, ict12_turned 144/144, ict20 400/400, ict20_turned 400/400
(mean weights extrinsic 0.93, conformal 0.07, area 0.00 on ICT 20; alignment error 0.071-0.082, the
turned sets the same as the unturned); unchanged cat_lion 100/100, ict20 400/400; mixamo X Bot / Y
Bot on the 4000-vertex proxies 144/144 (extrinsic alone weighs, alignment error 0.035-0.038; the
6000-vertex proxies of e6ebc42: 52/52 of a seeded uniform sample). Each set again in one process at
134c1ca (eigenbases from --cache-dir, load 0.6-3.5): the same, in 318 s (remeshed ict20; 319 s of
CPU), 345 (ict20_turned), 26 / 25 (ict12, turned), 21 / 20 (cat_lion, turned), 13 / 313 (unchanged
cat_lion, ict20), 174 s (mixamo proxies).
At 847ca23, load ~7: extra_shapes draws 0 and 1 1.00, 0.95 (as before).
"""
from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from core.collection import Collection  # noqa: E402
from core.errors import CollectionError  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.matching import collection_from_arrays, match_collections  # noqa: E402
from core.proxy import match_with_proxies  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from evaluation import datasets  # noqa: E402
from evaluation.matching_eval import seeded_pairs  # noqa: E402

GOALS = ("remeshed", "unchanged", "mixamo", "partial", "extra", "operators", "determined", "timing")
RESULTS: dict = {}


def goal(name: str, measured: str, target: str, met: bool | None, **extra) -> None:
    """Print one goal line and keep it for --json."""
    state = "n/a" if met is None else ("MET" if met else "MISSED")
    print(f"GOAL {name}: {measured} (goal {target}) {state}", flush=True)
    RESULTS[name] = dict(measured=measured, target=target, met=met, **extra)


PAIR_LOG = None  # --pair-log: one JSON line per initial pair run (what a killed sweep leaves)
SHARE_LOG = False  # --share-log: skip the pairs --pair-log holds, claim each pair there first


def _claim(label: str, base) -> bool:
    """With --share-log: False when --pair-log has a result for (label, base) or a claim of
    it by a live process; else append this process's claim and return True. Several
    processes given the same --pair-log so share one sweep (a killed one's claims lapse)."""
    import fcntl

    pair = [int(x) for x in base]
    with open(PAIR_LOG, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        f.seek(0)
        for line in f:
            r = json.loads(line) if line.strip() else {}
            if r.get("set") != label or r.get("initial") != pair:
                continue
            if "accuracy" in r:
                return False
            try:
                os.kill(int(r["claim"]), 0)
                return False  # claimed by a live process
            except OSError:
                pass
        f.write(json.dumps({"set": label, "initial": pair, "claim": os.getpid()}) + "\n")
        return True


def sweep(A: Collection, B: Collection, partner: np.ndarray, pairs, cache: SpectralCache,
          settings: MethodSettings | None = None, label: str = "", match=match_collections) -> dict:
    """match (match_collections) from each initial pair; share of pairs all right, mean
    accuracy, failures. The cache is shared by every pair (eigenbases, shape differences
    and the rounds' alignments, core.round_memo: a sweep costs ~n bases + n^2 rounds)."""
    settings = settings or MethodSettings()
    accs, fails, weights = [], [], []
    t0 = time.perf_counter()
    for base in pairs:
        if SHARE_LOG and not _claim(label, base):
            continue
        t1 = time.perf_counter()
        r = match(A, B, settings, cache=cache, initial_base=base, certify=False)
        acc = float(np.mean([partner[a] == b for a, b in r.matches]))
        accs.append(acc)
        weights.append(r.inner_product_weights or {r.inner_product: 1.0})
        if PAIR_LOG:
            with open(PAIR_LOG, "a") as f:
                f.write(json.dumps({"set": label, "initial": [int(x) for x in base], "accuracy": acc,
                                    "alignment_error": float(r.alignment_error),
                                    "base_history": [[int(a), int(b)] for a, b in r.base_history],
                                    "weights": r.inner_product_weights, "seconds": time.perf_counter() - t1}) + "\n")
        if acc < 1:
            fails.append((list(base), acc))
            print(f"  {label} initial {base}: {acc:.3f}, wrong {[(a, b) for a, b in r.matches if partner[a] != b]}",
                  flush=True)
    kinds = sorted({k for w in weights for k in w})
    return {"pairs": len(accs), "all_right": int(np.sum(np.array(accs) == 1.0)), "mean": float(np.mean(accs or [np.nan])),
            "failures": fails, "seconds": time.perf_counter() - t0,
            "mean_weights": {k: float(np.mean([w.get(k, 0.0) for w in weights])) for k in kinds}}


def _pairs(n: int, args) -> list[tuple[int, int]]:
    """The initial pairs of an n x n set: all (or --pairs' seeded sample); --shuffle: in a
    seeded random order (so a sweep stopped early has run a uniform sample); --shard i/k:
    the i-th of k interleaved shares of that list (k processes together run every pair)."""
    pairs = seeded_pairs(n, n, np.arange(n), args.pairs, args.seed)
    if args.shuffle:
        pairs = [pairs[i] for i in np.random.default_rng([args.seed, n]).permutation(len(pairs))]
    if args.shard:
        i, k = (int(x) for x in args.shard.split("/"))
        pairs = pairs[i::k]
    return pairs


def _report_sweep(name: str, s: dict) -> None:
    w = ", ".join(f"{k} {v:.2f}" for k, v in s["mean_weights"].items())
    goal(name, f"{s['all_right']}/{s['pairs']} initial pairs all right, mean accuracy {s['mean']:.4f} "
               f"({s['seconds']:.0f} s; mean weights {w})", "every pair 100 %", s["all_right"] == s["pairs"],
         **s)


def remeshed(args) -> None:
    work = Path(args.work)
    for name in args.sets:
        try:
            A, B = datasets.remeshed_pair(name, work)
        except datasets.MissingData as exc:
            print(f"remeshed {name}: skipped: {exc}")
            continue
        s = sweep(A, B, np.arange(len(A)), _pairs(len(A), args), _cache(args), label=f"remeshed {name}")
        _report_sweep(f"remeshed {name}", s)


def unchanged(args) -> None:
    for name in ("cat_lion", "ict20"):
        try:
            if name == "cat_lion":
                A, B, _ = datasets.cat_lion()
            else:
                A, B, _ = datasets.ict_face_collections(20)
        except datasets.MissingData as exc:
            print(f"unchanged {name}: skipped: {exc}")
            continue
        s = sweep(A, B, np.arange(len(A)), _pairs(len(A), args), _cache(args), label=f"unchanged {name}")
        _report_sweep(f"unchanged {name}", s)


DUMP_MIXAMO = """
import sys
sys.path.insert(0, {tests!r}); sys.path.insert(0, {repo!r})
import numpy as np
from blender_env import bpy, fresh_scene
import character_scenes as cs
from shapecoll_addon import sampling
fresh_scene()
pair = cs.xbot_ybot()
fr = sampling.parse_frames(pair["frames"])
sa = sampling.sample_character(bpy.context, pair["source"], "FRAMES", frames=fr)
sb = sampling.sample_character(bpy.context, pair["target"], "FRAMES", frames=fr)
np.savez({out!r}, va=sa.positions.astype(float), fa=sa.faces, vb=sb.positions.astype(float), fb=sb.faces,
         frames=np.array(fr))
"""


def mixamo(args) -> None:
    npz = Path(args.mixamo_npz)
    if not npz.is_file():
        try:
            datasets.data_dir("mixamo_xbot_ybot")
        except datasets.MissingData as exc:
            print(f"mixamo: skipped: {exc}")
            return
        npz.parent.mkdir(parents=True, exist_ok=True)
        code = DUMP_MIXAMO.format(tests=str(REPO / "tests"), repo=str(REPO), out=str(npz))
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"mixamo: sampling with Blender failed: {proc.stderr.strip().splitlines()[-1:]}")
            return
    z = np.load(npz)
    A = collection_from_arrays(list(z["va"]), z["fa"], name="xbot")
    B = collection_from_arrays(list(z["vb"]), z["fb"], name="ybot")
    if args.mixamo_full:
        s = sweep(A, B, np.arange(len(A)), _pairs(len(A), args), _cache(args), label="mixamo")
        _report_sweep("unchanged mixamo X Bot / Y Bot frames (full meshes)", s)
    # the add-on's and CLI's path: decimated proxies above core.proxy.PROXY_ABOVE welded vertices
    s = sweep(A, B, np.arange(len(A)), _pairs(len(A), args), _cache(args), label="mixamo proxies",
              match=functools.partial(match_with_proxies, lift=False))
    _report_sweep("unchanged mixamo X Bot / Y Bot frames (proxies, as the add-on)", s)


def partial(args) -> None:
    A, B, _ = datasets.cat_lion()
    cache = _cache(args)
    accs = []
    t0 = time.perf_counter()
    for drop in itertools.combinations(range(len(B)), 3):  # as evaluation.drop_sets (seed 0, 1 base)
        keep = [i for i in range(len(B)) if i not in drop]
        Bk = Collection([B.shapes[i] for i in keep], name=f"lion-{len(keep)}")
        rng = np.random.default_rng([0, *drop])
        base = (int(rng.integers(len(A))), int(rng.integers(len(keep))))
        r = match_collections(A, Bk, cache=cache, initial_base=base, certify=False)
        accs.append(float(np.mean([a == keep[b] for a, b in r.matches])))
        if accs[-1] < 1:
            print(f"  drop {drop} initial {base}: {accs[-1]:.3f}", flush=True)
    a = np.array(accs)
    goal("partial cat 10 vs lion 7 (120 drop sets)", f"mean {a.mean():.4f}, min {a.min():.3f}, "
         f"{int(np.sum(a == 1))}/120 all right ({time.perf_counter() - t0:.0f} s)", "mean >= 0.95",
         bool(a.mean() >= 0.95), accuracies=accs)


def extra(args) -> None:
    from evaluation.extra_shapes import DEFAULT_DRAWS, draw_run, expression_pool

    n, m = 20, 20
    cache = _cache(args)
    pool = expression_pool()
    accs = []
    t0 = time.perf_counter()
    for draw in range(DEFAULT_DRAWS[n]):  # the draws of `python -m evaluation extra_shapes` (seed 0)
        A, B, partner, base = draw_run(n, draw, m, pool)
        r = match_collections(A, B, cache=cache, initial_base=base, certify=False)
        accs.append(float(np.mean([partner[a] == b for a, b in r.matches])))
        print(f"  extra n=20 m=20 draw {draw} initial {base}: {accs[-1]:.3f}", flush=True)
    a = np.array(accs)
    goal("extra_shapes n=20 at 2n", f"mean {a.mean():.3f} over {len(a)} draws ({', '.join(f'{x:.2f}' for x in a)}; "
         f"{time.perf_counter() - t0:.0f} s)", "mean >= 0.80", bool(a.mean() >= 0.80), accuracies=accs)


def operators(args) -> None:
    """Each operator alone and auto on a seeded sample of initial pairs per set."""
    sets = [("unchanged cat_lion", lambda: datasets.cat_lion()[:2]),
            ("unchanged ict20", lambda: datasets.ict_face_collections(20)[:2])]
    sets += [(f"remeshed {s}", lambda s=s: datasets.remeshed_pair(s, Path(args.work))) for s in args.sets]
    for label, load in sets:
        A, B = load()
        cache = _cache(args)
        pairs = seeded_pairs(len(A), len(B), np.arange(len(A)), args.operator_pairs, args.seed)
        row = []
        for kind in ("conformal", "area", "extrinsic", "auto"):
            s = sweep(A, B, np.arange(len(A)), pairs, cache, MethodSettings(inner_product=kind), f"{label} {kind}")
            row.append(f"{kind} {s['all_right']}/{s['pairs']} ({s['mean']:.3f})")
            RESULTS.setdefault("operators", {}).setdefault(label, {})[kind] = s
        print(f"OPERATORS {label}: " + ", ".join(row), flush=True)


def determined(args) -> None:
    A, B, _ = datasets.cat_lion()
    two_a, two_b = Collection(A.shapes[:2], name="cat2"), Collection(B.shapes[:2], name="lion2")
    r1 = match_collections(two_a, two_b, certify=False)
    r2 = match_collections(two_a, Collection(B.shapes[1::-1], name="lion2r"), certify=False)
    und = not r1.determined and not r2.determined and r1.to_json()["alignment_error"] is None
    goal("undetermined 2 x 2", f"determined {r1.determined} / {r2.determined} (reversed B), alignment_error "
         f"{r1.to_json()['alignment_error']}, notes {r1.notes[:1]}", "determined false, no e", und)
    same = Collection([A.shapes[0]] * 4, name="cat-same")
    try:
        match_collections(same, B, certify=False)
        goal("identical shapes refused", "accepted", "CollectionError", False)
    except CollectionError as exc:
        goal("identical shapes refused", f"refused: {exc}", "CollectionError", True)


REFERENCE = "import numpy as np, time; a = np.random.default_rng(0).normal(size=(600, 600)); " \
            "t = time.perf_counter(); [np.linalg.eigh(a + a.T) for _ in range(10)]; print(time.perf_counter() - t)"


def timing(args) -> None:
    d = datasets.data_dir("sumner_cat_lion")
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    rows = []
    for _ in range(args.timing_runs):
        ref = float(subprocess.run([sys.executable, "-c", REFERENCE], capture_output=True, text=True, env=env,
                                   check=True).stdout)
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "core", "match", str(d / "cat-poses"), str(d / "lion-poses"),
                            "-o", out], cwd=REPO, capture_output=True, env=env, check=True)
            wall = time.perf_counter() - t0
            res = json.loads((Path(out) / "result.json").read_text())
        rows.append((wall, ref, res["timings_s"].get("total"), sum(a == b for a, b in res["matches"])))
    wall, ref, total, acc = min(rows)
    la = os.getloadavg()[0]
    goal("cat/lion python -m core match time", f"{wall:.2f} s wall (matching total {total:.2f} s), reference "
         f"workload {ref:.2f} s, ratio {wall / ref:.2f}, {acc}/10 right, load {la:.1f} (best of {len(rows)})",
         "< 5 s idle", None, wall=wall, reference=ref, ratio=wall / ref, load=la)


def _cache(args) -> SpectralCache:
    return SpectralCache(directory=args.cache_dir)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--goals", nargs="+", choices=GOALS, default=list(GOALS))
    ap.add_argument("--sets", nargs="+", choices=datasets.REMESHED_SETS, default=list(datasets.REMESHED_SETS))
    ap.add_argument("--pairs", type=int, default=None, help="seeded sample of initial pairs per set (default all)")
    ap.add_argument("--operator-pairs", type=int, default=10, help="initial pairs per set for --goals operators")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--shuffle", action="store_true", help="initial pairs in a seeded random order")
    ap.add_argument("--shard", default=None, metavar="I/K", help="only the I-th of K interleaved shares of the pairs")
    ap.add_argument("--pair-log", default=None, help="append one JSON line per initial pair run here")
    ap.add_argument("--share-log", action="store_true",
                    help="skip pairs --pair-log has run or a live process has claimed (resume, or share a sweep)")
    ap.add_argument("--work", default=str(Path(tempfile.gettempdir()) / "shapecoll_remeshed"),
                    help="where the remeshed sets are made and kept")
    ap.add_argument("--cache-dir", default=None, help="keep eigenbases on disk here")
    ap.add_argument("--mixamo-npz", default=str(Path(tempfile.gettempdir()) / "shapecoll_mixamo_frames.npz"))
    ap.add_argument("--mixamo-full", action="store_true", help="also match the full frames (no proxies)")
    ap.add_argument("--timing-runs", type=int, default=3)
    ap.add_argument("--json", default=None, help="write every measured goal here")
    args = ap.parse_args()
    global PAIR_LOG, SHARE_LOG
    PAIR_LOG = args.pair_log
    SHARE_LOG = args.share_log and bool(PAIR_LOG)
    print(f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')} load average {os.getloadavg()[0]:.2f}; "
          f"pairs {'all' if args.pairs is None else args.pairs}", flush=True)
    for g in args.goals:
        try:
            globals()[g](args)
        except datasets.MissingData as exc:
            print(f"{g}: skipped: {exc}")
    if args.json:
        Path(args.json).write_text(json.dumps(RESULTS, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
