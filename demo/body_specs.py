"""The two embedded bodies in their rest T-pose: bone names and parents, BodySpec, and the
proportions of SlimBody (slim_spec) and HeavyBody (heavy_spec)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

BONE_NAMES = ["hips", "spine", "chest", "neck", "head",
              "upper_arm.L", "forearm.L", "upper_arm.R", "forearm.R",
              "thigh.L", "shin.L", "foot.L", "thigh.R", "shin.R", "foot.R"]
_PARENT = {"spine": "hips", "chest": "spine", "neck": "chest", "head": "neck",
           "upper_arm.L": "chest", "forearm.L": "upper_arm.L",
           "upper_arm.R": "chest", "forearm.R": "upper_arm.R",
           "thigh.L": "hips", "shin.L": "thigh.L", "foot.L": "shin.L",
           "thigh.R": "hips", "shin.R": "thigh.R", "foot.R": "shin.R"}


@dataclass
class BodySpec:
    """A character in its rest T-pose (Z up, facing -Y, its left = +X), metres.

    joints: named points; bones: name -> (head joint, tail joint, radius used for skinning);
    blobs: (start point, end point, surface radius) capsules/balls of the metaball body;
    resolution: metaball polygonization step (sets the vertex count).
    """

    name: str
    height: float
    joints: dict[str, tuple]
    bones: dict[str, tuple]
    blobs: list[tuple] = field(default_factory=list)
    resolution: float = 0.025


def _spec(name, height, hip_w, shoulder_w, pelvis_z, leg_len, arm_len, r, resolution) -> BodySpec:
    """Body from a few proportions; r holds surface radii of the parts."""
    knee_z = pelvis_z - 0.05 - leg_len * 0.5
    ankle_z = 0.06
    chest_z = pelvis_z + (height - pelvis_z) * 0.45
    shoulder_z = pelvis_z + (height - pelvis_z) * 0.62
    neck_z = pelvis_z + (height - pelvis_z) * 0.70
    head_z = neck_z + (height - neck_z) * 0.35
    top_z = height
    j = {
        "pelvis": (0, 0, pelvis_z), "chest": (0, 0, chest_z), "neck": (0, 0, neck_z),
        "head": (0, 0, head_z), "top": (0, 0, top_z),
    }
    for s, sx in (("L", 1), ("R", -1)):
        j[f"shoulder.{s}"] = (sx * shoulder_w, 0, shoulder_z)
        j[f"elbow.{s}"] = (sx * (shoulder_w + arm_len * 0.5), 0, shoulder_z)
        j[f"wrist.{s}"] = (sx * (shoulder_w + arm_len), 0, shoulder_z)
        j[f"hand.{s}"] = (sx * (shoulder_w + arm_len + r["hand"] * 1.6), 0, shoulder_z)
        j[f"hip.{s}"] = (sx * hip_w, 0, pelvis_z - 0.05)
        j[f"knee.{s}"] = (sx * hip_w, -0.01, knee_z)
        j[f"ankle.{s}"] = (sx * hip_w, 0, ankle_z)
        j[f"toe.{s}"] = (sx * hip_w, -r["foot_len"], r["foot"] * 0.8)
    # the trunk: pelvis -> spine joint -> chest -> neck
    mid = tuple((a + b) / 2 for a, b in zip(j["pelvis"], j["chest"]))
    j["spine"] = mid
    bones = {
        "hips": ("pelvis", "spine", r["hips"]),
        "spine": ("spine", "chest", r["belly"]),
        "chest": ("chest", "neck", r["chest"]),
        "neck": ("neck", "head", r["neck"]),
        "head": ("head", "top", r["head"]),
    }
    for s in ("L", "R"):
        bones[f"upper_arm.{s}"] = (f"shoulder.{s}", f"elbow.{s}", r["upper_arm"])
        bones[f"forearm.{s}"] = (f"elbow.{s}", f"hand.{s}", r["forearm"])
        bones[f"thigh.{s}"] = (f"hip.{s}", f"knee.{s}", r["thigh"])
        bones[f"shin.{s}"] = (f"knee.{s}", f"ankle.{s}", r["shin"])
        bones[f"foot.{s}"] = (f"ankle.{s}", f"toe.{s}", r["foot"])
    P = {k: np.array(v, float) for k, v in j.items()}
    hz = (P["head"] + P["top"]) / 2
    blobs = [
        (P["pelvis"] + [0, 0, -0.02], P["spine"], r["hips"]),
        (P["spine"], P["chest"], r["belly"]),
        (P["spine"] + [0, -r["belly"] * 0.25, 0], P["spine"] + [0, -r["belly"] * 0.25, 0], r["belly"] * 0.9),
        (P["chest"], P["shoulder.L"] * [0, 0, 1] - [0, 0, 0.3 * r["chest"]], r["chest"]),
        (P["neck"] + [0, 0, -0.02], P["head"] + [0, 0, 0.02], r["neck"]),
        (hz, hz, r["head"]),
        (hz + [0, -r["head"] * 0.55, -r["head"] * 0.15], hz + [0, -r["head"] * 0.55, -r["head"] * 0.15],
         r["head"] * 0.35),  # nose/snout: a front cue
    ]
    for s in ("L", "R"):
        blobs += [
            (P["chest"] * [0, 0, 1] + P[f"shoulder.{s}"] * [0.5, 0, 0] + [0, 0, P[f"shoulder.{s}"][2] - P["chest"][2]],
             P[f"shoulder.{s}"], r["upper_arm"] * 1.15),
            (P[f"shoulder.{s}"], P[f"elbow.{s}"], r["upper_arm"]),
            (P[f"elbow.{s}"], P[f"wrist.{s}"], r["forearm"]),
            (P[f"wrist.{s}"], P[f"hand.{s}"], r["hand"]),
            (P[f"hip.{s}"] + [0, 0, 0.05], P[f"knee.{s}"], r["thigh"]),
            (P[f"knee.{s}"], P[f"ankle.{s}"], r["shin"]),
            (P[f"ankle.{s}"] + [0, 0.03, 0], P[f"toe.{s}"], r["foot"]),
        ]
    return BodySpec(name, height, j, bones, blobs, resolution)


def slim_spec() -> BodySpec:
    return _spec("SlimBody", height=1.95, hip_w=0.09, shoulder_w=0.17, pelvis_z=1.0, leg_len=0.9,
                 arm_len=0.56,
                 r=dict(hips=0.13, belly=0.12, chest=0.14, neck=0.05, head=0.11, upper_arm=0.048,
                        forearm=0.04, hand=0.045, thigh=0.07, shin=0.05, foot=0.04, foot_len=0.16),
                 resolution=0.025)


def heavy_spec() -> BodySpec:
    return _spec("HeavyBody", height=1.85, hip_w=0.14, shoulder_w=0.25, pelvis_z=0.85, leg_len=0.75,
                 arm_len=0.52,
                 r=dict(hips=0.2, belly=0.23, chest=0.2, neck=0.07, head=0.13, upper_arm=0.085,
                        forearm=0.07, hand=0.065, thigh=0.12, shin=0.09, foot=0.06, foot_len=0.2),
                 resolution=0.034)

