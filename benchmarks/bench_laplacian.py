"""Per-frame health of the Laplace operators of the rigged benchmark characters (issues 12/13).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_laplacian.py \\
        [--pairs embedded,xbot_ybot,soldier_michelle] [--kinds auto,point_cloud] [--k1 50]

Every character of the pairs of tests/character_scenes.py is sampled at its pair's frames
(shapecoll_addon.sampling, as batch.py does) and gets, per kind of operator, per frame:
- the conformal shape difference against the first frame, R = D^+ Psi^T W_i Psi (k1
  functions of the first frame's operator; core.shape_difference): its spectral norm |R|_2
  is 1 for an isometry of the first frame and a few for a bent pose; a frame whose operator
  couples points the first frame keeps apart (self-contact shortcuts) shows as a norm in the
  hundreds (Michelle's frame 118 with the point-cloud Laplacian: 615);
- the operator's connected components (zero eigenvalues) and its smallest lumped mass times
  the vertex count (1 = a fair share; ~1e-5 = a point the operator gives almost no area).
Printed as one row per character and kind: the worst frame and every frame's |R|_2.
The Mixamo pairs need ../shared/data (skipped with a message when absent).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="shapecoll_bench_"))
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import character_scenes as scenes  # noqa: E402
import shapecoll_addon as addon  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from core.shape_difference import shape_differences  # noqa: E402
from shapecoll_addon.sampling import parse_frames, sample_character  # noqa: E402

BUILDERS = {"embedded": scenes.embedded_pair, "xbot_ybot": scenes.xbot_ybot, "soldier_michelle": scenes.soldier_michelle}


def frame_health(col, kind: str, k1: int) -> dict:
    """|R|_2 of every shape of `col` against shape 0, components and min mass * n per shape."""
    cache = SpectralCache(kind)
    t0 = time.perf_counter()
    sd = shape_differences(col, 0, MethodSettings(k1=k1, laplacian=kind), cache)
    ops = cache.operators(col.shapes)
    return {"norm": [float(np.linalg.norm(R, 2)) for R in sd.conformal],
            "components": [op.n_components for op in ops], "kind": ops[0].kind,
            "min_mass": [float(op.mass.min() * op.n_welded) for op in ops], "s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", default=",".join(BUILDERS))
    ap.add_argument("--kinds", default="auto,point_cloud")
    ap.add_argument("--k1", type=int, default=MethodSettings().k1)
    args = ap.parse_args(argv)
    print(f"{'character':<12} {'kind':<12} {'worst |R|_2':>16} {'comp':>5} {'min mass':>9} {'s':>5}  |R|_2 per frame")
    for name in [n.strip() for n in args.pairs.split(",") if n.strip()]:
        bpy.ops.wm.read_homefile(use_empty=True)
        if not hasattr(bpy.types.Scene, "shapecoll"):
            addon.register()
        try:
            pair = BUILDERS[name]()
        except FileNotFoundError as exc:
            print(f"{name}: skipped: {exc}")
            continue
        frames = parse_frames(pair["frames"])
        for side in ("source", "target"):
            sample = sample_character(bpy.context, pair[side], "FRAMES", frames=frames)
            col = sample.collection()
            for kind in args.kinds.split(","):
                h = frame_health(col, kind, args.k1)
                w = int(np.argmax(h["norm"]))
                print(f"{sample.character[:12]:<12} {h['kind']:<12} {h['norm'][w]:8.2f} (f{frames[w]:>4}) "
                      f"{max(h['components']):>5} {min(h['min_mass']):9.1e} {h['s']:5.1f}  "
                      + " ".join(f"{x:.1f}" for x in h["norm"]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
