"""Where an experiment is solved and compared: its grid and each run's save times and
points, the same for the commands and the fit. numpy only, so that a command that finds
its compiled program on disk never imports the solver (JAX's model classes, equinox,
diffrax). The grid's covering rule is ``ehdjax._physics.grid.covering_grid``, which the
sweeps share.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._physics.grid import RadialGrid, covering_grid
from .load import Experiment, Run

# Runs without profiles are saved at this many times and radii.
DEFAULT_SAVE_COUNT = 121
DEFAULT_RADII = 101


@dataclasses.dataclass(frozen=True)
class RunSampling:
    """Where a run is compared with the model.

    ``times`` (T,) distinct save times in s; ``time_index`` (P,) and ``r_m`` (P,) give
    each profile point; ``h_m`` (P,) the measured gaps in m (empty for a run without
    profiles); ``force_index`` (Q,) the save time of each measured force (empty for a
    run without a force curve).
    """

    times: np.ndarray
    time_index: np.ndarray
    r_m: np.ndarray
    h_m: np.ndarray
    force_index: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(0, dtype=np.int64))


def run_sampling(run: Run, length_scale: float) -> RunSampling:
    """Measured points of a run (profiles and force, at the union of their times), or
    a default (t, r) grid when it has none.

    ``length_scale`` is sqrt(2 R h00) in m: a run without profiles is saved out to twice
    it, where the deformation lives (a force-only run at its force times too).
    """
    if run.has_data:
        times = np.unique(np.concatenate([run.t_s, run.force_t_s]))
        if run.has_profiles:
            index, r_m = np.searchsorted(times, run.t_s), run.r_m
        else:  # the shape of the deformation, for plots: a few profiles
            picks = np.unique(np.linspace(0, times.size - 1, 6).astype(np.int64))
            radii = np.linspace(0.0, 2.0 * length_scale, DEFAULT_RADII)
            tt, rr = np.meshgrid(picks, radii, indexing="ij")
            index, r_m = tt.ravel(), rr.ravel()
        return RunSampling(times, index.astype(np.int64), r_m, run.h_m,
                           np.searchsorted(times, run.force_t_s).astype(np.int64))
    times = np.linspace(0.0, run.t_end_s, DEFAULT_SAVE_COUNT)
    radii = np.linspace(0.0, 2.0 * length_scale, DEFAULT_RADII)
    tt, rr = np.meshgrid(np.arange(times.size), radii, indexing="ij")
    return RunSampling(times, tt.ravel().astype(np.int64), rr.ravel(), np.zeros(0))


def experiment_grid(experiment: Experiment, runs=None, n: int = 241) -> RadialGrid:
    """Default grid covering every run's measured radii and its dimple.

    Lengths are in units of each run's sqrt(2 R h00); the core (uniform spacing) reaches
    past the largest measured radius and the expected rim ``sqrt(R V t / 2)``; a bonded
    layer's core is refined to cells of at most half its thickness (``layer_grid``).
    """
    if runs is None:  # the time-domain runs (a response run has no drive)
        runs = [run for run in experiment.runs if not run.has_response]
    lengths = [np.sqrt(2.0 * experiment.radius_m * run.initial_gap_m) for run in runs]
    rims = [np.sqrt(experiment.radius_m * run.max_approach_m / 2.0) for run in runs]
    data = [float(np.max(run.r_m)) if run.r_m.size else 0.0 for run in runs]
    return covering_grid(n, lengths, rims, data, experiment.thickness_m)
