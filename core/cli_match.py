"""`python -m core match A_DIR B_DIR -o OUT_DIR [--maps-a DIR] [--maps-b DIR]
[--inner-product conformal|area|extrinsic|auto] [--seed N]`

Reads two collections (mesh files of each directory sorted by name; optional vertex maps
`<file stem>.txt`), matches them (core.matching.match_collections) and writes
OUT_DIR/result.json with matches ([index in A, index in B] per shape of the smaller
collection), base_pair, alignment_error, dimension, inner_product (+ reason),
relaxation_lower_bound, optimality_gap, pair_distances, per-stage timings_s, and the
file names of both collections. Progress goes to stderr.
"""
from __future__ import annotations

import json
import os
import time

from .collection import read_collection
from .laplacian import SpectralCache
from .matching import match_collections
from .progress import StderrProgress
from .settings import MethodSettings

cli_correspond = None  # the correspondence stage's module, when installed (set by register)


def register(subparsers) -> None:
    p = subparsers.add_parser("match", help="match the shapes of two collections",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("a_dir", metavar="A_DIR", help="directory of collection A's meshes (.obj/.off/.ply)")
    p.add_argument("b_dir", metavar="B_DIR", help="directory of collection B's meshes")
    p.add_argument("-o", "--out", dest="out_dir", required=True, metavar="OUT_DIR", help="output directory")
    p.add_argument("--maps-a", metavar="DIR", default=None, help="vertex maps of A's shapes to A's first shape")
    p.add_argument("--maps-b", metavar="DIR", default=None, help="vertex maps of B's shapes to B's first shape")
    p.add_argument("--inner-product", choices=("conformal", "area", "extrinsic", "auto"), default=None,
                   help=f"shape-difference type (default: {MethodSettings().inner_product})")
    p.add_argument("--seed", type=int, default=None, help="seed of the random initial base pair")
    global cli_correspond
    try:
        from . import cli_correspond as mod
    except ImportError:  # the correspondence stage is optional
        mod = None
    cli_correspond = mod
    if cli_correspond is not None and hasattr(cli_correspond, "extend_match"):
        cli_correspond.extend_match(p)
    p.set_defaults(func=run)


def run(args) -> int:
    t0 = time.perf_counter()
    settings = MethodSettings()
    if args.inner_product is not None:
        settings.inner_product = args.inner_product
    if args.seed is not None:
        settings.seed = int(args.seed)
    progress = StderrProgress()
    A = read_collection(args.a_dir, args.maps_a)
    B = read_collection(args.b_dir, args.maps_b)
    t_read = time.perf_counter() - t0
    cache = SpectralCache(settings.laplacian)
    try:
        result = match_collections(A, B, settings, cache=cache, progress=progress)
    finally:
        progress.close()
    payload = result.to_json()
    payload["timings_s"]["read"] = round(t_read, 4)
    payload["files_a"] = [os.path.basename(s.name) for s in A.shapes]
    payload["files_b"] = [os.path.basename(s.name) for s in B.shapes]
    out_dir = args.out_dir
    os.makedirs(out_dir, exist_ok=True)
    if cli_correspond is not None and hasattr(cli_correspond, "after_match"):
        payload = cli_correspond.after_match(args, A, B, result, cache, out_dir, payload)
    with open(os.path.join(out_dir, "result.json"), "w") as fh:
        json.dump(payload, fh, indent=1)
    return 0
