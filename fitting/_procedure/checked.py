"""One model's fit with its numerical check: the start, the bounded minimisation, the
discretisation's correction on refined grids, the viscous fit from the elastic optimum."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._residuals.batch import wider
from .._residuals.model import Model, Tolerance
from .._residuals.parameters import Layout, bounds, trust_radius
from .._statistics import uncertainty as unc
from .._statistics.optimizer import Minimum, gauss_newton_step, minimise, standard_errors
from .context import _Context
from .result import ModelFit
from .summary import _misfit, _sigma2


def _start_theta(layout: Layout, e_start, tau_start):
    theta = []
    if layout.fit_e:
        theta.append(math.log(e_start))
    if layout.fit_tau:
        theta.append(tau_start or 0.0)
    return np.asarray(theta + [0.0] * (len(layout.free_gap_runs) + len(layout.free_apex)
                                       + len(layout.free_distance_runs)), dtype=float)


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
                    trust_radius(model.layout, ctx.t_scale, ctx.response_runs),
                    dof=ctx.n_points - model.layout.size - ctx.n_nuisance, step_tolerance=s.step_tolerance,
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
    lower, upper = bounds(layout, ctx.runs, ctx.response_runs)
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
                corr, corr_error, probe = _discretisation_correction(ctx, layout, fixed, n,
                                                                     raw, model)
            else:
                corr, corr_error, probe = correction
            if corr is None:
                ctx.say("  numerical check failed: the refined grid did not solve")
                return ModelFit(name, layout, fixed, raw, n, lower, upper, model, None,
                                np.zeros_like(raw.theta), np.zeros_like(raw.theta), False,
                                iterations)
            start = np.clip(raw.theta + unc.gauss_newton_shift(
                raw.jacobian, raw.residuals, corr, raw.theta, lower, upper), lower, upper)
            if correction is not None and corr is correction[0]:
                ctx.say("  (tau = 0, where both films are one function: the other fit's "
                        "discretisation correction applies)")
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
                       (corr, corr_error, probe), fixed_fit.theta - raw.theta, error, passed,
                       iterations)
        ratio = np.max(np.abs(error) / np.where(se > 0, se, np.inf))
        # On to the check's finest grid, or, where its own check would pass max_grid_n,
        # to the next one (161 nodes checked on 321 and 641 within the default 1000).
        finer = next((k for k in (_refined(_refined(n)), _refined(n))
                      if _refined(_refined(k)) <= s.max_grid_n), None)
        if passed or finer is None or not fixed_fit.converged:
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
    # A Kelvin-Voigt fit that stayed at tau = 0 was corrected where it is the elastic
    # film itself (it started at the elastic optimum): its correction is the elastic one.
    k = kv.layout.index("tau_s")
    at_zero = (kv.correction is not None and k is not None and kv.minimum.theta[k] <= 0
               and (kv.minimum.theta - kv.numerical_shift)[k] <= 0)
    return _fit_checked(ctx, "elastic", layout, fixed, el.minimum.theta,
                        kv.correction if at_zero else None)


def _off_boundary(minimum: Minimum, layout: Layout) -> bool:
    """Whether a Kelvin-Voigt optimum left tau = 0 (else it is the elastic optimum); an
    elastic film never does (it is the other film at tau = 0)."""
    k = layout.index("tau_s")
    return k is not None and minimum.theta[k] > 0


def _refined(n: int) -> int:
    """The next grid of the numerical check: the spacing halved (the cells doubled).

    Halving, not dividing by sqrt(2): the correction is only as good as the finest grid,
    and on 18,483 points a finest grid of 161 nodes (81 checked on 114 and 161) left an
    estimated error above 0.2 standard errors and sent the fit on to 161 nodes, 1.7x
    slower in all than checking 81 on 161 and 321 (``benchmarks/bench_fit.py``)."""
    return 2 * n - 1


def _discretisation_correction(ctx: _Context, layout, fixed, n, raw: Minimum, model: Model):
    """Corrections (nm) of the N-grid residuals at the optimum, their error, and the
    correction of the probe's own force residuals (no baseline projected out, for the
    baseline's coefficients: ``fitting._statistics.baseline``); (None, None, None) where
    a grid failed.

    The residuals are compared without the baseline projected out and the correction
    projected afterwards (the projection is linear, so the fit's correction is the same),
    which leaves the probe's force corrected too at the cost of one more evaluation.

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
    for check in [model] + models:
        ctx.models.append(check)
        loss, res = check.residuals(raw.theta, probe=True)
        if not math.isfinite(loss):
            return None, None, None
        fine.append(res)
    spacing = [ctx.grid(k).r_core / ctx.grid(k).n_core for k in levels]
    c_spacing, error = unc.richardson_correction(fine[0], fine[1], fine[2],
                                                 spacing[0] / spacing[1],
                                                 spacing[1] / spacing[2])
    c_domain = fine[3] - fine[0]
    probe = c_spacing + c_domain
    return model.project(probe), model.project(error + c_domain), probe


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


# The start scan's moduli: 1 kPa to 1 GPa, half a decade apart (natural logs).
_SCAN_LOG_E = np.log(np.logspace(3, 9, 13))


def _scan_model(ctx: _Context) -> Model:
    """The start scan's model: the elastic film with every h00 as estimated, on a coarse
    grid at a loose tolerance."""
    layout = Layout(True, False, "fixed_tau", (), len(ctx.runs))
    return Model(ctx.experiment, layout, ctx.batch, (0.0, 0.0), ctx.grid(61),
                 Tolerance(1e-4, min_gap_m=ctx.min_gap_m), ctx.cache, ctx.response_for(61),
                 ctx.lanes)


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
