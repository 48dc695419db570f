"""Pictures of plans: static figures and animations (matplotlib, imported lazily)."""

from ._plot import animate_result, plot_result

__all__ = ["animate_result", "plot_result"]
