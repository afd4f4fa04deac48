"""What the figure scripts share: the process's settings before JAX starts, the timing
scripts' options, the tolerance labels of an error-against-time plot, and the end of a
log-scale plot."""

from __future__ import annotations

import argparse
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


def timing_parser(doc: str, *, quick_help: str, repeats_help: str) -> argparse.ArgumentParser:
    """A parser of the timing scripts' options: ``--quick``, ``--repeats`` (None: the
    script's default) and ``--out`` (default ``benchmarks/results``); ``doc``'s first
    paragraph describes the script."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help=quick_help)
    ap.add_argument("--repeats", type=int, default=None, help=repeats_help)
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "results"),
                    help="output folder")
    return ap


def annotate_tolerances(ax, rows, xs, ys, *, fontsize: int) -> None:
    """Each point ``(xs[i], ys[i])`` labelled with ``rows[i]["rtol"]``, up and right of it."""
    for r, xi, yi in zip(rows, xs, ys):
        ax.annotate(f"{r['rtol']:.0e}", (xi, yi), fontsize=fontsize, xytext=(3, 3),
                    textcoords="offset points")


def save_log_plot(fig, ax, path, *, dpi: int, legend_size: int) -> None:
    """Log y axis, grid, legend, tight layout; written to ``path`` and closed."""
    import matplotlib.pyplot as plt

    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
