"""Command-line argument types and the user-mistake error, shared by every command.

Light on purpose (argparse only): the commands parse their arguments before JAX loads.
"""

from __future__ import annotations

import argparse
import math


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
