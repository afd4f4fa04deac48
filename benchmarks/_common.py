"""What the figure scripts share: the process's settings before JAX starts, and the end
of a log-scale plot."""

from __future__ import annotations

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def prepare() -> None:
    """One BLAS and one XLA thread (see ehdjax._commands.environment), float64,
    matplotlib's file backend, and this checkout's ehdjax first on sys.path."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    sys.path.insert(0, ROOT)


def save_log_plot(fig, ax, path, *, dpi: int, legend_size: int) -> None:
    """Log y axis, grid, legend, tight layout; written to ``path`` and closed."""
    import matplotlib.pyplot as plt

    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
