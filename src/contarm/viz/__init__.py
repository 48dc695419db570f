"""Pictures of plans: static figures, animations (matplotlib) and an interactive viewer (plotly); imported lazily."""

from ._plot import animate_result, plot_gains, plot_result

__all__ = ["animate_result", "plot_gains", "plot_result", "write_html"]


def write_html(result, scenario, path, frames: int = 80):
    """Write the self-contained interactive viewer (see :mod:`._html`)."""
    from ._html import write_html as _w

    return _w(result, scenario, path, frames)
