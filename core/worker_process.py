"""How the core starts a worker process of its own (no bpy): the `python -c` program that loads
this very core from its folder, and the Popen keywords (core.operator_pool's workers,
core.warm_workers'). Kept apart so that a light worker (the certificate's) imports nothing more."""
from __future__ import annotations

import os
import subprocess
import sys


def worker_bootstrap(arguments: str, run: str) -> str:
    """The `python -c` program of a worker process: `arguments` (lines reading sys.argv into
    names, core_dir among them), this core loaded from core_dir under a private package name
    (the same code as here, whatever this process calls its package), then `run`."""
    return ("import importlib.util, sys\n" + arguments
            + "spec = importlib.util.spec_from_file_location('_shapecoll_core_worker', core_dir + '/__init__.py',\n"
              "                                              submodule_search_locations=[core_dir])\n"
              "pkg = importlib.util.module_from_spec(spec)\n"
              "sys.modules[spec.name] = pkg\n"
              "spec.loader.exec_module(pkg)\n" + run)


def worker_popen_kwargs() -> dict:
    """subprocess.Popen keywords of a worker process: one BLAS thread, this process's import
    path, no console window on Windows."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    kw = {"creationflags": getattr(subprocess, "CREATE_NO_WINDOW", 0)} if sys.platform == "win32" else {}
    return {"env": env, **kw}
