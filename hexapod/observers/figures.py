"""How every figure of the project is written: one style, PNG at 150 dpi plus SVG.

Input: a matplotlib figure and the PNG path. Output: ``<name>.png`` (150 dpi, for the
reports) and ``<name>.svg`` (vector, for a paper), the figure closed. Layout by
matplotlib's constrained layout (labels never overlap); legends outside the axes where
they would cover data (:func:`legend_outside`).
"""

from __future__ import annotations

from pathlib import Path

DPI = 150
#: One colour per joint and foot point (Okabe-Ito, colour-blind safe), as in the recordings.
JOINT_COLORS = {"hip": "#0072B2", "knee": "#E69F00", "ankle": "#009E73"}
LIMIT_COLOR = "#D55E00"  # +-tau_max
WINDOW_COLOR = "0.85"  # the metrics window's shading


def pyplot():
    """matplotlib.pyplot on the Agg backend with the project's style (make figures with
    ``layout="constrained"``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "axes.grid": True, "grid.alpha": 0.3,
        "font.size": 9, "axes.titlesize": 10, "legend.fontsize": 8,
        "svg.fonttype": "none", "savefig.dpi": DPI,
    })  # fmt: skip
    return plt


def save_figure(fig, path: Path) -> Path:
    """Write ``path`` (.png, 150 dpi) and the same figure as .svg beside it; close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fig.savefig(path, dpi=DPI)
    fig.savefig(path.with_suffix(".svg"))
    plt.close(fig)
    return path


def shade_window(ax, window, label: str = "metrics window") -> None:
    """Shade the analysis window [t0, t1] [s] on a time axis."""
    if window:
        ax.axvspan(window[0], window[1], color=WINDOW_COLOR, alpha=0.5, lw=0, zorder=0,
                   label=label)  # fmt: skip


def legend_outside(ax_or_fig, **kw):
    """A legend to the right of the axes (or below the figure), never over the data."""
    if hasattr(ax_or_fig, "add_subplot"):  # a figure
        return ax_or_fig.legend(loc="outside lower center", ncols=kw.pop("ncols", 4), **kw)
    return ax_or_fig.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0,
                            **kw)  # fmt: skip
