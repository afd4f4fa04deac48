"""``fit-modulus``: the film's Young's modulus (and viscosity) from measured gap profiles.

    fit-modulus EXPERIMENT.toml --out DIR      # or: fit-modulus --example --out DIR

Writes DIR/fit.json, DIR/report.md and PNG plots; progress on stderr (``--quiet``
silences it). Exit codes: 0 fitted, 1 did not converge (results written and marked),
2 bad input (nothing written).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# Light imports only (argparse helpers); the solver loads after parsing.
from ehdjax.cli import UsageError, check_output_files, positive_number

OUTPUT_FILES = ("fit.json", "report.md", "profiles.png", "central_gap.png",
                "residuals.png", "loss.png")


def _count(text: str) -> int:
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
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing result")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--elastic", action="store_true",
                   help="elastic film: no solid viscosity (Kelvin-Voigt by default)")
    p.add_argument("--fix-young-modulus", action="store_true",
                   help="hold E at --young-modulus-start-Pa")
    p.add_argument("--fix-solid-viscosity", action="store_true",
                   help="hold eta_s at --solid-viscosity-start-Pa-s")
    p.add_argument("--fit-initial-gap", choices=("auto", "yes", "no"), default="auto",
                   help="fit each run's h00 (auto: where the file does not give it)")
    p.add_argument("--young-modulus-start-Pa", type=positive_number, default=None)
    p.add_argument("--solid-viscosity-start-Pa-s", type=positive_number, default=None)
    p.add_argument("--noise-nm", type=positive_number, default=None,
                   help="known measurement noise (default: estimated from residuals)")
    p.add_argument("--grid-n", type=_count, default=121, help="radial nodes (default 121)")
    p.add_argument("--max-iterations", type=_count, default=30)
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ehdjax._config import configure_for_cli

    configure_for_cli()
    try:
        return _run(args)
    except UsageError as err:
        print(f"fit-modulus: error: {err}", file=sys.stderr)
        return 2


def _settings(args):
    from ._fit import FitSettings

    if args.elastic and (args.fix_solid_viscosity or args.solid_viscosity_start_Pa_s):
        raise UsageError("--elastic has no solid viscosity to fix or start")
    if args.fix_young_modulus and args.young_modulus_start_Pa is None:
        raise UsageError("--fix-young-modulus needs --young-modulus-start-Pa")
    if args.fix_solid_viscosity and args.solid_viscosity_start_Pa_s is None:
        raise UsageError("--fix-solid-viscosity needs --solid-viscosity-start-Pa-s")
    if args.grid_n < 21:
        raise UsageError(f"--grid-n must be at least 21, got {args.grid_n}")
    gap = {"auto": None, "yes": True, "no": False}[args.fit_initial_gap]
    return FitSettings(
        fit_young_modulus=not args.fix_young_modulus,
        fit_solid_viscosity=not (args.elastic or args.fix_solid_viscosity),
        fit_initial_gap=gap,
        young_modulus_start=args.young_modulus_start_Pa,
        solid_viscosity_start=None if args.elastic else args.solid_viscosity_start_Pa_s,
        noise_nm=args.noise_nm,
        grid_n=args.grid_n,
        max_iterations=args.max_iterations,
    )


def _run(args) -> int:
    from ehdjax._experiment import ExperimentError, load_experiment

    from . import EXAMPLE

    if args.example == (args.experiment is not None):
        raise UsageError("give an EXPERIMENT.toml or --example (one of them)")
    path = EXAMPLE if args.example else args.experiment
    settings = _settings(args)
    out = args.out
    check_output_files(out, OUTPUT_FILES, args.force)
    try:
        experiment = load_experiment(path)
    except ExperimentError as err:
        raise UsageError(str(err)) from None
    if not any(run.t_s.size for run in experiment.runs):
        raise UsageError(f"{path}: no run has a profiles file to fit")

    from ._fit import fit, predict

    say = (lambda text: None) if args.quiet else (
        lambda text: print(text, file=sys.stderr, flush=True))
    say(f"fitting {path} ({sum(r.t_s.size for r in experiment.runs)} points, "
        f"{len(experiment.runs)} runs)")
    result = fit(experiment, settings, progress=say)
    out.mkdir(parents=True, exist_ok=True)
    payload = _payload(result, path)
    _write_text(out / "fit.json", json.dumps(payload, indent=2) + "\n")
    predictions = predict(experiment, result.young_modulus_Pa, result.solid_viscosity_Pa_s,
                          result.initial_gap_nm, settings.grid_n)
    from ._report import write_plots, write_report

    write_plots(out, experiment, result, predictions)
    _write_text(out / "report.md", write_report(experiment, result, payload))
    print(_summary(result))
    if not result.converged:
        print(f"fit-modulus: did not converge: {result.reason}", file=sys.stderr)
        return 1
    return 0


def _payload(result, path) -> dict:
    d = {
        "experiment": str(path),
        "E_Pa": result.young_modulus_Pa,
        "E_Pa_stderr": result.young_modulus_stderr_Pa,
        "eta_s_Pa_s": result.solid_viscosity_Pa_s,
        "eta_s_Pa_s_stderr": result.solid_viscosity_stderr_Pa_s,
        "h00_nm": result.initial_gap_nm,
        "h00_nm_stderr": result.initial_gap_stderr_nm,
        "parameters": result.parameter_names,
        "correlation": result.correlation,
        "chi2_per_dof": result.chi2_per_dof,
        "noise_nm": result.noise_nm,
        "n_points": result.n_points,
        "n_parameters": result.n_parameters,
        "identifiability": result.identifiability,
        "iterations": result.iterations,
        "converged": result.converged,
        "stop_reason": result.reason,
        "loss_history_nm2": result.loss_history,
        "wall_time_s": result.wall_time_s,
        "timing_s": result.timing_s,
        "settings": result.settings,
    }
    # JSON has no NaN: a correlation that could not be formed is written as null.
    return json.loads(json.dumps(d, default=float).replace("NaN", "null"))


def _summary(result) -> str:
    lines = [f"E     = {result.young_modulus_Pa:.6g} +- {result.young_modulus_stderr_Pa:.2g} Pa"]
    if result.solid_viscosity_Pa_s is not None:
        lines.append(f"eta_s = {result.solid_viscosity_Pa_s:.6g} +- "
                     f"{result.solid_viscosity_stderr_Pa_s:.2g} Pa s")
    for name, info in result.identifiability.items():
        if not info["identifiable"]:
            bound = info.get("lower_bound_95") or info.get("upper_bound_95")
            kind = "lower" if "lower_bound_95" in info else "upper"
            lines.append(f"  {name} is NOT identifiable from these data: 95 % {kind} bound "
                         f"{bound:.3g} ({info['note']})")
    for name, h in result.initial_gap_nm.items():
        lines.append(f"h00[{name}] = {h:.2f} +- {result.initial_gap_stderr_nm[name]:.2g} nm")
    lines.append(f"noise {result.noise_nm:.3g} nm, chi2/dof {result.chi2_per_dof:.3g}, "
                 f"{result.iterations} iterations, {result.wall_time_s:.1f} s, "
                 f"{'converged' if result.converged else 'NOT converged'}")
    return "\n".join(lines)


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_text(text)
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
