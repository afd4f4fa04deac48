"""Force curves that end in contact: the fit moves each curve's cut to where its fitted
model reaches the gap it is fitted to (``fit_until_gap_nm``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ehdjax.internal import Experiment, cut_force

from .._residuals.batch import fit_grid
from .settings import FitSettings


# The fit moves a force curve's cut to its model's gap at most this often.
_MAX_CUT_PASSES = 3


class _ForceCuts:
    """Force curves fitted until the model's minimum gap falls to a floor
    (``Run.force_until_gap_m``): the samples used move with the fitted parameters, so
    the fit alternates between fitting a fixed set of samples and moving the cut to where
    the fitted model reaches the floor, until the cut stays (within 1 % of the samples,
    or 2) or has moved ``_MAX_CUT_PASSES`` times. The cuts themselves live in the
    experiment's runs; this holds only the count and what the last look found."""

    def __init__(self, experiment: Experiment):
        self.active = any(run.force_until_gap_m is not None for run in experiment.runs)
        self.cuts = 1  # cuts fitted (the first, and each that moved)
        self.fits = 1  # fits run
        self.stopped: dict = {}  # run name -> where the fitted model reaches the gap (s)
        self.warnings: list = []  # of the last look

    def moved(self, experiment: Experiment, found: dict, say) -> dict:
        """``{name: samples}`` of the cuts that move, from the fitted model's
        ``found = {name: (samples, t_stop or None, status)}``; empty when none does or
        the cut has moved ``_MAX_CUT_PASSES`` times already."""
        runs = {run.name: run for run in experiment.runs}
        self.warnings, moves = [], {}
        for name, (n_new, t_stop, status) in found.items():
            run = runs[name]
            gap_nm, n_old = run.force_until_gap_m * 1e9, run.force_t_s.size
            self.stopped[name] = t_stop
            if status not in (0, 1):
                self.warnings.append(
                    f"run {name}: the fitted model could not be solved over the whole force "
                    f"curve to find where its gap reaches {gap_nm:g} nm; the fit keeps its "
                    f"first {n_old} samples")
                continue
            if n_new < 8:
                self.warnings.append(f"run {name}: the fitted model's gap reaches {gap_nm:g} "
                                     f"nm after {n_new} samples; the fit keeps 8")
                n_new = 8
            if abs(n_new - n_old) > max(2, 0.01 * n_old):
                moves[name] = n_new
                say(f"run {name}: the fitted model's gap reaches {gap_nm:g} nm "
                    + (f"at t = {t_stop:.4g} s" if t_stop is not None else "nowhere")
                    + f": the force is fitted over {n_new} of {run.force_all_t_s.size} "
                    f"samples (was {n_old})")
        if moves and self.cuts > _MAX_CUT_PASSES:
            self.warnings.append(
                f"the force curves' cut at the model's gap still moved after "
                f"{_MAX_CUT_PASSES} refits ({', '.join(moves)}): the fit stops there")
            return {}
        self.cuts += bool(moves)
        return moves

    @staticmethod
    def apply(experiment: Experiment, moves: dict, result) -> Experiment:
        """The experiment with the cuts ``moves`` ({name: samples}), each free h00 starting
        at its fitted value."""
        runs = []
        for run in experiment.runs:
            if run.name in moves:
                run = cut_force(run, moves[run.name])
            if not run.initial_gap_given and run.name in result.initial_gap_nm:
                run = dataclasses.replace(run,
                                          initial_gap_m=result.initial_gap_nm[run.name] * 1e-9)
            runs.append(run)
        return dataclasses.replace(experiment, runs=tuple(runs))

    @staticmethod
    def restart(settings: FitSettings, result) -> FitSettings:
        """The next pass starts at this one's modulus (no start scan)."""
        if not settings.fit_young_modulus or not math.isfinite(result.young_modulus_Pa):
            return settings
        return dataclasses.replace(settings, young_modulus_start=result.young_modulus_Pa)

    def report(self, experiment: Experiment) -> dict:
        """Per run: the gap, the samples fitted of those given, their last time and force."""
        out = {}
        for run in experiment.runs:
            if run.force_until_gap_m is None:
                continue
            n = run.force_t_s.size
            out[run.name] = {
                "until_gap_nm": run.force_until_gap_m * 1e9,
                "samples": int(n), "of": int(run.force_all_t_s.size),
                "t_last_s": float(run.force_t_s[-1]) if n else None,
                "force_last_N": float(run.force_N[-1]) if n else None,
                "model_reaches_gap_at_s": self.stopped.get(run.name),
                "cuts": self.cuts, "fits": self.fits,
            }
        return out


def _model_cuts(experiment: Experiment, result, cache) -> dict:
    """For each run with ``force_until_gap_m``: (the candidate samples before the fitted
    model's minimum gap falls to that gap, the time it does (s) or None, the solver's
    status), solved on the fit's final grid over all of the run's candidate samples."""
    from ehdjax import SolverOptions
    from ehdjax.internal import film_spec, run_row, simulate_runs

    timed = [run for run in experiment.runs if not run.has_response]
    eta = result.solid_viscosity_Pa_s if result.model == "kelvin-voigt" else None
    film = film_spec(experiment, eta)
    grid = fit_grid(experiment, timed, result.grid_n)
    out = {}
    for gap in sorted({run.force_until_gap_m for run in timed
                       if run.force_until_gap_m is not None}):
        runs = [run for run in timed if run.force_until_gap_m == gap]
        rows = [run_row(experiment, run, result.young_modulus_Pa, eta,
                        result.initial_gap_nm.get(run.name, run.initial_gap_m * 1e9) * 1e-9)
                for run in runs]
        times = [np.maximum(run.force_all_t_s, 0.0) for run in runs]
        sols = simulate_runs(film, rows, times, grid, options=SolverOptions(min_gap_m=gap),
                             cache=cache)
        for run, t, sol in zip(runs, times, sols):
            status = int(sol.status)
            if status == 1:
                t_stop = float(sol.t_final)
                out[run.name] = (int(np.searchsorted(t, t_stop, side="right")), t_stop, 1)
            else:
                out[run.name] = (int(t.size), None, status)
    return out


def fitted_experiment(experiment: Experiment, result) -> Experiment:
    """``experiment`` with each force curve cut as the fit last used it
    (``FitResult.force_cuts``): what the fitted model is to be compared with."""
    cuts = result.force_cuts
    return dataclasses.replace(experiment, runs=tuple(
        cut_force(run, cuts[run.name]["samples"]) if run.name in cuts else run
        for run in experiment.runs))
