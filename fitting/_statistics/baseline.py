"""The AFM baseline a fit eliminated: its coefficients, their errors, and what it missed.

The force residuals are fitted with each run's baseline projected out
(``fitting._residuals.model``: variable projection, exact because the baseline's columns
do not depend on the parameters). At the
optimum theta the coefficients are the least-squares baseline of what the probe's model
leaves, ``beta = A^+ (F_measured - F_model(theta))``, and the joint covariance of
(theta, beta) gives

    cov(beta) = sigma^2 (A^T A)^-1 + D cov(theta) D^T,   D = d beta / d theta = -A^+ J,

with J the Jacobian of the probe's force alone (``Model.probe_jacobian``), and their
covariance with theta ``D cov(theta)``. The probe's force carries the numerical check's
defect correction (``ModelFit.correction[2]``), as theta does.
"""

from __future__ import annotations

import math

import numpy as np

from ehdjax.internal import BASELINE_UNITS, baseline_columns, identifiable_terms

# Delta chi^2 (in units of the noise) of a baseline that changes with distance above
# which the fit says so: chi^2 with 2 degrees of freedom passes it with p ~ 1e-6.
_TREND_CHI2 = 28.0


def baselines(ctx, mf, cov: np.ndarray, sigma2: float) -> tuple[dict, list]:
    """({run name: {term: entry}}, warnings) for the runs with a baseline: each term's
    value (SI), standard error and correlation with E where fitted; its value where
    fixed; why not, where the samples cannot tell it from the others."""
    runs = [(i, run) for i, run in enumerate(ctx.runs)
            if run.baseline_terms or run.baseline_fixed]
    if not runs or ctx.batch is None:
        return {}, []
    m = mf.minimum
    res, jac = mf.model.probe_jacobian(m.theta)
    if mf.correction is not None:  # the discretisation's effect on the probe's force
        res = res + mf.correction[2]
    n_runs, width = len(ctx.runs), int(np.asarray(ctx.batch.mask).shape[1]
                                       + np.asarray(ctx.batch.force_mask).shape[1])
    res = res[:n_runs * width].reshape(n_runs, width)
    jac = jac[:n_runs * width].reshape(n_runs, width, -1)
    projected = m.jacobian[:n_runs * width].reshape(n_runs, width, -1)
    final = m.residuals[:n_runs * width].reshape(n_runs, width)
    p, w = ctx.batch.n_profile_columns, float(np.asarray(ctx.batch.weights)[1])
    ie = mf.layout.index("log_E")
    noise2 = sigma2 / w**2  # N^2
    out, warnings = {}, []
    for i, run in runs:
        q = run.force_t_s.size
        rows = slice(p, p + q)
        kept, dropped = identifiable_terms(run.baseline_terms, run.force_t_s, run.segments)
        entry = {}
        for term, value in run.baseline_fixed:
            entry[term] = {"value": float(value), "unit": BASELINE_UNITS[term],
                           "status": "fixed"}
        if kept:
            a = baseline_columns(kept, run.force_t_s, run.segments)
            pinv = np.linalg.pinv(a)
            beta = -pinv @ (res[i, rows] / w)
            d = -pinv @ (jac[i, rows] / w)
            cov_b = noise2 * np.linalg.inv(a.T @ a) + d @ cov @ d.T
            se = np.sqrt(np.clip(np.diag(cov_b), 0.0, np.inf))
            cross = d @ cov[:, ie] if ie is not None else None
            for k, term in enumerate(kept):
                item = {"value": float(beta[k]), "unit": BASELINE_UNITS[term],
                        "stderr": float(se[k]), "status": "fitted"}
                if cross is not None and se[k] > 0 and cov[ie, ie] > 0:
                    item["correlation_with_E"] = float(
                        cross[k] / (se[k] * math.sqrt(cov[ie, ie])))
                entry[term] = item
        for term in dropped:
            entry[term] = {"value": None, "unit": BASELINE_UNITS[term],
                           "status": "not identifiable",
                           "note": _why_not(term)}
            warnings.append(f"run {run.name}: the {term} of the baseline cannot be told "
                            f"apart from the other terms over the samples fitted "
                            f"({_why_not(term)})")
        trend = _trend(run, kept, final[i, rows], projected[i, rows], sigma2)
        if trend is not None:
            entry["distance_trend_chi2"] = trend
            if trend > _TREND_CHI2:
                warnings.append(
                    f"run {run.name}: the force residuals follow the travel beyond the "
                    f"linear baseline (delta chi^2 = {trend:.3g} for a curvature with travel "
                    "and a drag that changes with distance): drag on the cantilever that "
                    "depends on its height, or a baseline the fit lacks")
        out[run.name] = entry
    return out, warnings


def _why_not(term: str) -> str:
    if term == "drag":
        return ("the samples fitted are at one drive velocity, where drag is a constant "
                "force: it is part of the offset")
    return "its column is a combination of the others at these samples"


def _trend(run, kept, residuals, jacobian, sigma2: float) -> float | None:
    """Delta chi^2 (units of the noise) that a curvature of the baseline with travel and a
    drag proportional to travel would remove from the fit's final force residuals (both
    made orthogonal to the baseline and the model's own directions), or None without a
    drive that moves."""
    travel = baseline_columns(("slope",), run.force_t_s, run.segments)[:, 0]
    velocity = baseline_columns(("drag",), run.force_t_s, run.segments)[:, 0]
    if not np.any(travel):
        return None
    extra = [travel**2] + ([velocity * travel] if "drag" in kept else [])
    span = np.concatenate([baseline_columns(kept, run.force_t_s, run.segments), jacobian], axis=1)
    span = span / np.maximum(np.linalg.norm(span, axis=0), 1e-300)
    u, sv, _ = np.linalg.svd(span, full_matrices=False)
    basis = u[:, sv > 1e-10 * sv[0]] if sv.size and sv[0] > 0 else u[:, :0]
    e = np.stack(extra, axis=1)
    e = e - basis @ (basis.T @ e)
    norms = np.linalg.norm(e, axis=0)
    if not np.all(norms > 1e-9 * np.linalg.norm(np.stack(extra, axis=1), axis=0)):
        return None
    q, _ = np.linalg.qr(e / norms)
    return float(np.sum((q.T @ residuals) ** 2) / sigma2)
