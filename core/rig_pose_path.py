"""The path of generated poses (core.rig_pose_generator; no bpy): n poses walking rest ->
key 1 -> key 2 ... (each bone's rotation relative to its parent interpolated), and a pose
set's rotations in one rig's world space."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .retarget import hierarchy_order

if TYPE_CHECKING:
    from .rig_pose_generator import PoseSet


def key_count(n: int) -> int:
    """Key poses of a path of n poses: about one in three (at least 2)."""
    return max(2, int(round(n / 3)))


def segment_lengths(n: int, n_keys: int) -> list[int]:
    """Poses per segment of the path rest -> key 1 -> ... -> key n_keys (as even as can be)."""
    base, extra = divmod(int(n), int(n_keys))
    return [base + (1 if k < extra else 0) for k in range(n_keys)]


def _local(W: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Rotations relative to rest W (m, 3, 3) as rotations relative to the parent's."""
    p = np.asarray(parents)
    L = W.copy()
    has = p >= 0
    L[has] = np.swapaxes(W[p[has]], -1, -2) @ W[has]
    return L


def _path(keys: list, lengths: list, parents: np.ndarray) -> list:
    """Poses along rest = keys[0] -> keys[1] -> ...: segment k holds lengths[k] poses, evenly
    spaced, the last one keys[k + 1]; each bone's rotation relative to its parent is
    interpolated (slerp), so a chain bends smoothly from one key to the next."""
    from scipy.spatial.transform import Rotation, Slerp

    out = []
    for k, steps in enumerate(lengths):
        La, Lb = _local(keys[k], parents), _local(keys[k + 1], parents)
        ts = np.arange(1, steps + 1) / steps
        Lt = np.stack([Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([x, y])))(ts).as_matrix()
                       for x, y in zip(La, Lb)], axis=1)  # (steps, m, 3, 3)
        for L in Lt:
            W = np.empty_like(L)
            for bone in hierarchy_order(parents):
                q = int(parents[bone])
                W[bone] = L[bone] if q < 0 else W[q] @ L[bone]
            out.append(W)
    return out


def world_rotations(poses: PoseSet, frame: np.ndarray) -> np.ndarray:
    """(n, m, 3, 3) the poses' rotations relative to rest in world space for the rig whose
    character frame (core.retarget.character_frame, world space) is `frame`."""
    F = np.asarray(frame, float)
    return F @ poses.rotations @ F.T
