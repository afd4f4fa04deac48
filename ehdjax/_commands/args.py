"""Command-line argument types and the user-mistake error, shared by every command.

Light on purpose (argparse only): the commands parse their arguments before JAX loads.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path


class UsageError(Exception):
    """A user mistake on the command line: printed as one line, exit code 2."""


def positive_number(text: str) -> float:
    """argparse type: a positive finite float, with a one-line message otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def positive_list(what: str, unit: str, example: str):
    """argparse type for ``50,100,200``: positive, finite, distinct numbers in ``unit``."""

    def parse(text: str) -> list[float]:
        items = [item.strip() for item in text.split(",")]
        if not text.strip() or any(not item for item in items):
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what} in {unit} such as {example}, got {text!r}")
        values = []
        for item in items:
            try:
                value = float(item)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{item!r} is not a number (expected {what} in {unit} such as "
                    f"{example})") from None
            if not (value > 0 and math.isfinite(value)):
                raise argparse.ArgumentTypeError(
                    f"{what} must be positive finite numbers ({unit}), got {item!r}")
            if value in values:
                raise argparse.ArgumentTypeError(f"{item} {unit} is listed twice")
            values.append(value)
        return values

    return parse


def add_film_arguments(parser, young_modulus_default: float | None = None) -> None:
    """``--young-modulus-Pa`` (``E``; required without a default) and
    ``--solid-viscosity-Pa-s`` (``eta_s``; absent: an elastic film)."""
    if young_modulus_default is None:
        parser.add_argument("--young-modulus-Pa", type=positive_number, required=True,
                            dest="E")
    else:
        parser.add_argument("--young-modulus-Pa", type=positive_number, dest="E",
                            default=young_modulus_default,
                            help=f"film Young's modulus (default {young_modulus_default:g})")
    parser.add_argument("--solid-viscosity-Pa-s", type=positive_number, default=None,
                        dest="eta_s", help="Kelvin-Voigt solid viscosity (omit for an elastic "
                                           "film)")


def add_output_arguments(parser, plots: str | None = None) -> None:
    """``--out`` (required), ``--force``, ``--quiet`` and, with ``plots`` (its help),
    ``--no-plots``: what every command that writes a result folder takes."""
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing output folder (only once the new one is "
                             "complete)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    if plots is not None:
        parser.add_argument("--no-plots", action="store_true", dest="no_plots", help=plots)
