"""The ``FitResult`` assembled from the fitted models: the covariance and standard errors,
E and eta_s, identifiability and bounds, h00, distance origins and apexes, every data
type's noise and misfit, the warnings, and each model's own summary."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._statistics import noise
from .._statistics import uncertainty as unc
from .._statistics.baseline import baselines
from .._statistics.model_choice import viscous_term_test
from .._statistics.optimizer import Minimum, gauss_newton_step, standard_errors, with_offset
from .context import _Context
from .result import FitResult, ModelFit

# Relative standard error beyond which a parameter is reported as not identifiable.
_IDENTIFIABLE_REL_ERR = 0.5


def _sigma2(ctx: _Context, mf_min: Minimum) -> float:
    """The reference type's noise^2 in residual units: given, or from the residuals."""
    given = ctx.data.given_sigma()
    if given is not None:
        return given**2
    return mf_min.loss / max(1, ctx.n_points - mf_min.theta.size - ctx.n_nuisance)


def _rms(ctx: _Context, mf: ModelFit) -> float:
    """Residual rms over every point, in residual units (nm for profiles)."""
    return math.sqrt(mf.loss / ctx.n_points)


def _misfit(ctx: _Context, mf: ModelFit, need_estimate=True) -> bool:
    """Residuals of some data type far above its noise estimated without the model
    (``noise.misfit``); without any such estimate, ``not need_estimate``."""
    if all(t.noise_model_free is None for t in ctx.data.types):
        return not need_estimate
    summary = noise.summaries(ctx.data, mf.minimum.residuals, ctx.batch, ctx.n_response,
                              1.0, mf.minimum.jacobian, ctx.series)
    return any(entry["misfit"] for entry in summary.values())


def _likelihood_ratio(fits: dict, ctx: _Context) -> dict:
    if "elastic" not in fits or "kelvin-voigt" not in fits:
        return {}
    el, kv = fits["elastic"], fits["kelvin-voigt"]
    if not kv.layout.fit_tau:
        return {}
    return viscous_term_test(el.loss, kv.loss, _sigma2(ctx, kv.minimum))


def _summarise(ctx: _Context, fits: dict, headline: str, lr: dict) -> FitResult:
    """The ``FitResult`` of the headline model's fit ``fits[headline]``: its parameters in
    SI with their errors, the bounds of what the data cannot pin, every data type's
    noise and misfit, the warnings, and each model's own summary."""
    s = ctx.settings
    mf = fits[headline]
    m = mf.minimum
    layout = mf.layout
    sigma2 = _sigma2(ctx, m)
    cov, se, corr = _covariance(ctx, mf, sigma2)
    e, e_se, eta, eta_se = _film(layout, mf.fixed, m.theta, cov, len(ctx.runs))
    ident, upper_eta, unpinned = _identifiability(ctx, fits, headline, sigma2,
                                                  (e, e_se, eta, eta_se))
    warnings_ = list(ctx.warnings) + unpinned
    h00, h00_se, origin, origin_se = _offsets(ctx, layout, mf.fixed, m.theta, se)
    apex, apex_se, drift = _apexes(ctx, layout, m.theta, se, cov)
    baseline, baseline_warnings = baselines(ctx, mf, cov, sigma2)
    warnings_.extend(baseline_warnings)
    # Without the numerical check the residuals keep the fit grid's own error, smooth
    # along every series: the structure test is then reported, not decisive.
    data = noise.summaries(ctx.data, m.residuals, ctx.batch, ctx.n_response, sigma2,
                           m.jacobian, ctx.series, structure_is_misfit=s.numerical_check)
    warnings_ = _data_warnings(ctx, data, warnings_)
    misfit = any(entry["misfit"] for entry in data.values())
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
        parameter_names=layout.names([r.name for r in ctx.runs],
                                     [r.name for r in ctx.response_runs]),
        correlation=np.where(np.isfinite(corr), corr, np.nan).tolist(),
        noise_nm=profiles.get("noise_nm"), noise_model_free_nm=profiles.get(
            "noise_model_free_nm"), residual_rms_nm=profiles.get("residual_rms_nm"),
        chi2_per_dof=noise.chi2_per_point(ctx.data, m.residuals, ctx.batch, ctx.n_response),
        misfit=misfit,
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
        settings=dataclasses.asdict(s), data=data, baseline=baseline,
        distance_offset_nm=origin, distance_offset_stderr_nm=origin_se,
        apex_um=apex, apex_stderr_um=apex_se, apex_drift_um_per_s=drift,
    )


def _covariance(ctx: _Context, mf: ModelFit, sigma2: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The parameters' covariance at the optimum (n_theta, n_theta), theta units (inf
    where the free parameters' information matrix is singular, 0 for those on a bound),
    their standard errors (n_theta,) and their correlation matrix (n_theta, n_theta; NaN
    where an error is 0)."""
    m = mf.minimum
    j = m.jacobian[ctx.point_mask > 0]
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
    return cov, se, corr


def _film(layout, fixed, theta, cov, n_runs: int) -> tuple[float, float, float, float]:
    """(E Pa, its standard error, eta_s Pa s, its standard error) from theta's log E and
    tau = eta_s / E (eta_s's error by the delta method with the tau-log E covariance)."""
    log_e, tau, _ = layout.unpack(theta, fixed, n_runs)
    e, tau = math.exp(float(log_e)), float(tau)
    ie, it = layout.index("log_E"), layout.index("tau_s")
    var_le = cov[ie, ie] if ie is not None else 0.0
    e_se = e * math.sqrt(var_le)
    eta = tau * e if layout.viscoelastic else 0.0
    eta_se = 0.0
    if it is not None:
        c_te = cov[it, ie] if ie is not None else 0.0
        eta_se = math.sqrt(max(0.0, e**2 * cov[it, it] + eta**2 * var_le + 2 * e * eta * c_te))
    return e, e_se, eta, eta_se


def _identifiability(ctx: _Context, fits: dict, headline: str, sigma2: float, film
                     ) -> tuple[dict, float | None, list]:
    """Whether the data pin E and eta_s (``identifiability``), with E's 95 % lower bound
    (Pa) where they do not; eta_s's 95 % upper bound (Pa s) where no viscous term is
    supported and ``settings.viscosity_bound`` asks for it, else None; and the warning
    for an unpinned E (a list, empty or of one). ``film``: (E, its standard error,
    eta_s, its standard error), Pa and Pa s."""
    warnings_ = []
    mf = fits[headline]
    m, layout = mf.minimum, mf.layout
    e, e_se, eta, eta_se = film
    ie, it = layout.index("log_E"), layout.index("tau_s")
    ident = {}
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
    upper_eta = (_viscosity_upper_bound(ctx, fits, headline, sigma2)
                 if ctx.settings.viscosity_bound else None)
    if upper_eta is not None:
        ident["eta_s"] = {"identifiable": False, "upper_bound_95_Pa_s": upper_eta,
                          "note": "no viscous signature the data support: only an upper "
                                  "bound"}
    elif it is not None:
        ident["eta_s"] = {"identifiable": bool(eta_se < _IDENTIFIABLE_REL_ERR * max(eta, 1e-300))}
    return ident, upper_eta, warnings_


def _offsets(ctx: _Context, layout, fixed, theta, se) -> tuple[dict, dict, dict, dict]:
    """Per run: h00 (nm) and its standard error (0 where held); per response run: the
    distance origin (nm) and its standard error (0 where given or held)."""
    h00, h00_se = {}, {}
    _, _, offsets = layout.unpack(theta, fixed, len(ctx.runs))
    free_cols = dict(zip(layout.free_gap_runs, range(layout.n_material, layout.size)))
    for i, run in enumerate(ctx.runs):
        h00[run.name] = run.initial_gap_m * 1e9 + float(offsets[i])
        h00_se[run.name] = float(se[free_cols[i]]) if i in free_cols else 0.0
    origin, origin_se = {}, {}
    free_origin = {i: layout.distance_start + col
                   for col, i in enumerate(layout.free_distance_runs)}
    moved = layout.distances(theta)
    for i, run in enumerate(ctx.response_runs):
        origin[run.name] = run.distance_offset_m * 1e9 + float(moved[i])
        origin_se[run.name] = float(se[free_origin[i]]) if i in free_origin else 0.0
    return h00, h00_se, origin, origin_se


def _data_warnings(ctx: _Context, data: dict, warnings_: list) -> list:
    """``warnings_`` with what every data type's summary says: smooth structure left by an
    unchecked fit, a MISFIT (first), too few points to estimate its noise without the
    model."""
    warnings_ = list(warnings_)
    if not ctx.settings.numerical_check:
        for name, entry in data.items():
            test = entry["lack_of_fit"]
            if test is not None and test["p_value"] < 1e-3:
                warnings_.append(
                    f"{name} residuals keep smooth structure (p = {test['p_value']:.2g}); "
                    "with the numerical check skipped, the fit grid's own error may be it: "
                    "rerun without --no-numerical-check to tell")
    for t in ctx.data.types:
        entry, u = data[t.name], t.unit
        if entry["misfit"]:
            warnings_.insert(0, "MISFIT: " + noise.misfit_reason(t.name, entry, u))
        if t.noise_model_free is None:
            where = {"profiles": "profile", "force": "force curve",
                     "response": "frequency"}[t.name]
            warnings_.append(f"too few points per {where} (< 7) to estimate the {t.name}' "
                             "noise without the model: a misfit cannot be detected")
    return warnings_


def _apexes(ctx: _Context, layout, theta, se, cov) -> tuple[dict, dict, dict]:
    """Each line or image run's apex ([x] or [x, y], um, in the instrument's frame) and
    its standard errors (0 where the file holds it); per frame (``apex = "per_frame"``)
    a list of [t_s, x] or [t_s, x, y], the errors alike, and the drift (``_drift``)."""
    moved = layout.apex(np.asarray(theta))
    column = {key: layout.apex_start + k for k, key in enumerate(layout.free_apex)}
    apex, apex_se, drift = {}, {}, {}
    for i, run in enumerate(ctx.runs):
        if run.profile_kind == "radial":
            continue
        axes = (0, 1) if run.profile_kind == "image" else (0,)
        starts = run.apex_starts_m * 1e6
        values = [[float(starts[f, a] + moved[i, f, a]) for a in axes]
                  for f in range(len(starts))]
        errors = [[float(se[column[(i, a, f)]]) if (i, a, f) in column else 0.0
                   for a in axes] for f in range(len(starts))]
        if not run.apex_per_frame:
            apex[run.name], apex_se[run.name] = values[0], errors[0]
            continue
        t = [float(v) for v in run.apex_frame_t_s]
        apex[run.name] = [[tf] + v for tf, v in zip(t, values)]
        apex_se[run.name] = [[tf] + e for tf, e in zip(t, errors)]
        drift[run.name] = _drift(np.asarray(t), np.asarray(values), axes, cov,
                                 [[column.get((i, a, f)) for f in range(len(t))]
                                  for a in axes])
    return apex, apex_se, drift


def _drift(t, values, axes, cov, columns) -> dict:
    """The apex's drift rate (um/s) per axis: the least-squares slope of the frames'
    apexes against t, ``w @ a`` with ``w = (t - mean t) / sum (t - mean t)^2``, and its
    standard error from the fit's covariance of those apexes, ``sqrt(w C w)`` (the
    frames' apexes share E and h00: their errors are correlated)."""
    dt = t - t.mean()
    w = dt / max(float(dt @ dt), 1e-300)
    out = {}
    for k, a in enumerate(axes):
        cols = columns[k]
        slope = float(w @ values[:, k])
        var = 0.0
        if all(c is not None for c in cols):
            block = cov[np.ix_(cols, cols)]
            var = float(w @ block @ w)
        out["xy"[a]] = [slope, math.sqrt(max(var, 0.0)) if math.isfinite(var) else math.inf]
    return out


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
                              +1.0, first, kv.lower, kv.upper, tolerance=0.02)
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
    for col, name in enumerate(layout.apex_names([run.name for run in ctx.runs])):
        out[name] = float(delta[layout.apex_start + col])
    for col, i in enumerate(layout.free_distance_runs):
        out[f"distance_offset_nm[{ctx.response_runs[i].name}]"] = float(
            delta[layout.distance_start + col])
    return out
