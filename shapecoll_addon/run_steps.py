"""The main-thread steps of a run around run_compute.compute: sample both sides, write the
result back; run_sync chains them.

sample_pair(context, source_obj, target_obj, source_req, target_req, uv_name, on_source) -> (sample_a, sample_b, seconds)
    both sides sampled (main thread; nothing stored; on_source(sample_a) before the target).
sample_rig_pair(context, source_obj, target_obj, n_poses, seed, uv_name) -> (sample_a, sample_b, seconds, info)
    both sides in the rest pose and n generated poses (samples of mode "RIG_POSES"); info:
    how the poses were generated (rig_poses.RigPoseSamples.info).
write_result(context, source_obj, target_obj, sample_a, sample_b, report, pointmap, save_samples=True)
    the write-back as one transaction (transaction.SceneTransaction): samples, result, labels;
    on a failure midway everything written is rolled back.
run_sync(context, source_obj, target_obj, ...) -> (report, pointmap, sample_a, sample_b)
    the whole thing on the main thread: sample, compute, write.
"""
from __future__ import annotations

import time

from . import labels, rig_poses, store
from .core.settings import MethodSettings
from .run_compute import compute, spectral_cache
from .transaction import SceneTransaction


def sample_rig_pair(context, source_obj, target_obj, n_poses: int, seed: int, uv_name: str = ""):
    """(sample_a, sample_b, seconds, info): both characters in their rest pose and `n_poses`
    generated poses (rig_poses.sample_rig_poses; main thread, the scene is left as it was)."""
    from .ops_sample import check_sides

    t0 = time.perf_counter()
    check_sides(source_obj, target_obj, context.scene)
    rs = rig_poses.sample_rig_poses(context, source_obj, target_obj, n_poses, seed, uv_name)
    return rs.sample_a, rs.sample_b, time.perf_counter() - t0, rs.info

def sample_pair(context, source_obj, target_obj, source_req: dict, target_req: dict, uv_name: str = "",
                on_source=None):
    """(sample_a, sample_b, seconds): both sides sampled as asked (main thread; nothing is
    stored, the scene is left as it was). source_req/target_req: {"mode", "frames", "keys"}
    as for ops_sample.sample_side. on_source(sample_a), when given, is called before the target
    is sampled (what the core can start meanwhile: batch.py). Raises SamplingError naming the object."""
    from .ops_sample import check_sides, sample_side

    t0 = time.perf_counter()
    check_sides(source_obj, target_obj, context.scene)
    sample_a, _ = sample_side(context, "source", source_obj, source_req["mode"], source_req.get("frames"),
                              source_req.get("keys"), uv_name, save=False)
    if on_source is not None:
        on_source(sample_a)
    sample_b, _ = sample_side(context, "target", target_obj, target_req["mode"], target_req.get("frames"),
                              target_req.get("keys"), "", save=False)
    return sample_a, sample_b, time.perf_counter() - t0


def _write(context, source_obj, target_obj, sample_a, sample_b, report, pointmap, save_samples: bool) -> dict:
    scene = context.scene
    if save_samples:
        store.save_sample(scene, "source", sample_a)
        store.save_sample(scene, "target", sample_b)
    if report["mode"] == "collection":
        report["written"] = labels.write_labels(scene, source_obj, target_obj, sample_a, sample_b, report)
    else:
        report["written"] = {}
    store.save_result(scene, report, pointmap)
    props = scene.shapecoll
    props.mode_used = report["mode"]
    for key in ("bone_agreement", "bone_agreement_baseline"):
        setattr(props, key, -1.0 if report.get(key) is None else report[key])
    if report["mode"] != "collection":
        props.pairs.clear()
        props.alignment_error = report["alignment_error"]
    return report


def write_result(context, source_obj, target_obj, sample_a, sample_b, report, pointmap,
                 save_samples: bool = True) -> dict:
    """Main thread: store the samples (save_samples) and the result, write the labels
    (collection mode), all or nothing: on a failure the scene is rolled back and the error
    raised. Returns the report with "written" (what was written where, see labels.py)."""
    with SceneTransaction(context, (source_obj, target_obj)):
        return _write(context, source_obj, target_obj, sample_a, sample_b, report, pointmap, save_samples)


def run_sync(context, source_obj, target_obj, source_req: dict, target_req: dict, settings: MethodSettings,
             static: bool = False, uv_name: str = "", progress=None, write: bool = True,
             use_rig: bool = True) -> tuple:
    """Sample both sides, compute, store and write labels, all on the calling (main) thread.

    Returns (report, pointmap, sample_a, sample_b). Raises ShapeCollError; the scene is
    untouched on error (and with write=False)."""
    settings.validate()
    sample_a, sample_b, t_sample = sample_pair(context, source_obj, target_obj, source_req, target_req, uv_name)
    cache = spectral_cache(context.scene.name_full, settings.laplacian)
    report, pointmap = compute(sample_a, sample_b, settings, static=static, progress=progress, cache=cache,
                               use_rig=use_rig)
    report["time_s"]["sample"] = round(t_sample, 3)
    if write:
        write_result(context, source_obj, target_obj, sample_a, sample_b, report, pointmap)
    return report, pointmap, sample_a, sample_b
