"""How samples and results persist in the .blend.

Everything lives in custom properties of the Scene (so it is saved, reloaded, appended and
undone with the scene):

    scene["shapecoll_sample_source"], scene["shapecoll_sample_target"]
        {"meta": JSON text, "data": bytes}
        meta: {"version": 1, "character", "mode", "labels", "parts", "hashes", "uv_name",
               "marker_labels": {label: [marker names]},
               "bone_names": [deforming bone names] (absent or null: no armature deforms it)}
        data: an .npz archive (numpy, no pickles) with positions (s, n, 3) float32,
              faces (m, 3) int32, tri_polygon (m,) int32, tri_loops (m, 3) int32 and,
              when sampled with a UV map, uvs (m, 3, 2) float32; for a rigged character
              bone_weights (n, g) float32 (column j: the skin weight of bone_names[j]);
              rest_positions (n, 3) float32 (the meshes' own data in world space), when
              the sampled vertices are those of the meshes' data.
        Samples stored before bone_names / bone_weights / rest_positions existed load with
        those None.
    scene["shapecoll_result"]
        {"meta": JSON text (the run's report: matches, alignment error, mode...),
         "data": bytes (.npz with the dense map of target vertices onto the source surface:
                 triangles (n_B,) int32 into the source sample's faces, barycentric (n_B, 3)
                 float32, source_shape and target_shape: the sample indices it was computed on)}

The float32 positions are Blender's own precision, so nothing is lost; .npz is compressed.
Per-shape hashes let a re-sample tell which frames or keys changed (`changed_shapes`).
"""
from __future__ import annotations

import io
import json

import numpy as np

from .sampling import Part, Sample

VERSION = 1
SIDES = ("source", "target")


def _key(side: str) -> str:
    if side not in SIDES:
        raise ValueError(f"side must be 'source' or 'target', not {side!r}")
    return f"shapecoll_sample_{side}"


def _pack(arrays: dict) -> bytes:
    """An .npz archive of the arrays (None skipped), deflated at level 1: float32 positions and
    weights hardly compress, and numpy's level 6 took twice the time for 2 % less (Y Bot's 12
    frames and skin weights: 0.27 -> 0.14 s of CPU, 3.90 -> 3.97 MB). np.load reads it as any .npz."""
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for k, v in arrays.items():
            if v is not None:
                with z.open(f"{k}.npy", "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(v), allow_pickle=False)
    return buf.getvalue()


def _unpack(blob) -> dict:
    with np.load(io.BytesIO(bytes(blob)), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def sample_to_record(sample: Sample) -> dict:
    meta = {"version": VERSION, "character": sample.character, "mode": sample.mode,
            "labels": list(sample.labels), "parts": [p.to_dict() for p in sample.parts],
            "hashes": list(sample.hashes), "uv_name": sample.uv_name,
            "marker_labels": [[k, v] for k, v in sample.marker_labels.items()],
            "bone_names": None if sample.bone_names is None else list(sample.bone_names)}
    data = _pack({"positions": sample.positions.astype(np.float32),
                  "faces": sample.faces.astype(np.int32),
                  "tri_polygon": sample.tri_polygon.astype(np.int32),
                  "tri_loops": sample.tri_loops.astype(np.int32),
                  "uvs": None if sample.uvs is None else sample.uvs.astype(np.float32),
                  "bone_weights": None if sample.bone_weights is None else sample.bone_weights.astype(np.float32),
                  "rest_positions": (None if sample.rest_positions is None
                                     else sample.rest_positions.astype(np.float32))})
    return {"meta": json.dumps(meta), "data": data}


def record_to_sample(rec) -> Sample:
    meta = json.loads(rec["meta"])
    if meta.get("version") != VERSION:
        raise ValueError(f"stored sample has version {meta.get('version')}, this add-on reads {VERSION}")
    arr = _unpack(rec["data"])
    return Sample(meta["character"], meta["mode"], list(meta["labels"]), arr["positions"],
                  arr["faces"].astype(np.int64), arr["tri_polygon"].astype(np.int64),
                  arr["tri_loops"].astype(np.int64), [Part(**p) for p in meta["parts"]],
                  list(meta["hashes"]), arr.get("uvs"), meta.get("uv_name", ""),
                  {k: v for k, v in meta.get("marker_labels", [])},
                  arr.get("bone_weights") if meta.get("bone_names") is not None else None,
                  meta.get("bone_names"), arr.get("rest_positions"))


_PACKING: dict = {}  # id(sample) -> (sample, Future of its record): pack_in_background's
_PACKING_KEPT = 4
_POOL = None


def pack_in_background(sample: Sample) -> None:
    """Start packing `sample`'s record (sample_to_record) in a worker thread; save_sample takes
    that record instead of packing again. zlib (the .npz deflate, ~0.3 s of CPU for X Bot and
    Y Bot's 12 frames) releases the GIL, so the batch run packs while the core computes. The
    sample must not change until it is saved (samples are not changed once taken)."""
    global _POOL
    import concurrent.futures

    if _POOL is None:
        _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="shapecoll_pack")
    _PACKING[id(sample)] = (sample, _POOL.submit(sample_to_record, sample))
    while len(_PACKING) > _PACKING_KEPT:  # samples never saved (a failed run) are let go
        _PACKING.pop(next(iter(_PACKING)))


def save_sample(scene, side: str, sample: Sample) -> None:
    pending = _PACKING.pop(id(sample), None)
    if pending is not None and pending[0] is sample:
        rec = pending[1].result()
    else:
        rec = sample_to_record(sample)
    scene[_key(side)] = rec


def load_sample(scene, side: str) -> Sample | None:
    rec = scene.get(_key(side))
    if rec is None:
        return None
    return record_to_sample(rec)


def clear_sample(scene, side: str) -> None:
    if _key(side) in scene:
        del scene[_key(side)]


def sample_summary(scene, side: str) -> dict | None:
    """The stored sample's meta (cheap: no arrays decoded), or None."""
    rec = scene.get(_key(side))
    return None if rec is None else json.loads(rec["meta"])


def changed_shapes(old: Sample | None, new: Sample) -> list:
    """Labels of `new` whose shape differs from (or is absent in) `old`."""
    if old is None or old.n_vertices != new.n_vertices or not np.array_equal(old.faces, new.faces):
        return list(new.labels)
    prev = dict(zip(old.labels, old.hashes))
    return [lab for lab, h in zip(new.labels, new.hashes) if prev.get(lab) != h]


# ----------------------------------------------------------------------------- results

RESULT_KEY = "shapecoll_result"


def save_result(scene, report: dict, pointmap: dict | None) -> None:
    """report: JSON-able dict; pointmap: {"triangles" (n_B,), "barycentric" (n_B, 3), ...} or None."""
    rec = {"meta": json.dumps(report)}
    if pointmap is not None:
        rec["data"] = _pack({"triangles": np.asarray(pointmap["triangles"], np.int32),
                             "barycentric": np.asarray(pointmap["barycentric"], np.float32),
                             "source_shape": np.int64(pointmap.get("source_shape", 0)),
                             "target_shape": np.int64(pointmap.get("target_shape", 0))})
    scene[RESULT_KEY] = rec


def load_result(scene) -> tuple[dict, dict | None] | None:
    rec = scene.get(RESULT_KEY)
    if rec is None:
        return None
    report = json.loads(rec["meta"])
    pm = None
    if "data" in rec:
        a = _unpack(rec["data"])
        pm = {"triangles": a["triangles"].astype(np.int64), "barycentric": a["barycentric"].astype(np.float64),
              "source_shape": int(a["source_shape"]), "target_shape": int(a["target_shape"])}
    return report, pm
