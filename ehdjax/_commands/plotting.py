"""Figures for the commands' plots, drawn without pyplot."""

from __future__ import annotations


def figure(width: float, height: float, columns: int | None = None):
    """A matplotlib Figure without pyplot (no GUI backend, no global figure registry):
    cheaper to import and draw; ``savefig`` renders PNGs through Agg. With ``columns``,
    also that many axes side by side with fixed margins (no ``tight_layout``, cheaper to
    draw): ``(fig, [ax, ...])``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    if columns is None:
        return fig
    fig.subplots_adjust(left=0.1 / columns ** 0.5, right=0.97, bottom=0.13, top=0.9,
                        wspace=0.35)
    return fig, [fig.add_subplot(1, columns, k + 1) for k in range(columns)]
