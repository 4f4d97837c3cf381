"""Matplotlib for the report: the style, saving a figure, and the time-series panels."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from model import SimResult

from .facts import kpa_g
from .paper import DEG
from .studies import Study

_LABELS = {
    "p2": "p2 (kPa gauge)",
    "y": "stroke y (mm)",
    "v": "piston speed v (mm/s)",
    "theta": "opening theta (deg)",
    "current": "current (mA)",
    "gap": "gap x1 (mm)",
}


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend with the report's style (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "figure.dpi": 100,
            "savefig.dpi": 110,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "font.size": 9,
            "legend.fontsize": 8,
            "axes.titlesize": 10,
        }
    )
    return plt


def save(fig: Any, path: Path, *, layout: bool = True) -> str:
    """Write ``fig`` to ``path``, close it, and return the file's name (what the report links)."""
    if layout:
        fig.tight_layout()
    fig.savefig(path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name


def _display(key: str, r: SimResult) -> Any:
    s = r[key]
    if key == "p2":
        return kpa_g(s, r.params)
    if key == "theta":
        return s / DEG
    return s * 1e3  # y, v, current, gap: mm, mm/s, mA, mm


def _legend(fig: Any, axes: Any, hlines: dict[str, float] | None) -> int:
    """One legend for the four panels, below them, so that no curve hides behind it; its rows."""
    handles, labs = axes.ravel()[-1].get_legend_handles_labels()
    if hlines:
        for ax in axes.ravel():
            h, lb = ax.get_legend_handles_labels()
            if "target" in lb and "target" not in labs:
                handles.append(h[lb.index("target")])
                labs.append("target")
    ncol = 3 if len(labs) > 4 else len(labs)
    fig.legend(handles, labs, loc="lower center", ncol=ncol, frameon=False)
    return math.ceil(len(labs) / max(1, ncol))


def time_panels(
    plt: Any,
    curves: Sequence[tuple[str, SimResult, dict[str, Any]]],
    title: str,
    t_max: float,
    keys: Sequence[str] = ("p2", "y", "v", "theta"),
    hlines: dict[str, float] | None = None,
) -> Any:
    """A 2x2 figure of p2, y, v, theta (or other series) against time, one line per curve."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.6), sharex=True)
    for ax, key in zip(axes.ravel(), keys, strict=True):
        for lab, r, style in curves:
            ax.plot(r.t, _display(key, r), label=lab, **style)
        if hlines and key in hlines:
            ax.axhline(hlines[key], color="k", lw=0.8, ls=":", label="target")
        ax.set_ylabel(_LABELS[key])
        ax.set_xlim(0, t_max)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    rows = _legend(fig, axes, hlines)
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.035 * rows + 0.01, 1, 1))
    return fig


def sweep_figure(plt: Any, st: Study, title: str, t_max: float, path: Path) -> str:
    """The four time panels of a study, one colour per case (dashed: a substitute run)."""
    cmap = plt.get_cmap("viridis")
    curves = []
    k = len(st.cases)
    for j, c in enumerate(st.cases):
        col = cmap(j / max(1, k - 1) * 0.9)
        if c.result is not None:
            curves.append((c.label, c.result, {"color": col, "lw": 1.5}))
        elif c.substitute is not None:
            curves.append((c.substitute_label, c.substitute, {"color": col, "lw": 1.2, "ls": "--"}))
    fig = time_panels(plt, curves, title, t_max)
    return save(fig, path, layout=False)
