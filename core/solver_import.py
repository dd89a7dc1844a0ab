"""Importing cvxpy (the certificate's modelling layer, core.procrustes.sdp_relaxation) without
the scipy modules it only needs for atoms the certificate never uses.

`import cvxpy` 1.7 runs `from scipy.signal import convolve` (cvxpy.lin_ops.canon_backend),
`from scipy.signal import fftconvolve` (tree_mat) and `from scipy.stats import entropy`
(quantum_rel_entr): scipy.signal and scipy.stats are ~80 % of its import (1.1 -> 0.2 s of CPU
measured on the shared machine, the 10 shapes of cat/lion's `python -m core match` run in
~10 s). cvxpy() imports cvxpy with those names bound to small wrappers that import the real
function on their first call (so a convolution atom still works), and only while cvxpy is
imported: scipy.signal / scipy.stats not yet imported are put in sys.modules as stand-ins
for the duration of that import and removed after it, so any later `import scipy.signal`
(here or in Blender) gets the real module. Modules already imported are used as they are.

The stand-ins are used only where DEFER_SCIPY is set, which `python -m core` (core.cli) does:
that process runs nothing but our code. Inside Blender other add-ons share the interpreter,
and one importing scipy.signal on another thread during the window would get the stand-in,
so there cvxpy is imported as it is. If cvxpy's import fails with the stand-ins (a cvxpy
taking other names from these modules), the partial import is discarded and cvxpy is
imported as it is.
"""
from __future__ import annotations

import importlib
import sys
import threading
import types

# the names cvxpy's import takes from these modules (cvxpy 1.7)
DEFERRED = {"scipy.signal": ("convolve", "fftconvolve"), "scipy.stats": ("entropy",)}
_lock = threading.Lock()
DEFER_SCIPY = False  # set by core.cli (module docstring)


def _deferred(module: str, name: str):
    def call(*args, **kwargs):
        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"{module}.{name}, imported on the first call (core.solver_import)"
    return call


def cvxpy():
    """The cvxpy module (module docstring: imported without scipy.signal / scipy.stats)."""
    mod = sys.modules.get("cvxpy")
    if mod is not None and getattr(mod, "Problem", None) is not None:
        return mod
    with _lock:
        if not DEFER_SCIPY:
            import cvxpy as cp
            return cp
        placed = []
        try:
            for module, names in DEFERRED.items():
                if module not in sys.modules:
                    stand_in = types.ModuleType(module, f"stand-in for {module} while cvxpy is imported")
                    for name in names:
                        setattr(stand_in, name, _deferred(module, name))
                    sys.modules[module] = stand_in
                    placed.append((module, stand_in))
            try:
                import cvxpy as cp
            except ImportError:
                for name in [m for m in sys.modules if m == "cvxpy" or m.startswith("cvxpy.")]:
                    del sys.modules[name]
                cp = None
        finally:
            for module, stand_in in placed:
                if sys.modules.get(module) is stand_in:
                    del sys.modules[module]
        if cp is None:  # with the real scipy.signal / scipy.stats
            import cvxpy as cp
    return cp


def prefetch() -> threading.Thread | None:
    """Start cvxpy() on a daemon thread and return it (a matching that will certify overlaps
    the import with its eigenbases; a later cvxpy() waits for it on the lock); None when cvxpy
    is imported already."""
    mod = sys.modules.get("cvxpy")
    if mod is not None and getattr(mod, "Problem", None) is not None:
        return None
    from .threads import in_background

    return in_background(cvxpy, name="shapecoll-import-cvxpy")  # its failure: the certificate's import reports it
