"""The fitted model at every measured run, for plots."""

from __future__ import annotations

from ehdjax.internal import Experiment
from ehdjax.internal import run_sampling as sampling_for

from .._residuals.batch import fit_grid
from .context import _Context
from .result import ModelFit, RunPrediction


def predict(experiment: Experiment, young_modulus: float, solid_viscosity: float | None,
            initial_gaps_nm: dict | None = None, grid_n: int = 81, cache=None):
    """Model solutions of every measured run at the given parameters (for plots).

    All runs in one compiled program (``ehdjax.internal.simulate_runs``; ``cache``, a
    folder, keeps it between processes) on the fit's grid of ``grid_n`` nodes. Returns
    ``{run name: (sampling, Solution (numpy), model gaps (P,) in m)}``.
    """
    from ehdjax.internal import film_spec, run_row, simulate_runs

    runs = [run for run in experiment.runs if run.has_data]
    if not runs:
        return {}
    grid = fit_grid(experiment, runs, grid_n)
    film = film_spec(experiment, solid_viscosity)
    samplings, rows = [], []
    for run in runs:
        gap = run.initial_gap_m if not initial_gaps_nm else initial_gaps_nm[run.name] * 1e-9
        samplings.append(sampling_for(run, 1.0))
        rows.append(run_row(experiment, run, young_modulus, solid_viscosity, gap))
    sols = simulate_runs(film, rows, [s.times for s in samplings], grid, cache=cache)
    return {run.name: (s, sol, sol.gap_at(experiment.radius_m, s.time_index, s.r_m))
            for run, s, sol in zip(runs, samplings, sols)}


def _prediction(ctx: _Context, mf: ModelFit) -> dict:
    """{run name: ``RunPrediction``} of a fit at its optimum, from its model's Jacobian
    program (``Model.fields``: kept from the optimiser's last evaluation there)."""
    from ehdjax.internal import pad_times

    fields = mf.model.fields(mf.minimum.theta)
    n_t = ctx.batch.times.shape[1] if ctx.batch is not None else 0
    out = {}
    for run, f in zip(ctx.runs, fields):
        s = sampling_for(run, 1.0)
        _, keep = pad_times(s.times, n_t)  # as make_batch padded them
        out[run.name] = RunPrediction(s, f.central_gap[keep], f.force[keep], f.valid[keep],
                                      f.gaps[:s.r_m.size])
    return out
