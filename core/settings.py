"""The method's settings with METHOD.md's defaults, shared by the CLI and the Blender side."""
from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields

from .errors import ShapeCollError

INNER_PRODUCTS = ("conformal", "area", "extrinsic", "auto")
LAPLACIANS = ("auto", "mesh", "pieces", "point_cloud")
REFINES = (None, "rhm")
MIN_K1 = 3  # the constant function plus at least two


class SettingsError(ShapeCollError):
    """A method setting is out of its range (the message names the option)."""


def option_name(field_name: str) -> str:
    """The command-line spelling of a setting: inner_product -> --inner-product."""
    return "--" + field_name.replace("_", "-")


@dataclass
class MethodSettings:
    """Every tunable of the pipeline. Defaults are the method's; no per-data-set tuning.

    inner_product: "conformal", "area", "extrinsic" or "auto" (shape-difference type for matching)
    beta: share of MDS energy kept when choosing the embedding dimension, in (0, 1]
    k1: basis size on base shapes (>= 3); k2: basis size on other shapes (None: the k2 -> inf limit)
    alpha: weight of the Laplacian-commutativity regularizer in the inter-map (>= 0)
    refine: None or "rhm" (Reversible Harmonic Maps after the deblurred map)
    seed: seeds every random choice (the initial base pair among them), an integer >= 0
    laplacian: "auto", "mesh", "pieces" or "point_cloud" (see core.laplacian)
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

    def validate(self, names: dict | None = None) -> "MethodSettings":
        """Return self, or raise SettingsError with one line naming the first bad setting.

        names: {field: how the caller spells it} (default: the command-line flag, e.g.
        "--k1"; the panel passes its labels)."""
        names = names or {}

        def bad(name: str, problem: str):
            value = getattr(self, name)
            shown = f"{value!r}" if isinstance(value, str) else f"{value:g}" if isinstance(value, float) else f"{value}"
            raise SettingsError(f"{names.get(name, option_name(name))} {shown}: {problem}")

        def choice(name, allowed):
            if getattr(self, name) not in allowed:
                bad(name, "must be one of " + ", ".join("none" if a is None else a for a in allowed))

        def integer(name, lo):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < lo:
                bad(name, f"must be an integer >= {lo}")

        def real(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                bad(name, "must be a finite number")
            return float(v)

        choice("inner_product", INNER_PRODUCTS)
        if not 0.0 < real("beta") <= 1.0:
            bad("beta", "must be in (0, 1] (the share of MDS energy kept)")
        integer("k1", MIN_K1)
        if self.k2 is not None:
            integer("k2", 1)
        if real("alpha") < 0.0:
            bad("alpha", "must be >= 0 (the regularizer's weight)")
        choice("refine", REFINES)
        integer("seed", 0)
        choice("laplacian", LAPLACIANS)
        return self

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))
