"""``fit-map``: E (and eta_s) of every curve of an AFM force map.

    fit-map EXPERIMENT.toml --out DIR [--workers N | --scheduler ADDRESS]

The experiment's one ``[[run]]`` names the map (``afm = "map.jpk-force-map"``, a
``.jpk-qi-data``, an ``.h5`` of several curves, or a folder of curve files); every curve
is fitted as ``fit-modulus`` fits one, several at a time in one compiled program, on
local processes (default: one per core) or a Dask cluster. Writes DIR/map.csv (a row per
curve, ``valid`` and ``reason`` for each), DIR/map.json, heat maps of E and eta_s and a
histogram (``--no-plots`` skips them). Finished curves go to DIR/curves.jsonl as they
come: a map stopped (Ctrl-C, a kill, a lost node) continues where it stopped when the
same command is run again. Exit codes: 0 every curve finished (some may be invalid, as
map.csv says); 2 bad input; 130 interrupted (rerun to continue).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ehdjax.internal import UsageError, add_output_arguments

from .cli import add_fit_options, fit_settings, whole_count


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fit-map", description=__doc__.split("\n")[0])
    p.add_argument("experiment", type=Path, help="experiment TOML file naming the map")
    add_output_arguments(p, plots="write no PNG plots")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=whole_count, default=None,
                        help="local worker processes (default: one per core; 1: this "
                             "process)")
    engine.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="fit on the Dask cluster at ADDRESS (e.g. tcp://host:8786; "
                             "needs the 'cluster' extra)")
    p.add_argument("--curves", type=_indices, default=None, metavar="LIST",
                   help="fit only these curves, e.g. 0-15,40 (indices in the file; the "
                        "rest can follow later into the same --out)")
    p.add_argument("--viscosity-bound", action="store_true",
                   help="give each elastic curve eta_s's 95 %% upper bound (profile "
                        "likelihood; a fifth more time per curve)")
    p.add_argument("--width", type=whole_count, default=None,
                   help="curves fitted together in one program call (default 8)")
    add_fit_options(p)
    return p


def _indices(text: str) -> list:
    out = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                a, b = part.split("-", 1)
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected indices like 0-15,40, got {text!r}"
                                         ) from None
    if not out or min(out) < 0:
        raise argparse.ArgumentTypeError(f"expected indices >= 0, got {text!r}")
    return out


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ehdjax import configure_for_cli

    configure_for_cli("fit-map")
    from ehdjax.internal import exit_code

    return exit_code("fit-map", args.out, lambda: _run(args))


def _run(args) -> int:
    from ehdjax.internal import ExperimentError, cache_dir, progress

    from ._maps.fit_map import DEFAULT_WIDTH, MapError, fit_map

    import dataclasses

    settings = dataclasses.replace(fit_settings(args), viscosity_bound=args.viscosity_bound)
    if args.force and args.out.exists():
        _clear(args.out)
    try:
        result = fit_map(args.experiment, args.out, settings, workers=args.workers,
                         scheduler=args.scheduler, width=args.width or DEFAULT_WIDTH,
                         cache=cache_dir(), progress=lambda text: progress(args, text),
                         plots=not args.no_plots, curves=args.curves)
    except (ExperimentError, MapError) as err:
        raise UsageError(str(err)) from None
    except KeyboardInterrupt:
        print(f"fit-map: interrupted; the finished curves are kept in "
              f"{args.out}/curves.jsonl: run the same command again to continue",
              file=sys.stderr)
        return 130
    info = result.info
    print(f"{info['finished']} curves, {info['valid']} valid, {result.fitted} fitted now in "
          f"{result.wall_time_s:.0f} s: {args.out}/map.csv")
    return 0


def _clear(out: Path) -> None:
    """--force: remove an earlier map fit from ``out`` (only a map's own files)."""
    if not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    if not (out / "map.json").is_file() and any(out.iterdir()):
        raise UsageError(f"{out} holds files that are not a map fit's; --force replaces only "
                         "a map fit: choose another --out")
    for name in ("curves.jsonl", "map.json", "map.csv", "map_E.png", "map_eta_s.png",
                 "histogram_E.png"):
        (out / name).unlink(missing_ok=True)


if __name__ == "__main__":
    sys.exit(main())
