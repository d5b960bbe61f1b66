"""Figure helpers for the studies: matplotlib's object API on the Agg canvas, no pyplot state,
no ``show()``; every axis labelled with its unit."""

from __future__ import annotations

from pathlib import Path

from quadgen.model.extras import require


def require_matplotlib() -> None:
    """Refuse at once, in one line, when matplotlib (the studies extra) is missing.  The study
    modules import this module at the top and matplotlib only here, so that the core (``quadgen
    bench`` runs parts of the Monte Carlo study) never needs it."""
    require("matplotlib", "simulate")


def new_figure(rows: int, cols: int = 1, width: float = 7.0, height_per_row: float = 2.6, title: str = ""):
    """A Figure and its axes grid (always a 2-D list)."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height_per_row * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    if title:
        fig.suptitle(title)
    return fig, axes


def label(ax, xlabel: str, ylabel: str, title: str = "", legend: bool = True) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize="medium")
    ax.grid(True, alpha=0.3)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small")


def save(fig, folder: Path, name: str) -> str:
    """Write ``folder/name.png`` (the folder is created); returns the path as a string."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=110, metadata={"Software": None})
    return str(path)
