"""The JSON-able report of a run and the stored form of its dense map, read from the fields
of core.pipeline.PipelineResult (MatchResult, CorrespondenceResult), and the one-line
summaries the operators and the panel show.

pointmap_of(pm) -> {"triangles", "barycentric", "source_shape", "target_shape"}
report_of(res, sample_a, sample_b, settings, notes) -> dict
agreement_text(report) -> str, summary(report) -> str
jsonable(x, strict=True) -> plain JSON values (batch.py --report; strict=False: NaN kept)
"""
from __future__ import annotations

import math

from .core import pipeline
from .core.pointmap import PointMap
from .core.settings import MethodSettings


def pointmap_of(pm: PointMap) -> dict:
    """The stored form of a core PointMap (store.save_result, uv.transfer_uvs)."""
    return {"triangles": pm.triangles, "barycentric": pm.barycentric,
            "source_shape": int(pm.source_index), "target_shape": int(pm.target_index)}


def report_of(res: pipeline.PipelineResult, sample_a, sample_b, settings: MethodSettings, notes: list) -> dict:
    """The JSON-able report of a run (read from the PipelineResult's fields):

    {"mode": "collection"|"two_shape", "source", "target", "source_mode", "target_mode",
    "matches": [[source label, target label]], "match_indices": [[i, j]], "pair_distances",
    "alignment_error", "base_pair": [source label, target label] (the dense map's, = "dense_base_pair"),
    "dense_base_searched", "dense_base_scores": [[source label, target label, pose-fit residual]]
    (core.dense_base: the candidate base pairs compared), "labels_written": bool
    (whether pose labels apply), "core": {inner_product, inner_product_reason, dimension,
    optimality_gap, match_notes, distortion}, "settings", "notes": [...], "warnings": [...],
    "time_s": {stage: seconds} (core.pipeline.STAGES + "compute")}. In two-shape mode the
    matches are the two sampled shapes used (indices 0, 0) and the alignment error is the one
    of the synthesized collections."""
    m, corr = res.match, res.correspondence
    if res.mode == "two_shape":
        idx, dists = [[0, 0]], None
        base = (0, 0)
    else:
        idx = [[int(a), int(b)] for a, b in m.matches]
        dists = [float(d) for d in m.pair_distances]
        base = tuple(int(x) for x in corr.base_pair)
    return {"mode": res.mode,
            "matches": [[sample_a.labels[a], sample_b.labels[b]] for a, b in idx],
            "match_indices": idx, "pair_distances": dists,
            "alignment_error": float(m.alignment_error),
            "base_pair": [sample_a.labels[base[0]], sample_b.labels[base[1]]],
            "dense_base_pair": [sample_a.labels[base[0]], sample_b.labels[base[1]]],
            "dense_base_searched": bool(corr.dense_base_searched),
            "dense_base_scores": [[sample_a.labels[a], sample_b.labels[b], float(v)]
                                  for (a, b), v in corr.dense_base_scores.items()],
            "labels_written": res.mode == "collection",
            "core": {"inner_product": m.inner_product, "inner_product_reason": m.inner_product_reason,
                     "dimension": int(m.dimension), "optimality_gap": _finite(m.optimality_gap),
                     "match_notes": list(m.notes),
                     "distortion": jsonable(corr.distortion, strict=False)},
            "source": sample_a.character, "target": sample_b.character,
            "source_mode": sample_a.mode, "target_mode": sample_b.mode,
            "n_source_shapes": sample_a.n_shapes, "n_target_shapes": sample_b.n_shapes,
            "n_source_vertices": sample_a.n_vertices, "n_target_vertices": sample_b.n_vertices,
            "settings": settings.to_dict(), "notes": list(notes), "warnings": list(res.warnings),
            "time_s": {k: round(float(v), 3) for k, v in res.timings_s.items() if k != "total"}}

def _finite(x) -> float | None:
    """x as a float, or None when it is NaN/infinite (e.g. no certificate: JSON null)."""
    x = float(x)
    return x if math.isfinite(x) else None


def jsonable(x, strict: bool = True):
    """x as plain JSON values: dicts (keys made str) and lists/tuples, recursively; numpy
    scalars as Python numbers; numpy arrays as lists (up to 64 values, larger ones as the
    text "array(shape)"); anything else that is not a str/int/float/bool/None as str(x).

    strict: a NaN or infinite float becomes None (JSON null): what batch.py writes to --report
    (the whole report, at the end). strict=False keeps it a float, as the report_of parts
    (core.distortion, pose_spread) are kept in the report that store.save_result dumps into the
    .blend (json.dumps writes NaN; alignment_error can be NaN there too), so the stored report
    stays what it was when these parts had their own converter."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): jsonable(v, strict) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v, strict) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 64 else f"array{x.shape}"
    if isinstance(x, np.generic):
        x = x.item()
    if strict and isinstance(x, float) and not math.isfinite(x):
        return None  # strict JSON has no NaN
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)

def agreement_text(report: dict) -> str:
    """", bone agreement 0.695 (rest-pose nearest 0.659)" or "" when the bones do not correspond."""
    a, b = report.get("bone_agreement"), report.get("bone_agreement_baseline")
    if a is None:
        return ""
    return f", bone agreement {a:.3f}" + ("" if b is None else f" (rest-pose nearest {b:.3f})")


def summary(report: dict) -> str:
    e = report.get("alignment_error")
    es = "n/a" if e is None else f"{e:.3f}"
    if report["mode"] == "two_shape":
        return (f"two-shape map {report['source']} -> {report['target']} done (alignment error {es}"
                f"{agreement_text(report)}); no pose labels")
    return (f"{len(report['matches'])} poses matched {report['source']} -> {report['target']}, "
            f"alignment error {es}{agreement_text(report)}")
