"""`python -m core match A_DIR B_DIR -o OUT_DIR [--maps-a DIR] [--maps-b DIR]
[--inner-product conformal|area|extrinsic|auto] [--seed N] [--beta B --k1 N --k2 N --alpha A
--laplacian KIND] [--correspond [--refine rhm]
[--pairs base|all] [--p2p deblurred|nearest]]`

Reads two collections (mesh files of each directory sorted by name; optional vertex maps
`<file stem>.txt`), matches them (core.matching.match_collections; on decimated proxies
for collections above 20K vertices, core.proxy, as the pipeline does) and writes
OUT_DIR/result.json with whatever MatchResult.to_json() holds (matches [index in A, index
in B] per shape of the smaller collection, base_pair, alignment_error, dimension,
inner_product + reason, relaxation_lower_bound, optimality_gap, pair_distances, per-stage
timings_s...), the file names of both collections and `warnings` (solver and numerical
warnings of the run, e.g. an inaccurate SDP solution). With --correspond the whole
pipeline runs (core.pipeline.run_pipeline) and the dense maps are written too
(core/cli_correspond.py). Settings, flags and OUT_DIR are checked before any work; the
files are written atomically at the end, and p2p_*.npz of an earlier run are removed.
Progress goes to stderr.
"""
from __future__ import annotations

import os
import sys
import time

from . import cli_correspond
from .cli_common import add_method_flags, method_settings, write_results
from .collection import check_basis_size, mesh_files, read_collection
from .errors import ShapeCollError
from .laplacian import SpectralCache
from .matching import initial_base_pair
from .operator_pool import PREFETCH_PATIENCE_S, DirectoryPrefetch
from .proxy import PROXY_ABOVE, match_with_proxies
from .outputs import check_output_dir
from .pipeline import captured_warnings, run_pipeline
from .progress import StderrProgress
from .settings import INNER_PRODUCTS, MethodSettings
from .threads import in_background


def register(subparsers) -> None:
    p = subparsers.add_parser("match", help="match the shapes of two collections",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("a_dir", metavar="A_DIR", help="directory of collection A's meshes (.obj/.off/.ply)")
    p.add_argument("b_dir", metavar="B_DIR", help="directory of collection B's meshes")
    p.add_argument("-o", "--out", dest="out_dir", required=True, metavar="OUT_DIR", help="output directory")
    p.add_argument("--maps-a", metavar="DIR", default=None, help="vertex maps of A's shapes to A's first shape")
    p.add_argument("--maps-b", metavar="DIR", default=None, help="vertex maps of B's shapes to B's first shape")
    p.add_argument("--inner-product", choices=INNER_PRODUCTS, default=None,
                   help=f"shape-difference type (default: {MethodSettings().inner_product})")
    p.add_argument("--seed", type=int, default=None, help="seed of the random initial base pair (>= 0)")
    add_method_flags(p)
    cli_correspond.extend_match(p)
    p.set_defaults(func=run)


def run(args) -> int:
    t0 = time.perf_counter()
    settings = method_settings(args)
    out_dir = check_output_dir(args.out_dir, "-o")
    if not args.correspond:
        for flag, value in (("--refine", args.refine), ("--pairs", args.pairs), ("--p2p", args.p2p)):
            if value is not None:
                raise ShapeCollError(f"{flag} {value}: needs --correspond (it sets how the dense map is made)")
    # B's files are read and their Laplacians (and the first base's eigenbasis) built in a
    # worker process while A is read and A's are built here, when a CPU is free (collections
    # matched as they are; above PROXY_ABOVE vertices the proxies' operators are built
    # instead: it reads B only)
    try:  # the matching's first base pair (its eigenbases are built beside the Laplacians)
        first = initial_base_pair(settings, len(mesh_files(args.a_dir)), len(mesh_files(args.b_dir)))
    except (OSError, ValueError):  # read_collection says what is wrong below
        first = None
    prefetch = DirectoryPrefetch.start(args.b_dir, settings.laplacian, PROXY_ABOVE,
                                       basis=None if first is None else (first[1], int(settings.k1)))
    cache = SpectralCache(settings.laplacian)
    try:
        A = read_collection(args.a_dir, args.maps_a)
        B = read_collection(args.b_dir, args.maps_b, arrays=prefetch.meshes(0.0) if prefetch is not None else None)
        check_basis_size(A.shapes + B.shapes, settings.k1)
    except BaseException:
        if prefetch is not None:
            prefetch.cancel()
        raise
    t_read = time.perf_counter() - t0
    progress = StderrProgress()
    t_ops = 0.0
    try:
        t1 = time.perf_counter()
        try:
            if A.shapes[0].n_vertices <= PROXY_ABOVE:  # A's full operators are the matching's (no proxy)
                a_basis = None
                if first is not None and first[0] < len(A):  # the first base's eigenbasis (GIL-free) on a
                    cache.operator(A.shapes[first[0]])      # thread beside the other Laplacians (GIL-bound)
                    a_basis = in_background(cache.basis, A.shapes[first[0]], int(settings.k1),
                                            name="shapecoll-first-basis")
                try:
                    cache.operators(A.shapes, progress)
                finally:
                    if a_basis is not None:
                        a_basis.join()
            if prefetch is not None:  # what the worker has not built by then is built here
                prefetch.into(cache, B.shapes, timeout=PREFETCH_PATIENCE_S)
        finally:
            if prefetch is not None:
                prefetch.cancel()  # (done already by into, unless A's operators failed)
        t_ops = time.perf_counter() - t1
        with captured_warnings() as caught:
            if args.correspond:
                res = run_pipeline(A, B, settings, cache=cache, progress=progress, pairs=args.pairs or "base",
                                   method=args.p2p or "deblurred")
                match, corr = res.match, res.correspondence
            else:
                # the same matching as run_pipeline's (proxies for large collections, core.proxy)
                match, corr = match_with_proxies(A, B, settings, cache=cache, progress=progress, lift=False), None
    finally:
        progress.close()
    if not match.determined:  # one line on stderr; result.json says "determined": false
        print(f"shapecoll: warning: {match.notes[0]}", file=sys.stderr)
    payload = match.to_json()
    payload["timings_s"]["read"] = round(t_read, 4)
    for key in ("shape_differences", "laplacians", "total"):  # the operators built before the matching
        payload["timings_s"][key] = round(payload["timings_s"].get(key, 0.0) + t_ops, 4)
    payload["files_a"] = [os.path.basename(s.name) for s in A.shapes]
    payload["files_b"] = [os.path.basename(s.name) for s in B.shapes]
    maps = []
    if corr is not None:
        payload.update(cli_correspond.correspondence_payload(corr))
        payload["stage_times_s"] = {k: round(v, 4) for k, v in res.timings_s.items()}
        maps = corr.maps
    payload["warnings"] = (res.warnings if corr is not None else []) + caught
    write_results(out_dir, payload, maps)
    return 0

