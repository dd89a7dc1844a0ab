"""Which mode a run is in: collection, two-shape (issue 8) and, for a static run, how the
two characters are mapped (issue 14).

two_shape_reason(sample_a, sample_b, static) -> str | None
    why a run is in two-shape mode (`static`, or a side with a single shape), or None.
static_method_of(context, source_obj, target_obj, asked="auto", use_rig=True) -> (method, why)
    "rig" (both put in the same generated rig poses, rig_poses.py, then the collection path)
    when their armatures' bones correspond, "modal" (modal-analysis two-shape mode) otherwise
    or when asked.
"""
from __future__ import annotations

from . import rig_poses
from .core.errors import ShapeCollError


def two_shape_reason(sample_a, sample_b, static: bool) -> str | None:
    """Why this run is in two-shape mode (one line), or None for collection mode."""
    if static:
        return "two-shape mode (--static / Two-Shape Mode)"
    single = [f"{s.character} ({s.label_text(0)})" for s in (sample_a, sample_b) if s.n_shapes == 1]
    if single:
        return (f"two-shape mode: only one shape was sampled on {' and '.join(single)}; "
                "sample at least 2 frames or shape keys on each side for pose matching")
    return None


STATIC_METHODS = ("auto", "rig", "modal")


def static_method_of(context, source_obj, target_obj, asked: str = "auto", use_rig: bool = True) -> tuple:
    """("rig" or "modal", one line saying why) for a static run. asked "rig" raises
    ShapeCollError (the reason alone, e.g. "X is not driven by one armature") when the
    characters cannot be put in rig poses; "auto" picks
    rig poses when they can and the rig may be used (use_rig), modal analysis otherwise."""
    if asked not in STATIC_METHODS:
        raise ShapeCollError(f"static method {asked!r}: use one of {', '.join(STATIC_METHODS)}")
    if asked == "modal":
        return "modal", "static method: modal analysis (asked)"
    bm, why = rig_poses.rig_pose_support(source_obj, target_obj, context.scene)
    if asked == "rig":
        if why:
            raise ShapeCollError(why)
        return "rig", f"static method: rig poses (asked; bones correspond: {bm.reason})"
    if not use_rig:
        return "modal", "static method: modal analysis (rig information switched off)"
    if why:
        return "modal", f"static method: modal analysis ({why})"
    return "rig", f"static method: rig poses (bones correspond: {bm.reason})"
