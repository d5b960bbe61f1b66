"""Figure helpers for the studies: matplotlib's object API on the Agg canvas, no pyplot state,
no ``show()``; every axis labelled with its unit."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from quadgen.codegen.output_paths import write_atomically
from quadgen.model.extras import require

FORMATS = ("png", "svg", "pdf")  # --format of quadgen simulate
# What each format's writer would stamp into the file (a date, a version): left out, so that the
# same run writes the same bytes.
_NO_STAMPS = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None, "Producer": None}}


@dataclasses.dataclass(frozen=True)
class FigureFolder(os.PathLike):
    """Where a study writes its figures, and in which format (``png``, ``svg`` or ``pdf``); a
    plain path is a PNG folder.  The studies pass it on to :func:`save` as they got it."""

    path: Path
    format: str = "png"

    def __post_init__(self):
        if self.format not in FORMATS:
            raise ValueError(f"figure format {self.format!r}: one of {', '.join(FORMATS)}")

    def __fspath__(self) -> str:
        return str(self.path)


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


def save(fig, folder, name: str) -> str:
    """Write ``folder/name.<format>`` (the folder is created; the format is a
    :class:`FigureFolder`'s, PNG for a plain path); returns the path as a string."""
    fmt = getattr(folder, "format", "png")
    path = Path(folder) / f"{name}.{fmt}"
    write_atomically(path, lambda handle: fig.savefig(handle, format=fmt, dpi=110, metadata=_NO_STAMPS[fmt]))
    return str(path)


# Fields that are the request, not its result (the JSON summary gives them).
_NOT_RESULTS = ("config", "params")


def result_arrays(obj, prefix: str = "") -> dict[str, np.ndarray]:
    """Every numeric array of a study's result, by its dotted path (``runs.0.run.x``), and every
    tuple of names (``state_names``): the dataclass fields, recursively, and the items of lists
    and tuples of them."""
    out: dict[str, np.ndarray] = {}
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "fiub" and obj.size:
            out[prefix] = obj
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            if f.name in _NOT_RESULTS:
                continue
            out.update(result_arrays(getattr(obj, f.name), f"{prefix}.{f.name}" if prefix else f.name))
    elif isinstance(obj, (list, tuple)) and obj and all(isinstance(item, str) for item in obj):
        out[prefix] = np.array(obj)  # names (state_names, input_names): the arrays' columns
    elif isinstance(obj, (list, tuple)):
        for i, item in enumerate(obj):
            if isinstance(item, np.ndarray) or dataclasses.is_dataclass(item):
                out.update(result_arrays(item, f"{prefix}.{i}" if prefix else str(i)))
    return out


def save_arrays(result, folder, name: str) -> str | None:
    """Write every array of ``result`` (:func:`result_arrays`: times, states, inputs, ...) to
    ``folder/name.npz``, each under its dotted path; returns the path, or None where the result
    holds no array."""
    arrays = result_arrays(result)
    if not arrays:
        return None
    path = Path(folder) / f"{name}.npz"
    write_atomically(path, lambda handle: np.savez_compressed(handle, **arrays))
    return str(path)
