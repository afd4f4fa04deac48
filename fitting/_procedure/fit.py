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

A force curve fitted until the model's gap reaches a floor first gets a pass that only
places the cut (``_placing``: the elastic film, unchecked), then the passes above.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections import Counter
from typing import Callable

import numpy as np

from ehdjax import require_x64
from ehdjax.internal import cancel_pending
from ehdjax.internal import Experiment, ExperimentError

from .._residuals.parameters import Layout
from .checked import (_SCAN_LOG_E, _check_models, _extend_with_tau, _fit_checked,
                      _fit_viscous, _scan_model, _scan_young_modulus, _settle_elastic,
                      _start_theta)
from .context import _Context
from .force_cuts import _ForceCuts, _model_cuts
from .prediction import _prediction
from .result import FitResult
from .settings import FitSettings
from .summary import _likelihood_ratio, _summarise


def fit(experiment: Experiment, settings: FitSettings = FitSettings(),
        progress: Callable[[str], None] | None = None, cache=None,
        keep_prediction: bool = False, lanes=None) -> FitResult:
    """Fit the film of ``experiment`` to its measured profiles and force curves (all runs
    jointly, each data type weighed by its own noise: ``fitting._statistics.noise``).

    ``progress`` receives one line per iteration; ``cache`` is a folder that keeps the
    compiled programs between processes (``ehdjax.internal.cache_dir()``; None: none).
    ``keep_prediction``: keep the headline model at its optimum in ``result.prediction``
    (to plot it), taken from the fit's own last evaluation there: what ``predict`` gives,
    on the fit's grid and at its tolerance, with no program of its own to build.
    ``lanes``: the ``fitting._maps.lanes.Lanes`` this fit is one lane of (``fit_map``: its
    evaluations are made with the other lanes' in one call), or None.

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
                                             unchecked, keep_prediction, lanes)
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


def _passes(experiment, settings, say, cache, cuts, unchecked, prediction, lanes):
    """The fit passes of ``fit`` (one, or more while force cuts move): (result, timing,
    the experiment as last cut)."""
    result, timing = _fit_pass(experiment, _placing(settings) if unchecked else settings,
                               say, cache, prediction, lanes)
    while cuts.active and math.isfinite(result.young_modulus_Pa):
        # A lane traces the cut's solve outside the lane calls: one lane at a time, since
        # tracing patches equinox's globals unless EQX_ON_ERROR=nan
        # (``can_build_in_background``).
        with lanes.serial if lanes is not None else contextlib.nullcontext():
            found = _model_cuts(experiment, result, cache)
        moves = cuts.moved(experiment, found, say)
        if not (moves or unchecked):
            break
        experiment = cuts.apply(experiment, moves, result)
        again, more = _fit_pass(experiment, cuts.restart(settings, result), say, cache,
                                prediction, lanes)
        timing = [timing[0] + more[0], timing[1] + more[1]]
        result, unchecked = again, False
        cuts.fits += 1
    return result, timing, experiment


def _placing(settings: FitSettings) -> FitSettings:
    """The settings of a pass that only places the next force cut: no numerical check,
    no eta_s bound, and the elastic film alone where the model is to be chosen (the cut
    is where the model's gap reaches the floor, which a viscous term of the size the
    choice could support moves by less than a sample; the next pass moves the cut again
    if the chosen model puts it elsewhere)."""
    model = settings.model
    if model == "auto" and settings.solid_viscosity_fixed is None:
        model = "elastic"
    return dataclasses.replace(settings, numerical_check=False, viscosity_bound=False,
                               model=model)


def _fit_pass(experiment: Experiment, settings: FitSettings, say, cache,
              prediction: bool = False, lanes=None):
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
    ctx = _Context(experiment, runs, response_runs, settings, say, cache, lanes)
    free_gap = settings.fit_initial_gap
    free_runs = tuple(i for i, run in enumerate(runs)
                      if (free_gap if free_gap is not None else not run.initial_gap_given))
    free_origins = _free_origins(experiment, response_runs, ctx)
    # Each line or image run's apex, unless its file holds it (``Run.free_apex_axes``);
    # with ``apex = "per_frame"`` each frame's (``Run.apex_starts_m``).
    free_apex = tuple((i, axis, frame) for i, run in enumerate(runs)
                      for frame in range(len(run.apex_starts_m)) for axis in run.free_apex_axes)
    elastic_layout = Layout(settings.fit_young_modulus, False, "fixed_tau", free_runs,
                            len(runs), free_origins, len(response_runs), free_apex)
    viscous = settings.model != "elastic"
    kv_mode = "fixed_eta" if settings.solid_viscosity_fixed is not None else "free"
    kv_layout = Layout(settings.fit_young_modulus, True, kv_mode, free_runs, len(runs),
                       free_origins, len(response_runs), free_apex)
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


def _free_origins(experiment: Experiment, response_runs, ctx: _Context) -> tuple:
    """The response runs whose distance origin the fit frees: those without a given
    ``distance_offset_nm``. A bonded layer's response matrices depend on the gap itself,
    so its origin stays where it starts (the estimate), and the fit says so."""
    free = tuple(i for i, run in enumerate(response_runs) if not run.distance_offset_given)
    if free and experiment.thickness_m is not None:
        ctx.warnings.append(
            "the distance origin of a bonded layer's G* is not fitted (its factored "
            "response depends on each gap): it is held at its estimate from the rigid far "
            "field; give distance_offset_nm to set it")
        return ()
    return free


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
