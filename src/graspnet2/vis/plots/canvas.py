"""A figure on matplotlib's Agg canvas, and writing it as a PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from graspnet2.atomic import OutputWriteError, atomic_open


def new_figure(**kwargs: Any) -> Any:
    """A ``matplotlib.figure.Figure(**kwargs)`` attached to an Agg canvas (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Any, path: str | Path) -> Path:
    """Write ``fig`` to ``path`` (its folder created; the format from the suffix), atomically:
    a full disk leaves no cut image behind.

    Raises:
        OutputWriteError: the file cannot be written (the path and the OS's reason).
    """
    path = Path(path)
    try:
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, format=path.suffix.lstrip(".") or "png")
    except OSError as exc:
        raise OutputWriteError(f"cannot write the figure {path}: {exc.strerror or exc}") from exc
    return path
