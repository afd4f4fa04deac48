"""``ehdjax response``: the dynamic response G*(omega, D) of an experiment's apparatus.

    ehdjax response EXPERIMENT.toml --young-modulus-Pa E [--solid-viscosity-Pa-s Y] \
        --frequency-Hz 20,200 --gaps-nm 300,1000,3000,10000 --out DIR \
        [--approach-velocity-nm-per-s V] [--grid-n 401] [--no-plots] [--force] [--quiet]

Needs only ``[fluid]``, ``[sphere]`` and ``[film]`` of the experiment (``[spring]`` and
``[[run]]`` may be absent: G* does not depend on the spring). Writes, atomically
(``ehdjax._commands.output``):

- ``DIR/response.csv``: ``f_Hz,D_nm,G_real_N_per_m,G_imag_N_per_m``, one row per
  frequency and gap (frequencies outer, gaps inner, in the order given);
- ``DIR/response.png`` (unless ``--no-plots``): G' and G'' against D on log axes per
  frequency, with the rigid line 6 pi eta R^2 omega / D and D_c = 8 R (eta omega /
  E*)^(2/3), E* = E / (1 - nu^2), marked.

``--approach-velocity-nm-per-s V`` linearises about a slow approach at V through each
gap instead of the state held at rest (``ehdjax.response(..., approach_velocity=V)``;
negative: retraction); the table's columns stay the same, and the plot's title and the
summary name V.

Exit codes: 0 written, 2 bad input (one line on stderr naming the file, key or option
and the value; nothing written).

Wired into ``ehdjax`` by ``ehdjax/cli.py`` (``add_parser(sub)`` in its parser,
``run(args)`` for ``args.command == "response"``); ``main(argv)`` here runs it alone.
"""

from __future__ import annotations

import argparse
from pathlib import Path

CSV_FILE = "response.csv"
PLOT_FILE = "response.png"
CSV_COLUMNS = ("f_Hz", "D_nm", "G_real_N_per_m", "G_imag_N_per_m")


from .args import UsageError as _Usage
from .output import progress as _log

from .args import add_film_arguments, add_output_arguments, positive_list


def _finite_number(text: str) -> float:
    """argparse type: a finite float (any sign), with a one-line message otherwise."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``response`` subcommand to ``subparsers`` (argparse's add_subparsers)."""
    p = subparsers.add_parser(
        "response", help="dynamic response G*(omega, D) of the apparatus held at gaps D")
    p.add_argument("experiment", type=Path, help="experiment TOML file ([fluid], [sphere], "
                   "[film]; [spring] and [[run]] optional)")
    add_film_arguments(p)
    p.add_argument("--frequency-Hz", type=positive_list("frequencies", "Hz", "20,200"), required=True,
                   dest="frequencies", metavar="F1,F2,...")
    p.add_argument("--gaps-nm", type=positive_list("gaps", "nm", "300,1000"), required=True,
                   dest="gaps", metavar="D1,D2,...",
                   help="mean undeformed central gaps in nm")
    p.add_argument("--approach-velocity-nm-per-s", type=_finite_number, default=None,
                   dest="approach_velocity", metavar="V",
                   help="linearise about a slow approach at V nm/s through each gap "
                        "(negative: retraction; default: the state held at rest)")
    p.add_argument("--grid-n", type=int, default=401, help="radial nodes (default 401)")
    add_output_arguments(p, plots="write response.csv only")
    return p


def run(args) -> int:
    """The command; its exit code (0 written)."""
    import time

    import numpy as np

    from .._experiment.load import ExperimentError, load_experiment
    from .output import atomic_output, check_output_folder

    start = time.perf_counter()
    if args.grid_n < 8:
        raise _Usage(f"--grid-n must be at least 8, got {args.grid_n}")
    try:
        experiment = load_experiment(args.experiment, require_runs=False)
    except ExperimentError as err:
        raise _Usage(str(err)) from None
    check_output_folder(args.out, args.force)  # before any work

    from .._numerics.response import default_response_grid, response
    from .._experiment.scenes import contact_for
    from .._physics.checks import SceneError

    try:
        scene = contact_for(experiment, args.E, args.eta_s)
        solid = scene.solid
        grid = default_response_grid(args.grid_n)
    except (SceneError, ValueError) as err:
        raise _Usage(str(err)) from None
    freqs = np.asarray(args.frequencies)
    gaps = np.asarray(args.gaps) * 1e-9
    film = type(solid).__name__ + (f"({type(solid.elastic).__name__})"
                                   if hasattr(solid, "elastic") else "")
    velocity = None if args.approach_velocity is None else args.approach_velocity * 1e-9
    state = ("held at rest" if velocity is None
             else f"approaching at {args.approach_velocity:g} nm/s")
    _log(args, f"response: {len(freqs)} frequencies x {len(gaps)} gaps, film {film}, "
               f"{state}, grid n = {grid.n}")
    try:
        result = response(scene, freqs, gaps, grid=grid, approach_velocity=velocity)
    except SceneError as err:
        raise _Usage(str(err)) from None
    g = np.asarray(result.G)
    if not np.all(np.isfinite(g)):
        if velocity is not None:
            raise _Usage(f"--approach-velocity-nm-per-s {args.approach_velocity:g}: the "
                         "approach's base state did not converge at some gap (too fast "
                         "for a quasi-steady state); lower it")
        raise _Usage("the response is not finite; check the parameters")
    _log(args, f"solved in {time.perf_counter() - start:.2f} s")

    with atomic_output(args.out, args.force) as tmp:
        _write_csv(tmp / CSV_FILE, freqs, gaps, g)
        if not args.no_plots:
            _plot(tmp / PLOT_FILE, experiment, args, result)
    d_c = np.asarray(result.crossover_distance_m)
    for f, dc in zip(freqs, d_c):
        print(f"f = {f:g} Hz: D_c = {dc * 1e9:.4g} nm")
    print(f"wrote {1 if args.no_plots else 2} files to {args.out} ({state}) in "
          f"{time.perf_counter() - start:.1f} s")
    return 0


def _write_csv(path: Path, freqs, gaps, g) -> None:
    lines = [",".join(CSV_COLUMNS)]
    for i, f in enumerate(freqs):
        for j, d in enumerate(gaps):
            lines.append(f"{f:.10g},{d * 1e9:.10g},{g[i, j].real:.10g},{g[i, j].imag:.10g}")
    path.write_text("\n".join(lines) + "\n")


def _plot(path: Path, experiment, args, result) -> None:
    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 5.2))
    ax = fig.subplots()
    gaps_nm = np.asarray(result.gaps_m) * 1e9
    dense = np.geomspace(gaps_nm.min() / 1.5, gaps_nm.max() * 1.5, 100)
    eta, big_r = experiment.viscosity_Pa_s, experiment.radius_m
    for i, f in enumerate(np.asarray(result.frequencies_Hz)):
        color = f"C{i % 10}"
        g = np.asarray(result.G[i])
        ax.plot(gaps_nm, g.real, "o-", color=color, label=f"G' {f:g} Hz")
        ax.plot(gaps_nm, g.imag, "s--", color=color, label=f"G'' {f:g} Hz")
        rigid = 6 * np.pi * eta * big_r**2 * 2 * np.pi * f / (dense * 1e-9)
        ax.plot(dense, rigid, ":", color=color, lw=1)
        d_c = float(result.crossover_distance_m[i]) * 1e9
        if np.isfinite(d_c):
            ax.axvline(d_c, color=color, lw=0.8, alpha=0.6)
            ax.text(d_c, 0.02, f" D_c {f:g} Hz", color=color, fontsize=7, rotation=90,
                    transform=ax.get_xaxis_transform(), va="bottom")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("mean gap D (nm)")
    ax.set_ylabel("G', G'' (N/m)")
    kv = "" if args.eta_s is None else f", eta_s = {args.eta_s:g} Pa s"
    if args.approach_velocity is not None:
        kv += f", approaching at {args.approach_velocity:g} nm/s"
    ax.set_title(f"E = {args.E:g} Pa{kv}; dotted: rigid 6 pi eta R^2 omega / D; "
                 "lines: D_c = 8R(eta omega/E*)^(2/3)", fontsize=8)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.11, top=0.93)
    fig.savefig(path, dpi=110)
