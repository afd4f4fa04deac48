"""Fit the film's E (and Kelvin-Voigt viscosity) to measured gap profiles and force curves,
with error bars that mean what they say.

The sequence (``fit``):
1. **Start.** E from a batched scan of elastic fits, 1 kPa..1 GPa, on a coarse grid.
2. **Elastic fit** of log E and each free run's h00 (bounded Levenberg-Marquardt).
3. **Numerical check** at the optimum: the residuals on grids of 2x and 4x the spacing
   refinement at a tighter tolerance give the discretisation's effect on the residuals
   (Richardson) and, by one Gauss-Newton step, on every parameter. The fit continues
   with that correction (a defect-corrected fit) and reports it as ``numerical_shift``;
   if its estimated error exceeds 0.2 of a standard error, the fit continues on the
   finer grid.
4. **Kelvin-Voigt fit** from the elastic optimum with tau = eta_s/E >= 0 (reachable
   exactly), and when it stays far above the noise, from a few retardation times in one
   batched evaluation.
5. **Model choice**: the likelihood-ratio test of tau > 0 (boundary mixture). The
   headline is the model the data support; for the elastic film eta_s gets a 95 % upper
   bound from the profile likelihood.
6. **Honesty**: the residual rms against the noise estimated without the model
   (``misfit``), convergence, bounds for parameters the data cannot pin.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter
from typing import Callable, NamedTuple

import numpy as np

from ehdjax import require_x64
from ehdjax.internal import MODEL_GAP_FLOOR_M, Experiment, ExperimentError, cut_force
from ehdjax.internal import cancel_pending
from ehdjax import make_grid
from ehdjax.internal import run_sampling as sampling_for

from . import _data
from . import _uncertainty as unc
from ._model import (Batch, Model, ResponseSpec, Tolerance, fit_grid, make_batch,
                     response_data, wider)
from ._optimizer import Minimum, gauss_newton_step, minimise, standard_errors, with_offset
from ._parameters import Layout, bounds, time_scale, trust_radius

# Relative standard error beyond which a parameter is reported as not identifiable.
_IDENTIFIABLE_REL_ERR = 0.5
# p-value below which the data support tau > 0.
_LR_LEVEL = 0.05
MODELS = ("auto", "elastic", "kelvin-voigt")


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """What is free, where to start, how finely to solve, when to stop.

    Attributes:
        model: "auto" (default: elastic, then Kelvin-Voigt, the headline chosen by a
            likelihood-ratio test), "elastic" or "kelvin-voigt" (forced).
        fit_young_modulus: fit E (else hold it at ``young_modulus_start``).
        solid_viscosity_fixed: Pa s; hold eta_s at this value (implies Kelvin-Voigt).
        fit_initial_gap: fit each run's h00 as a nuisance parameter; None (default)
            frees it for the runs whose file does not give ``initial_gap_nm``.
        young_modulus_start: Pa; None scans 1 kPa..1 GPa for the best elastic fit.
        solid_viscosity_start: Pa s; None starts Kelvin-Voigt at the elastic optimum
            (eta_s = 0).
        noise_nm: the profiles' noise if known (sets chi^2 and the error bars);
            None estimates it from the residuals.
        force_noise_N: the force curves' noise if known, N; None estimates it without
            the model (local fits along t) to weigh force against profiles, and the
            residuals set its scale.
        response_noise_N_per_m: the noise of measured G' and G'' if known, N/m; None
            estimates it likewise (local fits along log D).
        grid_n: radial nodes of the first solver grid (the check may refine it).
        numerical_check: estimate the discretisation's effect on the parameters and
            correct for it (True, default).
        numerical_tolerance: the largest estimated numerical error accepted, in
            standard errors; beyond it the fit continues on a finer grid.
        max_grid_n: the finest grid the check may use.
        max_iterations: each fit stops there, marked not converged.
        step_tolerance: converged when the Gauss-Newton step of every parameter is
            below this fraction of its standard error.
        rtol: the solver's tolerance (rtol = atol) in the fit; the check uses 1/100 of it.
        unroll_stages: the solver's ``SolverOptions.unroll_stages`` (False: a fit runs
            few evaluations, so a short compile matters more).
    """

    model: str = "auto"
    fit_young_modulus: bool = True
    solid_viscosity_fixed: float | None = None
    fit_initial_gap: bool | None = None
    young_modulus_start: float | None = None
    solid_viscosity_start: float | None = None
    noise_nm: float | None = None
    force_noise_N: float | None = None
    response_noise_N_per_m: float | None = None
    grid_n: int = 81
    numerical_check: bool = True
    numerical_tolerance: float = 0.2
    max_grid_n: int = 1000
    max_iterations: int = 30
    step_tolerance: float = 0.01
    rtol: float = 1e-6
    unroll_stages: bool = False

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        for name in ("young_modulus_start", "noise_nm", "force_noise_N",
                     "response_noise_N_per_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in ("solid_viscosity_start", "solid_viscosity_fixed"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if self.solid_viscosity_fixed is not None and self.model == "elastic":
            raise ValueError("an elastic film has no solid viscosity to hold fixed")
        if not self.fit_young_modulus and self.young_modulus_start is None:
            raise ValueError("E is held fixed: give its value as young_modulus_start")
        if self.grid_n < 21:
            raise ValueError(f"grid_n must be >= 21, got {self.grid_n}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not self.numerical_tolerance > 0:
            raise ValueError("numerical_tolerance must be positive")


@dataclasses.dataclass
class ModelFit:
    """One model fitted (and checked) on its grid; theta in the fit's own units."""

    name: str  # "elastic" or "kelvin-voigt"
    layout: Layout
    fixed: tuple  # (log E, tau or eta_s) of what is not free
    minimum: Minimum  # after the numerical correction, when there was one
    grid_n: int
    lower: np.ndarray
    upper: np.ndarray
    model: Model  # the residual model on grid_n (for bounds)
    # (correction, its estimated error), nm, (R*P,) each: added to the grid_n residuals.
    correction: tuple | None
    numerical_shift: np.ndarray  # theta units: corrected minus uncorrected optimum
    numerical_error: np.ndarray  # theta units: estimated error of that correction
    numerical_passed: bool | None  # None: not checked
    iterations: int = 0  # over every grid and correction
    # The corrected loss estimated from another model's correction (see _settle_elastic).
    estimated_loss: float | None = None

    @property
    def loss(self) -> float:
        return self.minimum.loss if self.estimated_loss is None else self.estimated_loss


@dataclasses.dataclass
class FitResult:
    """Fitted parameters (SI), their standard errors, and how far to trust them.

    ``valid`` is the one flag to check first: converged and no misfit. ``model`` is the
    headline model; ``fits`` holds both models' chi^2 and parameters; the likelihood
    ratio test says whether tau > 0 is supported.
    """

    model: str
    young_modulus_Pa: float
    young_modulus_stderr_Pa: float
    solid_viscosity_Pa_s: float
    solid_viscosity_stderr_Pa_s: float
    solid_viscosity_upper_95_Pa_s: float | None
    initial_gap_nm: dict
    initial_gap_stderr_nm: dict
    parameter_names: list
    correlation: list
    noise_nm: float | None  # the profiles' (None without profiles): see ``data``
    noise_model_free_nm: float | None
    residual_rms_nm: float | None
    chi2_per_dof: float
    misfit: bool
    fits: dict
    likelihood_ratio: dict
    grid_n: int
    numerical_shift: dict
    numerical_error: dict
    numerical_check_passed: bool | None
    n_points: int
    n_parameters: int
    iterations: int
    converged: bool
    reason: str
    valid: bool
    warnings: list
    identifiability: dict
    loss_history: list
    wall_time_s: float
    timing_s: dict
    settings: dict
    # Per data type ("profiles", "force"): points, the fit's noise, the noise estimated
    # without the model, the residual rms (each in the type's unit: nm, N), misfit.
    data: dict = dataclasses.field(default_factory=dict)
    # Per force curve fitted until the model's gap (``Run.force_until_gap_m``): that gap,
    # the samples fitted of those given, the last one's time and force, where the fitted
    # model reaches the gap, and how many cuts and fits it took (``_ForceCuts.report``).
    force_cuts: dict = dataclasses.field(default_factory=dict)
    # With ``fit(..., keep_prediction=True)``: {run name: ``RunPrediction``}, the model at
    # the headline optimum, for plots (not part of fit.json).
    prediction: dict | None = dataclasses.field(default=None, repr=False, compare=False)


class RunPrediction(NamedTuple):
    """One run's model (for plots), at its sampling's save times (T,) and profile points
    (P,) (``ehdjax.internal.run_sampling``), SI units."""

    sampling: object
    central_gap: np.ndarray  # (T,) m
    force: np.ndarray  # (T,) N
    valid: np.ndarray  # (T,) whether the solve reached that time
    gaps: np.ndarray  # (P,) m, the model gap at each measured profile point


class _Context:
    """What every model fit of one experiment shares: runs, batch, constants, timing."""

    def __init__(self, experiment: Experiment, runs, response_runs, settings: FitSettings,
                 say, cache):
        """``runs``: the time-domain runs (profiles, force); ``response_runs``: G*(f, D)."""
        self.experiment, self.runs, self.settings, self.say = experiment, runs, settings, say
        self.cache = cache
        self.data = _data.data_set(runs, settings.noise_nm, settings.force_noise_N,
                                   response_runs, settings.response_noise_N_per_m)
        self.batch: Batch | None = make_batch(runs, self.data.weights()) if runs else None
        self.response = None
        self.n_response = 2 * sum(run.response_G.size for run in response_runs)
        if response_runs:
            self.response = (ResponseSpec.of(experiment, response_runs),
                             response_data(response_runs, self.data.response_weight()))
        head = self.batch.point_mask if self.batch is not None else np.zeros(0)
        self.point_mask = np.concatenate([head, np.ones(self.n_response)])
        self.n_points = int(np.sum(self.point_mask))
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
                  self.response_for(n))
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


def fit(experiment: Experiment, settings: FitSettings = FitSettings(),
        progress: Callable[[str], None] | None = None, cache=None,
        keep_prediction: bool = False) -> FitResult:
    """Fit the film of ``experiment`` to its measured profiles and force curves (all runs
    jointly, each data type weighed by its own noise: ``fitting._data``).

    ``progress`` receives one line per iteration; ``cache`` is a folder that keeps the
    compiled programs between processes (``ehdjax.internal.cache_dir()``; None: none).
    ``keep_prediction``: keep the headline model at its optimum in ``result.prediction``
    (to plot it), taken from the fit's own last evaluation there: what ``predict`` gives,
    on the fit's grid and at its tolerance, with no program of its own to build.

    Raises ``ExperimentError`` when a run has no data to fit (profiles or force),
    ``RuntimeError`` when the model cannot simulate the runs at any start value.
    """
    require_x64()
    started = time.perf_counter()
    say = progress or (lambda text: None)
    cuts = _ForceCuts(experiment)
    # A force cut's first fit only places the next cut (its numerical correction moves
    # E by a fraction of a standard error, the cut by less than a sample): it skips the
    # numerical check, and a fit with the check always follows.
    unchecked = cuts.active and settings.numerical_check
    try:
        result, timing, experiment = _passes(experiment, settings, say, cache, cuts,
                                             unchecked, keep_prediction)
    finally:
        cancel_pending()
    if cuts.active:
        result.force_cuts = cuts.report(experiment)
        result.warnings.extend(cuts.warnings)
        result.settings = dataclasses.asdict(settings)
    result.wall_time_s = time.perf_counter() - started
    merged, evaluations = timing
    result.timing_s = dict(merged, evaluations=len(evaluations),
                           evaluation_median_s=float(np.median(evaluations)) if evaluations
                           else None)
    return result


def _passes(experiment, settings, say, cache, cuts, unchecked, prediction):
    """The fit passes of ``fit`` (one, or more while force cuts move): (result, timing,
    the experiment as last cut)."""
    result, timing = _fit_pass(
        experiment, dataclasses.replace(settings, numerical_check=False) if unchecked
        else settings, say, cache, prediction)
    while cuts.active and math.isfinite(result.young_modulus_Pa):
        moves = cuts.moved(experiment, _model_cuts(experiment, result, cache), say)
        if not (moves or unchecked):
            break
        experiment = cuts.apply(experiment, moves, result)
        again, more = _fit_pass(experiment, cuts.restart(settings, result), say, cache,
                                prediction)
        timing = [timing[0] + more[0], timing[1] + more[1]]
        result, unchecked = again, False
        cuts.fits += 1
    return result, timing, experiment


def _fit_pass(experiment: Experiment, settings: FitSettings, say, cache,
              prediction: bool = False):
    """One fit of the experiment's data as they are cut: (result, [timing dict,
    evaluation times]). ``prediction``: keep the headline model (``RunPrediction``)."""
    for run in experiment.runs:
        if not (run.has_data or run.has_response):
            raise ExperimentError(
                f"{experiment.path}: [[run]] #{run.index}: has neither profiles nor force "
                "to fit (give profiles = \"...csv\" or force = \"...csv\", or remove the "
                "run)")
    runs = [run for run in experiment.runs if not run.has_response]
    response_runs = [run for run in experiment.runs if run.has_response]
    if not experiment.runs:
        raise ExperimentError(f"{experiment.path}: no run to fit")
    ctx = _Context(experiment, runs, response_runs, settings, say, cache)
    free_gap = settings.fit_initial_gap
    free_runs = tuple(i for i, run in enumerate(runs)
                      if (free_gap if free_gap is not None else not run.initial_gap_given))
    elastic_layout = Layout(settings.fit_young_modulus, False, "fixed_tau", free_runs,
                            len(runs))
    viscous = settings.model != "elastic"
    kv_mode = "fixed_eta" if settings.solid_viscosity_fixed is not None else "free"
    kv_layout = Layout(settings.fit_young_modulus, True, kv_mode, free_runs, len(runs))
    _prepare(ctx, elastic_layout if settings.solid_viscosity_fixed is None else None,
             kv_layout if viscous else None)
    with ctx.timed("start_scan"):
        e_start = settings.young_modulus_start or _scan_young_modulus(ctx)
    fits = {}
    elastic_fixed = (math.log(e_start), 0.0)
    if settings.solid_viscosity_fixed is None:  # a held eta_s has no elastic film to test
        say("elastic film:")
        with ctx.timed("elastic_fit"):
            # With the viscous model to come, the elastic film's numerical check waits
            # until the test between the two needs it (_settle_elastic).
            fits["elastic"] = _fit_checked(ctx, "elastic", elastic_layout, elastic_fixed,
                                           _start_theta(elastic_layout, e_start, None),
                                           check=not viscous)
    if viscous:
        x_fixed = settings.solid_viscosity_fixed if kv_mode == "fixed_eta" else 0.0
        if "elastic" in fits:
            theta0 = _extend_with_tau(fits["elastic"], kv_layout)
            log_e0 = fits["elastic"].fixed[0]
            k = kv_layout.index("tau_s")
            if settings.solid_viscosity_start is not None and k is not None:
                e_el = math.exp(theta0[0]) if kv_layout.fit_e else e_start
                theta0[k] = settings.solid_viscosity_start / e_el
        else:
            theta0, log_e0 = _start_theta(kv_layout, e_start, 0.0), math.log(e_start)
        say("Kelvin-Voigt film:")
        with ctx.timed("kelvin_voigt_fit"):
            fits["kelvin-voigt"] = _fit_viscous(ctx, kv_layout, (log_e0, x_fixed), theta0,
                                                fits.get("elastic"))

    if viscous and "elastic" in fits:
        with ctx.timed("elastic_fit"):
            fits["elastic"] = _settle_elastic(ctx, fits, elastic_layout, elastic_fixed)
    lr = _likelihood_ratio(fits, ctx)
    if settings.model == "auto":
        headline = "kelvin-voigt" if lr.get("viscous_supported") else "elastic"
    else:
        headline = "elastic" if settings.model == "elastic" else "kelvin-voigt"
    if headline not in fits:  # a held eta_s skips the elastic fit
        headline = "kelvin-voigt"
    say(f"model: {headline}" + (f" (likelihood-ratio p = {lr['p_value']:.3g})"
                                 if "p_value" in lr else ""))
    with ctx.timed("bounds"):
        result = _summarise(ctx, fits, headline, lr)
    if prediction:
        result.prediction = _prediction(ctx, fits[headline])
    return result, [Counter(ctx.timing), [t for m in ctx.models for t in m.evaluation_times]]


def _prepare(ctx: _Context, elastic: Layout | None, viscous: Layout | None) -> None:
    """Queue the programs this pass will certainly need, in the order it needs them, to
    be built in the background (``Model.prepare``) while the first ones solve: the
    start scan's, the elastic and Kelvin-Voigt Jacobians on the fit's grid and, with the
    numerical check, the headline (Kelvin-Voigt, else elastic) fit's refined residuals.
    A cold fit builds six programs of 2-5 s each; most of that overlaps with the solves
    and with itself. The
    values are placeholders: programs depend on shapes."""
    n = ctx.settings.grid_n
    if ctx.settings.young_modulus_start is None:
        _scan_model(ctx).prepare("losses", count=_SCAN_LOG_E.size)
    for layout in (elastic, viscous):
        if layout is not None:
            ctx.model(layout, (0.0, 0.0), n, track=False).prepare("jacobian")
    headline = viscous if viscous is not None else elastic
    if headline is not None and ctx.settings.numerical_check:
        for model in _check_models(ctx, headline, (0.0, 0.0), n):
            model.prepare("residuals")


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


def _start_theta(layout: Layout, e_start, tau_start):
    theta = []
    if layout.fit_e:
        theta.append(math.log(e_start))
    if layout.fit_tau:
        theta.append(tau_start or 0.0)
    return np.asarray(theta + [0.0] * len(layout.free_gap_runs), dtype=float)


def _extend_with_tau(elastic: ModelFit, kv_layout: Layout):
    """The elastic optimum as a Kelvin-Voigt start: tau = 0, where both coincide. The
    uncorrected optimum, since the Kelvin-Voigt fit starts on the uncorrected grid."""
    theta = elastic.minimum.theta - elastic.numerical_shift
    if not kv_layout.fit_tau:
        return theta.copy()
    k = kv_layout.index("tau_s")
    return np.concatenate([theta[:k], [0.0], theta[k:]])


def _describe(layout: Layout, fixed, unit: str):
    def describe(theta, loss):
        log_e, tau, _ = layout.unpack(np.asarray(theta), fixed, layout.n_runs)
        text = f"loss {loss:.6g} {unit}^2  E {math.exp(float(log_e)):.6g} Pa"
        if layout.viscoelastic:
            text += f"  tau {float(tau):.4g} s"
        return text

    return describe


def _minimise(ctx: _Context, model: Model, theta, lower, upper, offset=None) -> Minimum:
    s = ctx.settings
    return minimise(model.jacobian, theta, lower, upper,
                    trust_radius(model.layout, ctx.t_scale),
                    dof=ctx.n_points - model.layout.size, step_tolerance=s.step_tolerance,
                    max_iterations=s.max_iterations, say=lambda t: ctx.say("  " + t),
                    describe=_describe(model.layout, model.fixed, ctx.data.unit),
                    offset=offset, noise_nm=ctx.data.given_sigma())


def _fit_checked(ctx: _Context, name: str, layout: Layout, fixed, theta0,
                 correction=None, check: bool = True) -> ModelFit:
    """Fit on the first grid, then check and correct the discretisation; refine the grid
    while the correction's estimated error exceeds the tolerance.

    ``correction`` (nm) is a defect correction known in advance (the elastic film's, for
    a Kelvin-Voigt fit that stays at tau = 0, where both models are the same function);
    ``check=False`` stops after the uncorrected fit.
    """
    s = ctx.settings
    lower, upper = bounds(layout, ctx.runs)
    n = s.grid_n
    theta = np.asarray(theta0, dtype=float)
    iterations = 0
    while True:
        model = ctx.model(layout, fixed, n)
        raw = _minimise(ctx, model, theta, lower, upper)
        iterations += raw.iterations
        if not raw.converged or not s.numerical_check or not check:
            return ModelFit(name, layout, fixed, raw, n, lower, upper, model, None,
                            np.zeros_like(raw.theta), np.zeros_like(raw.theta), None,
                            iterations)
        with ctx.timed("numerical_check"):
            if correction is None or _off_boundary(raw, layout):
                corr, corr_error = _discretisation_correction(ctx, layout, fixed, n, raw)
            else:
                corr, corr_error = correction
            if corr is None:
                ctx.say("  numerical check failed: the refined grid did not solve")
                return ModelFit(name, layout, fixed, raw, n, lower, upper, model, None,
                                np.zeros_like(raw.theta), np.zeros_like(raw.theta), False,
                                iterations)
            start = np.clip(raw.theta + unc.gauss_newton_shift(
                raw.jacobian, raw.residuals, corr, raw.theta, lower, upper), lower, upper)
            if correction is not None and corr is correction[0]:
                ctx.say("  (tau = 0: the elastic film's discretisation correction applies)")
            ctx.say(f"  corrected for the discretisation (grids {n}, {_refined(n)}, "
                    f"{_refined(_refined(n))}):")
            fixed_fit = _minimise(ctx, model, start, lower, upper, offset=corr)
            iterations += fixed_fit.iterations
        error = unc.gauss_newton_shift(fixed_fit.jacobian, fixed_fit.residuals, corr_error,
                                       fixed_fit.theta, lower, upper)
        _, free = gauss_newton_step(fixed_fit.jacobian, fixed_fit.residuals, lower, upper,
                                    fixed_fit.theta)
        # Noise-free (synthetic) data would ask for a numerical error of zero: no noise
        # is taken as smaller than the forward model's own resolution.
        sigma2 = max(_sigma2(ctx, fixed_fit), ctx.sigma2_floor)
        se = standard_errors(fixed_fit.jacobian, sigma2, free)
        passed = bool(np.all(np.abs(error) <= s.numerical_tolerance * se))
        out = ModelFit(name, layout, fixed, fixed_fit, n, lower, upper, model,
                       (corr, corr_error), fixed_fit.theta - raw.theta, error, passed,
                       iterations)
        ratio = np.max(np.abs(error) / np.where(se > 0, se, np.inf))
        finer = _refined(_refined(n))
        if passed or _refined(_refined(finer)) > s.max_grid_n or not fixed_fit.converged:
            ctx.say(f"  numerical error {ratio:.2g} of a standard error "
                    f"({'within' if passed else 'ABOVE'} {s.numerical_tolerance:g})")
            return out
        ctx.say(f"  numerical error {ratio:.2g} of a standard error: continuing on the "
                f"finer grid N = {finer}")
        n, theta, correction = finer, fixed_fit.theta, None
        for model in _check_models(ctx, layout, fixed, n):  # built while the fit runs
            model.prepare("residuals")


# p-value below which the viscous term counts as decisively supported: the elastic film's
# corrected loss is then only estimated (from the Kelvin-Voigt fit's correction), since no
# error in that estimate could change the verdict (statistic above 22 sigma^2).
_DECISIVE_P = 1e-6


def _settle_elastic(ctx: _Context, fits: dict, layout: Layout, fixed) -> ModelFit:
    """The elastic fit, corrected for the discretisation as the model test needs it.

    When the Kelvin-Voigt fit's correction, added to the elastic residuals (one
    Gauss-Newton step), already leaves the viscous term decisively supported, the
    elastic film is not the headline and its own check is skipped (its loss is the
    estimate; its ``numerical_passed`` stays None). Otherwise it is checked and corrected
    like any headline fit.
    """
    el, kv = fits["elastic"], fits["kelvin-voigt"]
    if el.correction is not None or not ctx.settings.numerical_check:
        return el
    if kv.correction is not None and kv.layout.fit_tau:
        m = el.minimum
        shifted = m.residuals + kv.correction[0]
        grad = m.jacobian.T @ shifted
        step = np.linalg.lstsq(m.jacobian.T @ m.jacobian, grad, rcond=None)[0]
        estimate = float(shifted @ shifted - grad @ step)
        _, p = unc.likelihood_ratio(estimate, kv.loss, _sigma2(ctx, kv.minimum))
        if p < _DECISIVE_P:
            ctx.say(f"elastic film: viscous term decisively supported (p = {p:.2g} with the "
                    "Kelvin-Voigt fit's correction): its own numerical check skipped")
            return dataclasses.replace(el, estimated_loss=estimate)
    ctx.say("elastic film: numerical check")
    return _fit_checked(ctx, "elastic", layout, fixed, el.minimum.theta)


def _off_boundary(minimum: Minimum, layout: Layout) -> bool:
    """Whether a Kelvin-Voigt optimum left tau = 0 (else it is the elastic optimum)."""
    k = layout.index("tau_s")
    return k is None or minimum.theta[k] > 0


def _refined(n: int) -> int:
    """The next grid of the numerical check: the spacing halved (the cells doubled).

    Halving, not dividing by sqrt(2): the correction is only as good as the finest grid,
    and on 18,483 points a finest grid of 161 nodes (81 checked on 114 and 161) left an
    estimated error above 0.2 standard errors and sent the fit on to 161 nodes, 1.7x
    slower in all than checking 81 on 161 and 321 (``benchmarks/bench_fit.py``)."""
    return 2 * n - 1


def _discretisation_correction(ctx: _Context, layout, fixed, n, raw: Minimum):
    """Corrections (nm) of the N-grid residuals at the optimum, and their error.

    The spacing: Richardson from two grids with the spacing halved each time
    (``richardson_correction``: N = 81 is checked on 161 and 321 nodes), at the fit's
    tolerance, so the time integration's error cancels between the levels. The ratios
    are those of the grids' uniform core spacings. The domain and the tolerance: the
    residuals on N nodes with r_max doubled (``wider``, the nodes otherwise the same) at
    1/100 of the fit's tolerance. Measured, the domain's effect falls about as 1/r_max,
    so what doubling leaves is taken as large as what it changed; the tolerance's
    (0.0005 nm at rtol 1e-6 on the paper scene) is corrected in full.
    """
    levels = (n, _refined(n), _refined(_refined(n)))
    models = _check_models(ctx, layout, fixed, n)
    for model in models[1:]:  # built while the first one solves
        model.prepare("residuals")
    fine = []
    for model in models:
        ctx.models.append(model)
        loss, res = model.residuals(raw.theta)
        if not math.isfinite(loss):
            return None, None
        fine.append(res)
    spacing = [ctx.grid(k).r_core / ctx.grid(k).n_core for k in levels]
    c_spacing, error = unc.richardson_correction(raw.residuals, fine[0], fine[1],
                                                 spacing[0] / spacing[1],
                                                 spacing[1] / spacing[2])
    c_domain = fine[2] - raw.residuals
    return c_spacing + c_domain, error + c_domain


def _check_models(ctx: _Context, layout: Layout, fixed, n: int) -> list[Model]:
    """The numerical check's models of a fit on n nodes: the spacing halved and halved
    again at the fit's tolerance, and the domain doubled at 1/100 of it."""
    rtol = ctx.settings.rtol
    return [ctx.model(layout, fixed, _refined(n), track=False),
            ctx.model(layout, fixed, _refined(_refined(n)), track=False),
            ctx.model(layout, fixed, n, rtol / 100.0, grid=wider(ctx.grid(n)), track=False)]


def _fit_viscous(ctx: _Context, layout: Layout, fixed, theta0, elastic: ModelFit | None
                 ) -> ModelFit:
    """Kelvin-Voigt from ``theta0``; when the optimum stays far above the noise, from the
    best of a few retardation times (decades around the data's time scale) as well."""
    correction = elastic.correction if elastic is not None else None
    result = _fit_checked(ctx, "kelvin-voigt", layout, fixed, theta0, correction)
    k = layout.index("tau_s")
    if k is None or not _misfit(ctx, result, need_estimate=False):
        return result
    taus = ctx.t_scale * 10.0 ** np.arange(-2.0, 2.5, 1.0)
    # The current optimum goes in the same batch: losses of one kind (uncorrected) compare.
    candidates = np.repeat(result.minimum.theta[None, :], taus.size + 1, axis=0)
    candidates[:-1, k] = taus
    with ctx.timed("tau_scan"):
        losses = result.model.losses(candidates)
    best = int(np.argmin(np.where(np.isfinite(losses), losses, np.inf)))
    ctx.say(f"  residuals above the noise: retardation times "
            f"{', '.join(f'{t:.3g}' for t in taus)} s give losses "
            f"{', '.join(f'{x:.4g}' for x in losses[:-1])} (optimum {losses[-1]:.4g}) "
            f"{ctx.data.unit}^2")
    if best == taus.size:
        return result
    ctx.say(f"  restarting from tau = {taus[best]:.3g} s")
    again = _fit_checked(ctx, "kelvin-voigt", layout, fixed, candidates[best])
    return again if again.loss < result.loss else result


def _sigma2(ctx: _Context, mf_min: Minimum) -> float:
    """The reference type's noise^2 in residual units: given, or from the residuals."""
    given = ctx.data.given_sigma()
    if given is not None:
        return given**2
    return mf_min.loss / max(1, ctx.n_points - mf_min.theta.size)


def _rms(ctx: _Context, mf: ModelFit) -> float:
    """Residual rms over every point, in residual units (nm for profiles)."""
    return math.sqrt(mf.loss / ctx.n_points)


def _misfit(ctx: _Context, mf: ModelFit, need_estimate=True) -> bool:
    """Residuals of some data type far above its noise estimated without the model
    (``_data.misfit``); without any such estimate, ``not need_estimate``."""
    if all(t.noise_model_free is None for t in ctx.data.types):
        return not need_estimate
    summary = _data.summaries(ctx.data, mf.minimum.residuals, ctx.batch, ctx.n_response,
                              1.0)
    return any(entry["misfit"] for entry in summary.values())


def _likelihood_ratio(fits: dict, ctx: _Context) -> dict:
    if "elastic" not in fits or "kelvin-voigt" not in fits:
        return {}
    el, kv = fits["elastic"], fits["kelvin-voigt"]
    if not kv.layout.fit_tau:
        return {}
    sigma2 = _sigma2(ctx, kv.minimum)
    stat, p = unc.likelihood_ratio(el.loss, kv.loss, sigma2)
    return {"statistic": stat, "p_value": p, "level": _LR_LEVEL,
            "viscous_supported": bool(p < _LR_LEVEL),
            "null_distribution": "0.5 chi2_0 + 0.5 chi2_1 (tau = 0 on the boundary)"}


# --------------------------------------------------------------------------- summary


def _summarise(ctx: _Context, fits: dict, headline: str, lr: dict) -> FitResult:
    s = ctx.settings
    mf = fits[headline]
    m = mf.minimum
    layout, fixed = mf.layout, mf.fixed
    keep = ctx.point_mask > 0
    j = m.jacobian[keep]
    sigma2 = _sigma2(ctx, m)
    _, free = gauss_newton_step(m.jacobian, m.residuals, mf.lower, mf.upper, m.theta)
    cov = np.zeros((m.theta.size, m.theta.size))
    if np.any(free):
        try:
            cov[np.ix_(free, free)] = sigma2 * np.linalg.inv(j[:, free].T @ j[:, free])
        except np.linalg.LinAlgError:
            cov[np.ix_(free, free)] = np.inf
    se = np.sqrt(np.clip(np.diag(cov), 0, np.inf))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    log_e, tau, offsets = layout.unpack(m.theta, fixed, len(ctx.runs))
    e, tau = math.exp(float(log_e)), float(tau)
    ie, it = layout.index("log_E"), layout.index("tau_s")
    var_le = cov[ie, ie] if ie is not None else 0.0
    e_se = e * math.sqrt(var_le)
    eta = tau * e if layout.viscoelastic else 0.0
    eta_se = 0.0
    if it is not None:  # eta = tau E: the delta method with the tau-log E covariance
        c_te = cov[it, ie] if ie is not None else 0.0
        eta_se = math.sqrt(max(0.0, e**2 * cov[it, it] + eta**2 * var_le + 2 * e * eta * c_te))
    names = layout.names([r.name for r in ctx.runs])
    ident = {}
    warnings_ = []
    if ie is not None and not (math.isfinite(e_se) and e_se < _IDENTIFIABLE_REL_ERR * e):
        bound = unc.profile_bound(_corrected(mf), m.theta, m.loss,
                                  unc.CHI2_ONE_SIDED_95 * sigma2, ie, -1.0, math.log(2.0),
                                  mf.lower, mf.upper)
        ident["E"] = {"identifiable": False, "lower_bound_95_Pa": math.exp(bound),
                      "note": "the profiles hardly change with E: the data support only a "
                              "lower bound"}
        warnings_.append(f"E is not identifiable from these data: 95 % lower bound "
                         f"{math.exp(bound):.3g} Pa")
    elif ie is not None:
        ident["E"] = {"identifiable": True}
    upper_eta = _viscosity_upper_bound(ctx, fits, headline, sigma2)
    if upper_eta is not None:
        ident["eta_s"] = {"identifiable": False, "upper_bound_95_Pa_s": upper_eta,
                          "note": "no viscous signature the data support: only an upper "
                                  "bound"}
    elif it is not None:
        ident["eta_s"] = {"identifiable": bool(eta_se < _IDENTIFIABLE_REL_ERR * max(eta, 1e-300))}

    h00, h00_se = {}, {}
    free_cols = dict(zip(layout.free_gap_runs, range(layout.n_material, layout.size)))
    for i, run in enumerate(ctx.runs):
        h00[run.name] = run.initial_gap_m * 1e9 + float(offsets[i])
        h00_se[run.name] = float(se[free_cols[i]]) if i in free_cols else 0.0

    data = _data.summaries(ctx.data, m.residuals, ctx.batch, ctx.n_response, sigma2)
    misfit = any(entry["misfit"] for entry in data.values())
    chi2 = _data.chi2_per_point(ctx.data, m.residuals, ctx.batch, ctx.n_response)
    for t in ctx.data.types:
        entry, u = data[t.name], t.unit
        if entry["misfit"]:
            rms, free_noise = entry[f"residual_rms_{u}"], entry[f"noise_model_free_{u}"]
            shown = u.replace("_per_", "/")
            warnings_.insert(0, f"MISFIT: {t.name} residual rms {rms:.3g} {shown} is "
                                f"{rms / free_noise:.2g} x the noise {free_noise:.3g} {shown} "
                                "estimated without the model: a local minimum or a model "
                                "that does not describe these data")
        if t.noise_model_free is None:
            where = {"profiles": "profile", "force": "force curve",
                     "response": "frequency"}[t.name]
            warnings_.append(f"too few points per {where} (< 7) to estimate the {t.name}' "
                             "noise without the model: a misfit cannot be detected")
    profiles = data.get("profiles", {})
    if mf.numerical_passed is False:
        warnings_.append("the numerical error could not be brought below "
                         f"{s.numerical_tolerance:g} standard errors within "
                         f"max_grid_n = {s.max_grid_n}: see numerical_error")
    converged = all(f.minimum.converged for f in fits.values())
    reason = m.reason
    for name, other in fits.items():
        if not other.minimum.converged and name != headline:
            reason = f"{name} fit: {other.minimum.reason}"
    return FitResult(
        model=headline,
        young_modulus_Pa=e, young_modulus_stderr_Pa=e_se,
        solid_viscosity_Pa_s=eta, solid_viscosity_stderr_Pa_s=eta_se,
        solid_viscosity_upper_95_Pa_s=upper_eta,
        initial_gap_nm=h00, initial_gap_stderr_nm=h00_se,
        parameter_names=names,
        correlation=np.where(np.isfinite(corr), corr, np.nan).tolist(),
        noise_nm=profiles.get("noise_nm"), noise_model_free_nm=profiles.get(
            "noise_model_free_nm"), residual_rms_nm=profiles.get("residual_rms_nm"),
        chi2_per_dof=chi2, misfit=misfit,
        fits={name: _fit_summary(ctx, f) for name, f in fits.items()},
        likelihood_ratio=lr,
        grid_n=mf.grid_n,
        numerical_shift=_physical(mf, mf.numerical_shift, ctx),
        numerical_error=_physical(mf, mf.numerical_error, ctx),
        numerical_check_passed=mf.numerical_passed,
        n_points=ctx.n_points, n_parameters=int(m.theta.size),
        iterations=sum(f.iterations for f in fits.values()),
        converged=converged, reason=reason, valid=converged and not misfit,
        warnings=warnings_, identifiability=ident,
        loss_history=[float(x) for x in m.history], wall_time_s=0.0, timing_s={},
        settings=dataclasses.asdict(s), data=data,
    )


def _corrected(mf: ModelFit):
    """The fit's Jacobian evaluator, with its defect correction (if any) added to the
    residuals: the function whose minimum the fit reports."""
    if mf.correction is None:
        return mf.model.jacobian
    return with_offset(mf.model.jacobian, mf.correction[0])


def _viscosity_upper_bound(ctx: _Context, fits: dict, headline: str, sigma2: float):
    """eta_s's 95 % upper bound (Pa s) when the headline is the elastic film, or a
    Kelvin-Voigt film whose tau sits on 0: the profile likelihood of the Kelvin-Voigt fit
    in tau, from its optimum upward."""
    if "kelvin-voigt" not in fits:
        return None
    kv = fits["kelvin-voigt"]
    it = kv.layout.index("tau_s")
    if it is None:
        return None
    m = kv.minimum
    if headline != "elastic" and m.theta[it] > 0:  # a supported tau has its error bar
        return None
    evaluate = _corrected(kv)
    _, free = gauss_newton_step(m.jacobian, m.residuals, kv.lower, kv.upper, m.theta)
    free_all = np.ones_like(free)
    se_tau = standard_errors(m.jacobian, sigma2, free_all)[it]
    first = max(1.64 * se_tau, 1e-3 * ctx.t_scale) if math.isfinite(se_tau) else ctx.t_scale
    tau_u = unc.profile_bound(evaluate, m.theta, m.loss, unc.CHI2_ONE_SIDED_95 * sigma2, it,
                              +1.0, first, kv.lower, kv.upper)
    log_e, _, _ = kv.layout.unpack(m.theta, kv.fixed, kv.layout.n_runs)
    return float(tau_u * math.exp(float(log_e)))


def _fit_summary(ctx: _Context, mf: ModelFit) -> dict:
    m = mf.minimum
    log_e, tau, _ = mf.layout.unpack(m.theta, mf.fixed, mf.layout.n_runs)
    e = math.exp(float(log_e))
    # In residual units: nm (profiles; other types weighed in nm of profile noise), or
    # pN for force alone.
    unit = ctx.data.unit
    out = {"E_Pa": e, f"chi2_{unit}2": mf.loss, f"residual_rms_{unit}": _rms(ctx, mf),
           "numerical_check_passed": mf.numerical_passed,
           "chi2_from_other_models_correction": mf.estimated_loss is not None,
           "iterations": mf.iterations, "converged": m.converged, "grid_n": mf.grid_n}
    if mf.layout.viscoelastic:
        out["eta_s_Pa_s"] = float(tau) * e
        out["tau_s"] = float(tau)
    return out


def _physical(mf: ModelFit, delta, ctx: _Context) -> dict:
    """A theta-space vector (shift or error) in the parameters' own units."""
    layout = mf.layout
    log_e, tau, _ = layout.unpack(mf.minimum.theta, mf.fixed, layout.n_runs)
    e, tau = math.exp(float(log_e)), float(tau)
    ie, it = layout.index("log_E"), layout.index("tau_s")
    d_le = float(delta[ie]) if ie is not None else 0.0
    out = {"E_Pa": e * d_le}
    if layout.viscoelastic:
        d_tau = float(delta[it]) if it is not None else 0.0
        out["eta_s_Pa_s"] = e * d_tau + tau * e * d_le
    for col, i in enumerate(layout.free_gap_runs):
        out[f"h00_nm[{ctx.runs[i].name}]"] = float(delta[layout.n_material + col])
    return out


# --------------------------------------------------------------------------- start


# The start scan's moduli: 1 kPa to 1 GPa, half a decade apart (natural logs).
_SCAN_LOG_E = np.log(np.logspace(3, 9, 13))


def _scan_model(ctx: _Context) -> Model:
    """The start scan's model: the elastic film with every h00 as estimated, on a coarse
    grid at a loose tolerance."""
    layout = Layout(True, False, "fixed_tau", (), len(ctx.runs))
    return Model(ctx.experiment, layout, ctx.batch, (0.0, 0.0), ctx.grid(61),
                 Tolerance(1e-4, min_gap_m=ctx.min_gap_m), ctx.cache, ctx.response_for(61))


def _scan_young_modulus(ctx: _Context) -> float:
    """Best elastic E on a log grid 1 kPa..1 GPa (coarse grid, loose tolerance, h00 as
    estimated), refined by a parabola through the best three; one batched call."""
    candidates = _SCAN_LOG_E
    values = _scan_model(ctx).losses(candidates[:, None])
    if not np.any(np.isfinite(values)):
        raise RuntimeError("no modulus between 1 kPa and 1 GPa could simulate these runs")
    best = int(np.argmin(np.where(np.isfinite(values), values, np.inf)))
    log_e = candidates[best]
    if 0 < best < len(candidates) - 1 and np.all(np.isfinite(values[best - 1:best + 2])):
        y0, y1, y2 = values[best - 1:best + 2]
        denom = y0 - 2 * y1 + y2
        if denom > 0:
            log_e += 0.5 * (y0 - y2) / denom * (candidates[1] - candidates[0])
    ctx.say(f"start: a scan of elastic fits gives E ~ {math.exp(log_e):.3g} Pa")
    return float(math.exp(log_e))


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
