"""The ``ehdjax`` command: its argument parser, and each subcommand's module.

    ehdjax simulate EXPERIMENT.toml --young-modulus-Pa 1.08e6 ... --out DIR
    ehdjax sweep EXPERIMENT.toml --velocities-nm-per-s 50,100,200,400 ... --out DIR
    ehdjax response EXPERIMENT.toml --young-modulus-Pa 1.08e6 --frequency-Hz ... --out DIR

Each writes into a temporary folder beside DIR, renamed into place once every file is
written (``output``): an interrupted command leaves the previous DIR or none, never part
of one. An existing non-empty DIR is refused (exit 2) unless ``--force``. Progress goes
to stderr (``--quiet`` silences it), warnings as one line each (``ehdjax: warning:
...``), and stdout carries only the result summary. The subcommands: ``simulate``,
``sweep``, ``response`` (one module each).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from .args import add_film_arguments, add_output_arguments, positive_list
from .args import positive_number as positive_number

_velocity_list = positive_list("velocities", "nm/s", "50,100,200")


def _run_index(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a run number (1, 2, ...), got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"run numbers start at 1, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ehdjax", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run the forward model on an experiment file")
    sim.add_argument("experiment", type=Path, help="experiment TOML file")
    add_film_arguments(sim)
    sim.add_argument("--grid-n", type=int, default=241, help="radial nodes (default 241)")
    add_output_arguments(sim, plots="write the CSV files only (the same files, without the "
                                    "PNGs)")

    swp = sub.add_parser("sweep", help="run one run's apparatus at several velocities")
    swp.add_argument("experiment", type=Path, help="experiment TOML file")
    swp.add_argument("--velocities-nm-per-s", type=_velocity_list, required=True,
                     dest="velocities", metavar="V1,V2,...",
                     help="comma-separated motor velocities in nm/s, e.g. 50,100,200,400")
    add_film_arguments(swp, young_modulus_default=1.08e6)  # the paper's
    swp.add_argument("--run", type=_run_index, default=1, dest="run",
                     help="the run whose initial gap and motor stop are used (default 1)")
    swp.add_argument("--duration-s", type=positive_number, default=None, dest="duration",
                     help="simulated time (default: the run's duration)")
    swp.add_argument("--grid-n", type=int, default=241, help="radial nodes (default 241)")
    swp.add_argument("--save-count", type=int, default=121,
                     help="save times from 0 to the duration (default 121; each is a "
                          "solver step end)")
    swp.add_argument("--mode", choices=("auto", "vmap", "map"), default="auto",
                     help="how the lanes run (default auto: map on CPU, vmap on GPU)")
    add_output_arguments(swp)

    from . import response  # numpy and argparse only

    response.add_parser(sub)
    return parser


def _join_negative_values(argv):
    """``--velocities-nm-per-s -5,10``: argparse reads -5,10 as an option; keep it a value,
    so that the user gets the velocity list's own message."""
    argv = list(sys.argv[1:] if argv is None else argv)
    out, i = [], 0
    while i < len(argv):
        if (argv[i] == "--velocities-nm-per-s" and i + 1 < len(argv)
                and re.match(r"-[0-9.]", argv[i + 1])):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv=None) -> int:
    args = _parser().parse_args(_join_negative_values(argv))
    # Before anything imports JAX or equinox: threads, EQX_ON_ERROR, one-line warnings.
    from .environment import configure_for_cli, use_every_cpu_core

    if args.command == "sweep":
        use_every_cpu_core()  # lanes sharded one core each
    configure_for_cli("ehdjax")
    from . import response, simulate, sweep
    from .output import exit_code

    command = {"simulate": simulate.run, "sweep": sweep.run, "response": response.run}
    return exit_code("ehdjax", args.out, lambda: command[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
