"""The method's settings with METHOD.md's defaults, shared by the CLI and the Blender side."""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class MethodSettings:
    """Every tunable of the pipeline. Defaults are the method's; no per-data-set tuning.

    inner_product: "conformal", "area", "extrinsic" or "auto" (shape-difference type for matching)
    beta: share of MDS energy kept when choosing the embedding dimension
    k1: basis size on base shapes; k2: basis size on other shapes (None: the k2 -> inf limit)
    alpha: weight of the Laplacian-commutativity regularizer in the inter-map
    refine: None or "rhm" (Reversible Harmonic Maps after the deblurred map)
    seed: seeds every random choice (the initial base pair among them)
    laplacian: "auto", "mesh" or "point_cloud" (see core.laplacian)
    """

    inner_product: str = "auto"
    beta: float = 0.95
    k1: int = 50
    k2: int | None = None
    alpha: float = 0.1
    refine: str | None = None
    seed: int = 0
    laplacian: str = "auto"

    def to_dict(self) -> dict:
        return asdict(self)
