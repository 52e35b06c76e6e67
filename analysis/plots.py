"""Figures as PNG bytes: representation embeddings, transfer scatter + trends, training curves,
out-of-distribution sweeps.

Figures are built on ``matplotlib.figure.Figure`` with an explicit Agg canvas and never touch
``pyplot``: no global figure registry to leak, no GUI backend picked up from the environment, safe
to call from a CLI or a worker thread. Every function returns the PNG file's bytes, ready to be
written to disk or embedded in an HTML report as a data URI.

A method keeps its colour in every figure (CASNET blue, HCP-I orange, HCP-E green, Expert grey,
others from the tab10 cycle in order of appearance) so figures read together.
"""

from __future__ import annotations

import io
import os
import re
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter

from analysis.representations import Embedding
from analysis.transfer import SweepSummary, TransferAnalysis
from casnet_warp.rundir import read_progress_csv

__all__ = [
    "embedding_scatter_png",
    "figure_to_png",
    "method_colors",
    "sweep_png",
    "training_curves_png",
    "transfer_scatter_png",
]

_TAB10 = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
    "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
]  # fmt: skip
_TAB20 = [
    "#1f77b4", "#aec7e8", "#ff7f0e", "#ffbb78", "#2ca02c", "#98df8a", "#d62728", "#ff9896",
    "#9467bd", "#c5b0d5", "#8c564b", "#c49c94", "#e377c2", "#f7b6d2", "#7f7f7f", "#c7c7c7",
    "#bcbd22", "#dbdb8d", "#17becf", "#9edae5",
]  # fmt: skip
_KNOWN = {"casnet": "#1f77b4", "hcp-i": "#ff7f0e", "hcp-e": "#2ca02c", "expert": "#7f7f7f"}
_MARKERS = ["o", "s", "^", "D", "v", "P", "X", "<", ">", "*"]
_DPI = 144


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _style(ax, labelsize: float = 9.5) -> None:
    ax.grid(True, color="#e6e6e6", linewidth=0.8)
    ax.set_axisbelow(True)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    for side in ("left", "bottom"):
        ax.spines[side].set_color("#888888")
    ax.tick_params(colors="#444444", labelsize=labelsize)


def figure_to_png(fig: Figure, dpi: int = _DPI) -> bytes:
    """Render a figure to PNG bytes (no timestamp or version in the metadata)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white", metadata={"Software": None})
    return buf.getvalue()


def method_colors(methods: Sequence[str]) -> dict[str, str]:
    """Stable colour per method name: the known baselines fixed, others from tab10."""
    out: dict[str, str] = {}
    taken = set()
    for m in methods:
        c = _KNOWN.get(m.lower().replace("_", "-"))
        if c is not None:
            out[m] = c
            taken.add(c)
    free = [c for c in _TAB10 if c not in taken]
    i = 0
    for m in methods:
        if m not in out:
            out[m] = free[i % len(free)]
            i += 1
    return out


def _natural_key(s: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def embedding_scatter_png(
    embedding: Embedding | np.ndarray,
    labels: Sequence | np.ndarray | None = None,
    *,
    title: str = "",
    legend_title: str = "DOV group",
    dpi: int = _DPI,
) -> bytes:
    """Scatter of a 2-D embedding coloured by group, legend outside the axes.

    Args:
        embedding: an Embedding, or coords (N, 2).
        labels: (N,) group labels; defaults to the Embedding's labels.
        title: axes title; defaults to the method name ("t-SNE", "PCA").
    """
    if isinstance(embedding, Embedding):
        coords = embedding.coords
        lab = np.asarray(embedding.labels if labels is None else labels)
        default_title = {"tsne": "t-SNE", "pca": "PCA"}.get(embedding.method, embedding.method)
        if embedding.method == "pca" and embedding.explained_variance_ratio is not None:
            ev = embedding.explained_variance_ratio
            axis_names = [f"PC{i + 1} ({100 * v:.0f} % var.)" for i, v in enumerate(ev[:2])]
        else:
            axis_names = [f"{default_title} 1", f"{default_title} 2"]
    else:
        coords = np.asarray(embedding, dtype=np.float64)
        lab = np.asarray([""] * coords.shape[0] if labels is None else labels)
        default_title, axis_names = "", ["dim 1", "dim 2"]
    if coords.ndim != 2 or coords.shape[1] < 2:
        raise ValueError(f"embedding coords must be (N, 2), got shape {coords.shape}")
    if lab.shape[0] != coords.shape[0]:
        raise ValueError(f"{lab.shape[0]} labels for {coords.shape[0]} points")
    groups = sorted({str(g) for g in lab}, key=_natural_key)
    palette = _TAB10 if len(groups) <= 10 else _TAB20
    lab_str = np.array([str(g) for g in lab])

    # Sized for half a page width: the report shows t-SNE and PCA side by side.
    fig = _new_figure(6.0, 4.7)
    ax = fig.add_subplot()
    _style(ax, labelsize=10)
    for i, g in enumerate(groups):
        pts = coords[lab_str == g]
        ax.scatter(
            pts[:, 0],
            pts[:, 1],
            s=32,
            color=palette[i % len(palette)],
            # Past 20 groups colours repeat; the marker keeps them apart.
            marker=_MARKERS[(i // len(palette)) % len(_MARKERS)],
            alpha=0.85,
            edgecolors="white",
            linewidths=0.4,
            label=g,
        )
    ax.set_xlabel(axis_names[0], fontsize=11)
    ax.set_ylabel(axis_names[1], fontsize=11)
    if title or default_title:
        ax.set_title(title or default_title, fontsize=13, loc="left")
    if len(groups) > 1 or groups[0]:
        ax.legend(
            title=legend_title,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            frameon=False,
            fontsize=10,
            title_fontsize=10,
            ncols=1 if len(groups) <= 16 else 2,
            markerscale=1.3,
        )
    return figure_to_png(fig, dpi)


def transfer_scatter_png(
    analyses: Sequence[TransferAnalysis],
    *,
    xlabel: str = "DOV distance to nearest training robot",
    ylabel: str = "zero-shot performance",
    title: str = "",
    dpi: int = _DPI,
) -> bytes:
    """Per-method scatter of performance against distance with its least-squares trend.

    The legend gives each method's slope and Spearman rho with its bootstrap interval.
    """
    if not analyses:
        raise ValueError("transfer_scatter_png needs at least one TransferAnalysis")
    colors = method_colors([a.method for a in analyses])
    fig = _new_figure(7.2, 4.8)
    ax = fig.add_subplot()
    _style(ax)
    for i, a in enumerate(analyses):
        c = colors[a.method]
        sp = a.spearman
        label = (
            f"{a.method or 'method ' + str(i + 1)}: slope {a.trend.slope:.3g}, "
            f"ρ = {sp.rho:.2f} [{sp.ci_low:.2f}, {sp.ci_high:.2f}]"
        )
        ax.scatter(
            a.distances,
            a.performance,
            s=30,
            color=c,
            marker=_MARKERS[i % len(_MARKERS)],
            alpha=0.8,
            edgecolors="white",
            linewidths=0.4,
            label=label,
        )
        xs = np.linspace(a.distances.min(), a.distances.max(), 50)
        ax.plot(xs, a.trend(xs), color=c, linewidth=2.0, alpha=0.9)
    ax.set_xlabel(xlabel, fontsize=10)
    ax.set_ylabel(ylabel, fontsize=10)
    if title:
        ax.set_title(title, fontsize=12, loc="left")
    # Below the axes: a legend inside would sit on points somewhere for some family.
    fig.legend(loc="outside lower center", frameon=False, fontsize=10, ncols=1)
    return figure_to_png(fig, dpi)


def _runs_from(logs) -> dict[str, Mapping[str, np.ndarray]]:
    if isinstance(logs, (str, os.PathLike)):
        return {"": read_progress_csv(logs)}
    if not isinstance(logs, Mapping) or not logs:
        raise ValueError("logs must be a CSV path, a column mapping, or run name -> columns")
    first = next(iter(logs.values()))
    if isinstance(first, Mapping):
        return dict(logs)
    return {"": logs}


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (causal, like the training it shows); y holds finite values."""
    if window <= 1:
        return y
    out = np.empty_like(y)
    for i in range(y.size):
        seg = y[max(0, i - window + 1) : i + 1]
        out[i] = np.mean(seg)
    return out


def training_curves_png(
    logs,
    *,
    y: str | Sequence[str] = "rollout/ep_return_mean",
    x: str = "time/steps",
    smooth: int = 1,
    title: str = "",
    dpi: int = _DPI,
) -> bytes:
    """Training curves from CSV logs: one panel per y column, one line per run.

    Args:
        logs: a progress.csv path, a mapping column -> (n_rows,) array (one run), or run name ->
            such a mapping (several runs, e.g. one per method or seed).
        y: column(s) to plot, namespaced like "rollout/ep_return_mean".
        x: x column; rows without it fall back to the row index for runs that lack it.
        smooth: trailing moving-average window in logged points (1 = raw).
    """
    runs = _runs_from(logs)
    ys = [y] if isinstance(y, str) else list(y)
    if not ys:
        raise ValueError("training_curves_png needs at least one y column")
    for key in ys:
        if not any(key in cols for cols in runs.values()):
            have = sorted({k for cols in runs.values() for k in cols})
            raise ValueError(f"no run logs column {key!r}; columns present: {have}")
    colors = method_colors([n or "run" for n in runs])
    ncols = min(len(ys), 2)
    nrows = (len(ys) + ncols - 1) // ncols
    fig = _new_figure(7.2 if ncols == 1 else 11.0, 4.2 * nrows)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, key in zip(axes, ys, strict=False):
        _style(ax, labelsize=10)
        # 1.5M rather than 1.5 with a detached "1e6" in the corner.
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        for name, cols in runs.items():
            if key not in cols:
                continue
            yy = np.asarray(cols[key], dtype=np.float64)
            xx = (
                np.asarray(cols[x], dtype=np.float64)
                if x in cols
                else np.arange(yy.size, dtype=float)
            )
            ok = np.isfinite(yy) & np.isfinite(xx)
            if not ok.any():
                continue
            xv, yv = xx[ok], yy[ok]
            order = np.argsort(xv, kind="stable")
            xv, yv = xv[order], yv[order]
            c = colors[name or "run"]
            if smooth > 1:
                ax.plot(xv, yv, color=c, linewidth=0.8, alpha=0.25)
            ax.plot(xv, _smooth(yv, smooth), color=c, linewidth=1.8, label=name or None)
        ax.set_title(key, fontsize=12, loc="left")
        ax.set_xlabel(x if any(x in c for c in runs.values()) else "log row", fontsize=11)
        if any(runs):
            ax.legend(frameon=False, fontsize=10)
    for ax in axes[len(ys) :]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=12, x=0.01, ha="left")
    return figure_to_png(fig, dpi)


def sweep_png(
    sweeps: Mapping[str, SweepSummary],
    *,
    xlabel: str = "DOV limit enlargement over training (fraction)",
    ylabel: str = "normalised score (%)",
    title: str = "",
    reference_lines: Sequence[float] = (0.0, 100.0),
    dpi: int = _DPI,
) -> bytes:
    """Mean and confidence band per method across sweep levels (the paper's OOD figure).

    Args:
        sweeps: method -> SweepSummary.
        reference_lines: horizontal guides, by default 0 % (random actions) and 100 % (expert).
    """
    if not sweeps:
        raise ValueError("sweep_png needs at least one method")
    colors = method_colors(list(sweeps))
    fig = _new_figure(7.2, 4.4)
    ax = fig.add_subplot()
    _style(ax)
    for yref in reference_lines:
        ax.axhline(yref, color="#bbbbbb", linewidth=1.0, linestyle="--")
    for i, (name, s) in enumerate(sweeps.items()):
        c = colors[name]
        ax.fill_between(s.levels, s.ci_low, s.ci_high, color=c, alpha=0.18, linewidth=0)
        ax.plot(s.levels, s.mean, color=c, marker=_MARKERS[i % len(_MARKERS)], label=name)
    ax.set_xlabel(xlabel, fontsize=10)
    ax.set_ylabel(ylabel, fontsize=10)
    if title:
        ax.set_title(title, fontsize=12, loc="left")
    ax.legend(frameon=False, fontsize=9)
    return figure_to_png(fig, dpi)
