"""The 10 poses of the embedded bodies (POSES: bone -> world-axis rotation relative to the
parent) and their timeline: FRAMES, POSE_NAMES (the source's pose per frame), TARGET_ORDER
(the target's), MARKERS."""
from __future__ import annotations

import math

import numpy as np

FRAMES = list(range(1, 11))
POSE_NAMES = ["tpose", "arms_up", "crouch", "jump", "wave", "kick", "bow", "stride", "twist", "reach"]
# target frame f (1-based) shows pose TARGET_ORDER[f - 1]
TARGET_ORDER = [3, 7, 0, 9, 5, 1, 8, 2, 6, 4]
# timeline markers on the source's frames: name -> pose
MARKERS = {"crouch": "crouch", "jump": "jump", "wave": "wave", "bow": "bow"}


def _rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _R(*steps) -> np.ndarray:
    """Rotation applying steps (axis, degrees) in order, about world axes."""
    m = np.eye(3)
    for axis, deg in steps:
        m = _rot(axis, deg) @ m
    return m


# Each pose: bone -> rotation in world axes relative to its parent (applied at the bone's head);
# "loc" -> hips translation as a fraction of the body height. Axes: +X = the character's left,
# -Y = forward, +Z = up. Rx(+) tips an upright bone forward and a hanging bone backward;
# Ry(-) raises the left arm, Ry(+) raises the right arm; Rz(-) swings the left arm forward.
# No pose is the mirror image of another (that would make the set of poses symmetric).
POSES = {
    "tpose": {},
    "arms_up": {"upper_arm.L": _R(("Y", -75)), "upper_arm.R": _R(("Y", 75)),
                "forearm.L": _R(("Y", -20)), "forearm.R": _R(("Y", 20)), "head": _R(("X", -15))},
    "crouch": {"loc": (0, 0, -0.18), "spine": _R(("X", 25)),
               "thigh.L": _R(("X", -85)), "thigh.R": _R(("X", -70)),
               "shin.L": _R(("X", 105)), "shin.R": _R(("X", 95)), "foot.L": _R(("X", -25)),
               "upper_arm.L": _R(("Y", 40), ("Z", -60)), "upper_arm.R": _R(("Y", -40), ("Z", 60))},
    "jump": {"loc": (0, 0, 0.12), "spine": _R(("X", -12)), "head": _R(("X", -10)),
             "upper_arm.L": _R(("Y", -55)), "upper_arm.R": _R(("Y", 65)),
             "thigh.L": _R(("X", -35)), "thigh.R": _R(("X", -20)),
             "shin.L": _R(("X", 70)), "shin.R": _R(("X", 55))},
    "wave": {"upper_arm.R": _R(("Y", 20)), "forearm.R": _R(("Y", 80)), "upper_arm.L": _R(("Y", 70)),
             "head": _R(("Y", 15)), "chest": _R(("Y", 8))},
    "kick": {"thigh.L": _R(("X", -75)), "shin.L": _R(("X", 20)), "foot.L": _R(("X", 30)),
             "thigh.R": _R(("X", 5)), "spine": _R(("X", -15)),
             "upper_arm.L": _R(("Z", 25)), "upper_arm.R": _R(("Y", -20), ("Z", 35))},
    "bow": {"spine": _R(("X", 40)), "chest": _R(("X", 25)), "neck": _R(("X", 10)), "head": _R(("X", 15)),
            "upper_arm.L": _R(("Y", 70)), "upper_arm.R": _R(("Y", -70)),
            "thigh.L": _R(("X", -10)), "thigh.R": _R(("X", -10))},
    "stride": {"thigh.L": _R(("X", -35)), "shin.L": _R(("X", 10)),
               "thigh.R": _R(("X", 25)), "shin.R": _R(("X", 45)), "foot.R": _R(("X", -20)),
               "upper_arm.L": _R(("Y", 70), ("X", 30)), "upper_arm.R": _R(("Y", -70), ("X", -35)),
               "forearm.R": _R(("X", -20)), "spine": _R(("Z", -10))},
    "twist": {"spine": _R(("Z", 35)), "chest": _R(("Z", 25)), "head": _R(("Z", -30)),
              "upper_arm.L": _R(("Y", 45)), "upper_arm.R": _R(("Y", -45)), "forearm.L": _R(("Z", -60)),
              "thigh.R": _R(("X", -15)), "shin.R": _R(("X", 30))},
    "reach": {"upper_arm.L": _R(("Z", -80)), "upper_arm.R": _R(("Y", -80)),
              "spine": _R(("Y", 20)), "chest": _R(("Y", 15)),
              "thigh.R": _R(("Y", 20)), "shin.R": _R(("X", 20))},
}
