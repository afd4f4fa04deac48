"""``fit-modulus``: the film's Young's modulus (and viscosity) from measured gap profiles.

    fit-modulus EXPERIMENT.toml --out DIR      # or: fit-modulus --example --out DIR

Fits the elastic film, then the Kelvin-Voigt film, and reports the model the data support
(``--elastic`` / ``--kelvin-voigt`` force one), with error bars whose numerical part has
been checked. Writes DIR/fit.json, DIR/report.md and PNG plots (``--no-plots`` skips
them), all at once: DIR appears complete or not at all. Progress on stderr (``--quiet``
silences it), the result summary on stdout. Exit codes: 0 fitted; 1 not a result (did not
converge, or the residuals are far above the noise; results written and marked); 2 bad
input (nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# Light imports only (argparse helpers); the solver loads after parsing.
from ehdjax.internal import UsageError, add_output_arguments, positive_number


def whole_count(text: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fit-modulus", description=__doc__.split("\n")[0])
    p.add_argument("experiment", nargs="?", type=Path, help="experiment TOML file")
    p.add_argument("--example", action="store_true", help="fit the bundled synthetic example")
    add_output_arguments(p, plots="write no PNG plots")
    add_fit_options(p)
    return p


def add_fit_options(p: argparse.ArgumentParser) -> None:
    """The options that choose what a fit does (``fit_settings`` reads them): fit-modulus's
    and fit-map's."""
    model = p.add_mutually_exclusive_group()
    model.add_argument("--elastic", action="store_true",
                       help="force the elastic film (default: chosen from the data)")
    model.add_argument("--kelvin-voigt", action="store_true",
                       help="force the Kelvin-Voigt film (default: chosen from the data)")
    p.add_argument("--fix-young-modulus", action="store_true",
                   help="hold E at --young-modulus-start-Pa")
    p.add_argument("--fix-solid-viscosity", action="store_true",
                   help="hold eta_s at --solid-viscosity-start-Pa-s (Kelvin-Voigt)")
    p.add_argument("--fit-initial-gap", choices=("auto", "yes", "no"), default="auto",
                   help="fit each run's h00 (auto: where the file does not give it)")
    p.add_argument("--young-modulus-start-Pa", type=positive_number, default=None)
    p.add_argument("--solid-viscosity-start-Pa-s", type=positive_number, default=None)
    p.add_argument("--noise-nm", type=positive_number, default=None,
                   help="known noise of the profiles (default: estimated from residuals)")
    p.add_argument("--force-noise-N", type=positive_number, default=None,
                   help="known noise of the force curves, N (default: estimated without "
                        "the model, to weigh force against profiles)")
    p.add_argument("--response-noise-N-per-m", type=positive_number, default=None,
                   help="known noise of measured G' and G'', N/m (default: estimated "
                        "without the model)")
    p.add_argument("--grid-n", type=whole_count, default=None,
                   help="radial nodes of the first grid (default 81); the numerical check "
                        "refines it when needed")
    p.add_argument("--max-grid-n", type=whole_count, default=None,
                   help="finest grid the numerical check may use (default 1000)")
    p.add_argument("--no-numerical-check", action="store_true",
                   help="skip the discretisation check and correction (error bars then "
                        "leave out the numerical error)")
    p.add_argument("--max-iterations", type=whole_count, default=60,
                   help="iterations of each fit before it stops, not converged (default "
                        "60: a Kelvin-Voigt fit of an approach-only AFM curve took 45)")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ehdjax import configure_for_cli

    configure_for_cli("fit-modulus")
    from ehdjax.internal import exit_code

    return exit_code("fit-modulus", args.out, lambda: _run(args))


def fit_settings(args):
    """The ``FitSettings`` that parsed fit options (``add_fit_options``) ask for."""
    from ._procedure.settings import FitSettings

    if args.elastic and (args.fix_solid_viscosity or args.solid_viscosity_start_Pa_s):
        raise UsageError("--elastic has no solid viscosity to fix or start")
    if args.fix_young_modulus and args.young_modulus_start_Pa is None:
        raise UsageError("--fix-young-modulus needs --young-modulus-start-Pa")
    if args.fix_solid_viscosity and args.solid_viscosity_start_Pa_s is None:
        raise UsageError("--fix-solid-viscosity needs --solid-viscosity-start-Pa-s")
    if args.grid_n is not None and args.grid_n < 21:
        raise UsageError(f"--grid-n must be at least 21, got {args.grid_n}")
    gap = {"auto": None, "yes": True, "no": False}[args.fit_initial_gap]
    model = "elastic" if args.elastic else "kelvin-voigt" if args.kelvin_voigt else "auto"
    extra = {}
    if args.grid_n is not None:
        extra["grid_n"] = args.grid_n
    if args.max_grid_n is not None:
        extra["max_grid_n"] = args.max_grid_n
    fixed_eta = args.solid_viscosity_start_Pa_s if args.fix_solid_viscosity else None
    return FitSettings(
        model=model,
        fit_young_modulus=not args.fix_young_modulus,
        solid_viscosity_fixed=fixed_eta,
        fit_initial_gap=gap,
        young_modulus_start=args.young_modulus_start_Pa,
        solid_viscosity_start=None if fixed_eta is not None else args.solid_viscosity_start_Pa_s,
        noise_nm=args.noise_nm,
        force_noise_N=args.force_noise_N,
        response_noise_N_per_m=args.response_noise_N_per_m,
        numerical_check=not args.no_numerical_check,
        max_iterations=args.max_iterations,
        **extra,
    )


def _run(args) -> int:
    from ehdjax.internal import ExperimentError, load_experiment
    from ehdjax.internal import OutputExistsError, atomic_output, check_output_folder

    from . import EXAMPLE

    if args.example == (args.experiment is not None):
        raise UsageError("give an EXPERIMENT.toml or --example (one of them)")
    path = EXAMPLE if args.example else args.experiment
    settings = fit_settings(args)
    try:
        check_output_folder(args.out, args.force)
        experiment = load_experiment(path)
    except (ExperimentError, OutputExistsError) as err:
        raise UsageError(str(err)) from None
    for run in experiment.runs:
        if not (run.has_data or run.has_response):
            raise UsageError(f"{path}: [[run]] #{run.index}: has neither profiles nor force "
                             "to fit (give profiles = \"...csv\" or force = \"...csv\", "
                             "or remove the run)")

    from ._procedure.fit import fit
    from ._procedure.force_cuts import fitted_experiment

    from ehdjax.internal import progress

    def say(text: str) -> None:  # also where a swallowed Ctrl-C is raised again
        progress(args, text)
    counts = [f"{sum(r.t_s.size for r in experiment.runs)} profile points"]
    if any(r.has_force for r in experiment.runs):
        counts.append(f"{sum(r.force_N.size for r in experiment.runs)} force points")
    if any(r.has_response for r in experiment.runs):
        counts.append(f"{sum(r.response_G.size for r in experiment.runs)} G* points")
    say(f"fitting {path} ({', '.join(counts)}, {len(experiment.runs)} runs)")
    from ehdjax.internal import cache_dir

    if not args.no_plots:
        import threading

        from ._output.plots import preload_plotting

        threading.Thread(target=preload_plotting, daemon=True).start()
    try:
        result = fit(experiment, settings, progress=say, cache=cache_dir(),
                     keep_prediction=not args.no_plots)
    except ExperimentError as err:
        raise UsageError(str(err)) from None
    except RuntimeError as err:  # the model cannot simulate these runs: no result
        print(f"fit-modulus: error: {err}", file=sys.stderr)
        return 1
    from ._output.record import fit_record

    record = fit_record(result, path)
    try:
        with atomic_output(args.out, args.force) as tmp:
            (tmp / "fit.json").write_text(json.dumps(record, indent=2, allow_nan=False) + "\n")
            from ._output.plots import write_plots
            from ._output.report import write_report

            (tmp / "report.md").write_text(write_report(result, record, plots=not args.no_plots))
            if not args.no_plots:
                write_plots(tmp, fitted_experiment(experiment, result), result,
                            result.prediction)
    except OutputExistsError as err:  # the folder appeared while the fit ran
        raise UsageError(str(err)) from None
    from ._output.report import summary

    print(summary(result))
    for text in result.warnings:
        print(f"fit-modulus: warning: {text}", file=sys.stderr)
    if not result.converged:
        print(f"fit-modulus: did not converge: {result.reason}", file=sys.stderr)
    return 0 if result.valid else 1


if __name__ == "__main__":
    sys.exit(main())
