"""The tables, growth rates and figures of the scaling sweeps (evaluation.scaling)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


MIN_FIT_SECONDS = 0.02

# stage columns: (column title, key in the worker's "stages")
STAGES = (
    ("Laplacians", "laplacians"),
    ("eigenbases", "eigenbases"),
    ("shape diff. rest", "shape_differences_rest"),
    ("alignment", "alignment"),
    ("certificate", "certificate"),
    ("inter-map", "intermap"),
    ("point-to-point", "pointmap"),
    ("RHM", "rhm"),
    ("corr. other", "correspond_other"),
    ("wall", "wall"),
)


# ---------------------------------------------------------------------------------------
# growth rate


def growth_exponent(sizes, times, min_time: float = MIN_FIT_SECONDS) -> tuple[float, int]:
    """(slope, points): least-squares slope of log(time) vs log(size) over the points with
    time >= min_time (NaN when fewer than 2 such points)."""
    s = np.asarray(sizes, float)
    t = np.asarray(times, float)
    keep = np.isfinite(t) & (t >= min_time) & (s > 0)
    if keep.sum() < 2:
        return float("nan"), int(keep.sum())
    slope = np.polyfit(np.log(s[keep]), np.log(t[keep]), 1)[0]
    return float(slope), int(keep.sum())


def _fmt_load(load) -> str:
    return "/".join(f"{x:.1f}" for x in load)


def _stage_rows(results: list[dict], size_key: str) -> list[list]:
    rows = []
    for r in results:
        st = r["stages"]
        row = [r[size_key] if size_key != "n_shapes" else r["n_shapes"],
               r["n_vertices"] if size_key == "n_shapes" else r["n_shapes"]]
        row += [st.get(key, float("nan")) for _, key in STAGES]
        rows.append(row)
    return rows


def _memory_rows(results: list[dict], size_key: str) -> list[list]:
    rows = []
    for r in results:
        rows.append([r[size_key], r["rss_imports_mib"], r["rss_inputs_mib"], r["peak_match_mib"], r["peak_mib"],
                     r["above_baseline_mib"], r.get("peak_with_rhm_mib", float("nan")),
                     r["rhm_above_baseline_mib"], r["accuracy"], r["dimension"], r["base_rounds"],
                     r["cache_stats_match"]["eigenbasis_n"], r.get("p2p_error", float("nan")),
                     r.get("p2p_error_rhm", float("nan")), r["process_s"], _fmt_load(r["load_avg"])])
    return rows


def _growth(results: list[dict], size_key: str) -> dict:
    sizes = [r[size_key] for r in results]
    out = {}
    for title, key in STAGES:
        times = [r["stages"].get(key, float("nan")) for r in results]
        out[key] = growth_exponent(sizes, times)
    out["memory"] = growth_exponent(sizes, [r["above_baseline_mib"] for r in results], min_time=1.0)
    return out


def _label_axes(ax, xlabel: str, ylabel: str, legend_size: int) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=legend_size)


def _saved(plt, fig, out, name: str, title: str) -> Path:
    """Title, save as out.figure_path(name) and close the figure; returns the path."""
    fig.suptitle(title)
    fig.tight_layout()
    p = out.figure_path(name)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _plot(out, axes: list[tuple[str, str, list[dict]]]) -> list[Path]:
    from .report import pyplot

    plt = pyplot()
    paths = []
    fig, axs = plt.subplots(1, len(axes), figsize=(6.5 * len(axes), 5), squeeze=False)
    for ax, (label, size_key, results) in zip(axs[0], axes):
        sizes = np.array([r[size_key] for r in results], float)
        colors = plt.get_cmap("tab20").colors
        for i, (title, key) in enumerate(STAGES):
            t = np.array([r["stages"].get(key, np.nan) for r in results], float)
            ok = np.isfinite(t) & (t > 0)
            if ok.sum() == 0:
                continue
            slope, _ = growth_exponent(sizes, t)
            lbl = f"{title} (~{label[0]}^{slope:.2f})" if np.isfinite(slope) else title
            if key == "wall":
                ax.loglog(sizes[ok], t[ok], "k-s", label=lbl, lw=2.5)
            else:
                ax.loglog(sizes[ok], t[ok], "o-", color=colors[2 * i], label=lbl, lw=1.2)
        _label_axes(ax, label, "seconds (upper bounds: shared machine)", 7)
    paths.append(_saved(plt, fig, out, "scaling_time", "shapecoll: time per stage (1 BLAS thread)"))
    fig, axs = plt.subplots(1, len(axes), figsize=(6.5 * len(axes), 5), squeeze=False)
    for ax, (label, size_key, results) in zip(axs[0], axes):
        sizes = np.array([r[size_key] for r in results], float)
        for key, lbl in (("peak_mib", "peak total"), ("above_baseline_mib", "peak above baseline"),
                         ("peak_with_rhm_mib", "peak total with RHM"),
                         ("rhm_above_baseline_mib", "above baseline with RHM"), ("rss_inputs_mib", "baseline")):
            m = np.array([r.get(key, np.nan) for r in results], float)
            ok = np.isfinite(m)
            if ok.any():
                ax.loglog(sizes[ok], m[ok], "o-", label=lbl)
        _label_axes(ax, label, "MiB (peak RSS of a fresh subprocess)", 8)
    paths.append(_saved(plt, fig, out, "scaling_memory", "shapecoll: peak memory"))
    return paths
