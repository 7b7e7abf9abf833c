"""Figures without pyplot's global state, for every plotting function of :mod:`tuning`.

A plotting function takes an optional ``fig`` (a :class:`matplotlib.figure.Figure` to draw into,
for instance ``plt.figure()`` in a notebook) and an optional ``path``, and returns the figure:

* ``fig=None`` makes a new :class:`~matplotlib.figure.Figure` that pyplot does not know about
  (``plt.get_fignums()`` does not change and no backend is selected: nothing here calls
  ``matplotlib.use``); a given ``fig`` is cleared and drawn into, keeping its size.
* ``path=None`` writes nothing; a path writes the PNG (the CLI gives one).

matplotlib is imported when a figure is drawn, not when a plotting module is imported.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["new_figure", "save_figure"]


def new_figure(fig: Figure | None, figsize: tuple[float, float]) -> Figure:
    """*fig* cleared, or a new pyplot-free figure of *figsize* (width, height) [inch]."""
    if fig is None:
        from matplotlib.figure import Figure

        return Figure(figsize=figsize)
    from matplotlib.figure import Figure

    if not isinstance(fig, Figure):
        raise TypeError(f"fig must be a matplotlib.figure.Figure, got {type(fig).__name__}")
    fig.clear()
    return fig


def save_figure(fig: Figure, path: str | Path | None, *, dpi: int = 90, tight: bool = True) -> Figure:
    """Lay out *fig* (``tight_layout`` unless *tight* is False) and write it to *path* as PNG
    at *dpi* [dots per inch] when a path is given (no timestamp or software tag in the file,
    so equal figures give equal files); returns *fig*."""
    if tight:
        fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=dpi, metadata={"Software": None})
    return fig
