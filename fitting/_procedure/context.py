"""One fit's shared state: the experiment's runs, their data, grids and models, and the
fit's timings."""

from __future__ import annotations

import time

import numpy as np

from ehdjax import make_grid
from ehdjax.internal import MODEL_GAP_FLOOR_M, Experiment

from .._residuals.batch import Batch, ResponseSpec, fit_grid, make_batch, response_data
from .._residuals.model import Model, Tolerance
from .._residuals.parameters import Layout, time_scale
from .._statistics import noise
from .._statistics.lack_of_fit import series_of
from .settings import FitSettings


class _Context:
    """What every model fit of one experiment shares: runs, batch, constants, timing."""

    def __init__(self, experiment: Experiment, runs, response_runs, settings: FitSettings,
                 say, cache, lanes=None):
        """``runs``: the time-domain runs (profiles, force); ``response_runs``: G*(f, D);
        ``lanes``: the ``fitting._maps.lanes.Lanes`` this fit is one lane of, or None."""
        self.experiment, self.runs, self.settings, self.say = experiment, runs, settings, say
        self.response_runs = tuple(response_runs)
        self.cache, self.lanes = cache, lanes
        self.data = noise.data_set(runs, settings.noise_nm, settings.force_noise_N,
                                   response_runs, settings.response_noise_N_per_m)
        self.batch: Batch | None = make_batch(
            runs, self.data.weights(), lanes.shapes if lanes is not None else (0, 0, 0, 0)
        ) if runs else None
        self.response = None
        self.n_response = 2 * sum(run.response_G.size for run in response_runs)
        if response_runs:
            self.response = (ResponseSpec.of(experiment, response_runs),
                             response_data(response_runs, self.data.response_weight()))
        # The series the misfit test looks for smooth structure along
        # (``fitting._statistics.lack_of_fit``).
        self.series = series_of(self.batch, self.response)
        head = self.batch.point_mask if self.batch is not None else np.zeros(0)
        self.point_mask = np.concatenate([head, np.ones(self.n_response)])
        self.n_points = int(np.sum(self.point_mask))
        # Baseline coefficients eliminated by projection: parameters all the same.
        self.n_nuisance = self.batch.n_baseline if self.batch is not None else 0
        ref = self.data.reference()
        # No noise is taken as smaller than the forward model's own resolution.
        self.sigma2_floor = (ref.resolution * ref.weight / ref.per_si) ** 2
        self.t_scale = time_scale(runs)
        if response_runs:  # a retardation time is resolved against the highest frequency
            f_max = max(float(np.max(run.response_f_Hz)) for run in response_runs)
            self.t_scale = min(self.t_scale if runs else np.inf, 1.0 / (2 * np.pi * f_max))
        # A force fitted until the model's gap reaches g ends there, so that the fit's
        # steps near the cut do not run into the floor, the floor drops to g / 10.
        cuts = [run.force_until_gap_m for run in runs if run.force_until_gap_m is not None]
        self.min_gap_m = 0.1 * min(cuts) if cuts else MODEL_GAP_FLOOR_M
        self.warnings: list = []  # said once per fit pass, before the statistics' own
        self.timing: dict = {}
        self.models: list[Model] = []
        self._grids: dict = {}

    def grid(self, n: int):
        if n not in self._grids:
            # Without time-domain runs the grid is unused (the response has its own).
            self._grids[n] = (fit_grid(self.experiment, self.runs, n) if self.runs
                              else make_grid(n=n))
        return self._grids[n]

    def response_for(self, n: int):
        """(ResponseSpec on the response grid that goes with n nodes, data), or None."""
        if self.response is None:
            return None
        return self.response[0].for_grid(n), self.response[1]

    def options(self, rtol: float) -> Tolerance:
        return Tolerance(rtol, self.settings.unroll_stages, self.min_gap_m)

    def model(self, layout: Layout, fixed, n: int, rtol: float | None = None,
              grid=None, track: bool = True) -> Model:
        """The model on n nodes (or on ``grid``, whose response goes with n), kept in
        ``models`` for the timing unless ``track`` is False."""
        m = Model(self.experiment, layout, self.batch, fixed,
                  self.grid(n) if grid is None else grid,
                  self.options(self.settings.rtol if rtol is None else rtol), self.cache,
                  self.response_for(n), self.lanes)
        if track:
            self.models.append(m)
        return m

    def timed(self, key: str):
        ctx = self

        class _Timer:
            def __enter__(self):
                self.start = time.perf_counter()

            def __exit__(self, *exc):
                ctx.timing[key] = ctx.timing.get(key, 0.0) + time.perf_counter() - self.start

        return _Timer()
