"""Output of one experiment: markdown tables on stdout and in tables.md, raw numbers in
results.json, PNG plots; all under <root>/<experiment>/."""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def markdown_table(headers: list[str], rows: list[list]) -> str:
    """A markdown table; floats with 4 significant digits."""
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return f"{v:.4g}"
        return str(v)
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


class Output:
    """Collects one experiment's tables, numbers and figures."""

    def __init__(self, root: Path, experiment: str):
        self.dir = Path(root) / experiment
        self.dir.mkdir(parents=True, exist_ok=True)
        self.experiment = experiment
        self._tables: list[str] = []
        self.results: dict = {
            "experiment": experiment,
            "command": " ".join([os.path.basename(sys.executable), "-m", "evaluation"] + sys.argv[1:]),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS")},
        }

    def table(self, title: str, headers: list[str], rows: list[list], note: str = "") -> str:
        """Print a titled markdown table now (and keep it for tables.md)."""
        text = f"### {title}\n\n{markdown_table(headers, rows)}\n" + (f"\n{note}\n" if note else "")
        print(text, flush=True)
        self._tables.append(text)
        return text

    def record(self, key: str, value) -> None:
        """Store raw numbers under results.json[key]."""
        self.results[key] = _jsonable(value)

    def figure_path(self, name: str) -> Path:
        """Where to save a PNG called `name` (without extension)."""
        return self.dir / f"{name}.png"

    def close(self) -> None:
        (self.dir / "tables.md").write_text("\n".join(self._tables))
        self.results["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        (self.dir / "results.json").write_text(json.dumps(self.results, indent=1))


def pyplot():
    """matplotlib.pyplot with the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
