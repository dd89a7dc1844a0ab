"""The dense correspondence's result (core.correspondence.correspond) and its JSON (no bpy)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .pointmap import PointMap


@dataclass
class CorrespondenceResult:
    """C (k1, k1): functions on A's base shape -> functions on B's base shape (the one the
    final map was read from); maps: PointMaps (the base pair first; with pairs="all" one per
    matched pair, in match order); distortion: conformal/area distortion summary of the base
    map (core.metrics.map_distortion); timings_s: seconds per stage: intermap (= guides +
    intermap_solve + icp + zoomout), pointmap, distortion, rhm and compose when run, total
    (the whole call); shape_differences (with its parts laplacians, eigenbases) when the base
    pair had to be re-based on a matched pair.
    base_pair (a, b); method; solve_size: basis size the analogy system was solved at;
    constant_fidelity {size: cos^2}; icp_iterations, icp_change; refine (None or "rhm");
    used_rig: whether skin weights guided the map; guides: the guide blocks used ("motion",
    "rig"; empty: the analogy map); guide_weights: {block: its weight in the joint space};
    guide_pairs: the matched pairs that guided it (those the map confirms:
    core.pose_alignment.consistent_pairs); dense_base_pair: the pair the map was built on
    (= base_pair), dense_base_scores {(a, b): pose-fit residual} of the candidate base pairs
    compared and dense_base_searched (whether others than the matching's were tried), with
    base="auto" (core.dense_base; timings_s then also has "dense_base")."""

    C: np.ndarray
    maps: list[PointMap]
    distortion: dict
    timings_s: dict
    base_pair: tuple[int, int] = (0, 0)
    method: str = "deblurred"
    solve_size: int = 0
    constant_fidelity: dict = field(default_factory=dict)
    icp_iterations: int = 0
    icp_change: float = 0.0
    refine: str | None = None
    regularizer: bool = True
    used_rig: bool = False
    guides: list = field(default_factory=list)
    guide_weights: dict = field(default_factory=dict)
    guide_pairs: list = field(default_factory=list)
    dense_base_pair: tuple = (0, 0)
    dense_base_scores: dict = field(default_factory=dict)
    dense_base_searched: bool = False

    @property
    def base_map(self) -> PointMap:
        return self.maps[0]

    def to_json(self) -> dict:
        return {
            "base_pair": [int(x) for x in self.base_pair], "method": self.method, "refine": self.refine,
            "regularizer": self.regularizer, "solve_size": int(self.solve_size), "k1": int(self.C.shape[0]),
            "constant_fidelity": {str(k): float(v) for k, v in self.constant_fidelity.items()},
            "icp_iterations": int(self.icp_iterations), "icp_change": float(self.icp_change),
            "distortion": self.distortion, "timings_s": {k: float(v) for k, v in self.timings_s.items()},
            "maps": [[int(m.source_index), int(m.target_index)] for m in self.maps],
            "used_rig": bool(self.used_rig), "guides": list(self.guides), "guide_weights": {k: float(v) for k, v in self.guide_weights.items()},
            "guide_pairs": [[int(a), int(b)] for a, b in self.guide_pairs],
            "dense_base_pair": [int(x) for x in self.dense_base_pair],
            "dense_base_searched": bool(self.dense_base_searched),
            "dense_base_scores": [[int(a), int(b), float(v)] for (a, b), v in self.dense_base_scores.items()],
        }
