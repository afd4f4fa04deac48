"""What a fit's numbers are worth: noise, error bars, bounds, model choice, numerics.

- ``model_free_noise``: the measurement noise estimated without the model, from local
  cubic fits along r within each profile, so a misfit (a local minimum, a wrong model)
  shows as residuals far above it.
- ``profile_bound``: a one-sided 95 % bound of a parameter the data cannot pin, where the
  profiled sum of squares has risen by 2.71 sigma^2.
- ``likelihood_ratio``: the test of tau > 0 against the elastic film, on the boundary of
  the parameter space (a 50:50 mixture of chi^2_0 and chi^2_1).
- ``richardson_correction``: what the discretisation does to the residuals, from two
  refinements, and its effect on the parameters by one Gauss-Newton step.
"""

from __future__ import annotations

import math

import numpy as np

from .optimizer import active_set

# The one-sided 95 % point of chi^2_1 (and of the 50:50 boundary mixture's tail).
CHI2_ONE_SIDED_95 = 2.7055
# Points per local fit of the model-free noise, and the fit's polynomial degree.
_NOISE_WINDOW, _NOISE_DEGREE = 7, 3
# Scores beyond 3.5 rough sigmas are outliers; a unit normal truncated there has
# E[z^2 | |z| < 3.5] = 1 - 2 (3.5) phi(3.5) / (2 Phi(3.5) - 1).
_TRIM = 3.5
_TRIM_FACTOR = 1.0 - 2 * _TRIM * math.exp(-_TRIM**2 / 2) / math.sqrt(2 * math.pi) / math.erf(
    _TRIM / math.sqrt(2))


def model_free_noise(runs) -> tuple[float, int] | None:
    """Noise (nm) of the measured gaps, estimated without the model, and the number of
    windows it came from.

    Within each profile (one run, one time), points sorted by r; each window of 7
    consecutive points gets a least-squares cubic in r, and the middle point's residual
    ``e = ((I - H) h)_mid`` has variance ``sigma^2 (I - H)_mid,mid`` for white noise. A
    cubic absorbs the parabola and the dimple's curvature over a few spacings, so what
    is left is noise. The scores ``z = e / sqrt((I - H)_mid,mid)`` are then N(0, sigma^2):
    a first scale from their median absolute value (robust to the few windows that
    straddle a sharp rim), then the mean square of those within 3.5 of it, corrected for
    the truncation (about 3x more efficient than the median alone). None when no profile
    has 7 points.
    """
    z = []
    for run in runs:
        if run.t_s.size == 0:
            continue
        # Along the line itself for a line through the apex (both sides), else by r.
        along = run.x_m if getattr(run, "profile_kind", "radial") == "line" else run.r_m
        order = np.lexsort((along, run.t_s))
        t, r, h = run.t_s[order], along[order] * 1e6, run.h_m[order] * 1e9
        starts = np.flatnonzero(np.r_[True, t[1:] != t[:-1]])
        ends = np.r_[starts[1:], t.size]
        for a, b in zip(starts, ends):
            if b - a >= _NOISE_WINDOW:
                z.append(_window_scores(r[a:b], h[a:b]))
    if not z:
        return None
    z = np.concatenate(z)
    return _robust_scale(z), int(z.size)


def model_free_force_noise(runs) -> tuple[float, int] | None:
    """Noise (N) of the measured forces, estimated without the model, and the number of
    windows: ``model_free_noise``'s estimator along t within each force curve (a cubic
    over 7 consecutive samples follows the drainage force's rise; at the samples where a
    drive's velocity steps, a few windows straddle a kink, which the robust scale and the
    trimming discount). None when no curve has 7 points."""
    z = []
    for run in runs:
        if run.force_t_s.size >= _NOISE_WINDOW:
            z.append(_window_scores(run.force_t_s, run.force_N * 1e12))  # pN
    if not z:
        return None
    sigma = _robust_scale(np.concatenate(z))
    return sigma * 1e-12, int(sum(x.size for x in z))


def model_free_response_noise(runs) -> tuple[float, int] | None:
    """Noise (N/m) of measured G' and G'' (pooled), estimated without the model, and the
    number of windows: ``model_free_noise``'s estimator along log D within each
    frequency's G' and G'' (both vary smoothly over decades of D). None when no
    frequency has 7 gaps."""
    z = []
    for run in runs:
        for f in np.unique(run.response_f_Hz):
            sel = run.response_f_Hz == f
            if np.count_nonzero(sel) < _NOISE_WINDOW:
                continue
            order = np.argsort(run.response_D_m[sel])
            x = np.log(run.response_D_m[sel][order])
            g = run.response_G[sel][order]
            z += [_window_scores(x, g.real * 1e3), _window_scores(x, g.imag * 1e3)]  # mN/m
    if not z:
        return None
    return _robust_scale(np.concatenate(z)) * 1e-3, int(sum(x.size for x in z))


def _robust_scale(z) -> float:
    """The standard deviation of N(0, sigma^2) scores with a few outliers: a first scale
    from the median |z|, then the truncation-corrected mean square within 3.5 of it."""
    rough = np.median(np.abs(z)) / 0.6744897501960817
    if rough == 0.0:
        return 0.0
    inside = z[np.abs(z) < _TRIM * rough]
    return float(math.sqrt(np.mean(inside**2) / _TRIM_FACTOR))


def misfit_ratio(n_windows: int) -> float:
    """The residual-to-noise ratio above which residuals are a misfit.

    The noise estimate from n windows scatters by about 1/sqrt(n) relative (neighbouring
    windows share points, which roughly halves the independent ones while the mean square
    halves the variance); five such spreads, and never under 5 %, make a false alarm
    from chance negligible while a wrong model (typically 10-20 % above the noise on the
    paper's scenes) is caught.
    """
    return 1.0 + max(0.05, 5.0 / math.sqrt(max(n_windows, 1)))


def _window_scores(r, h):
    """Standardised middle residuals of local cubic fits in every 7-point window."""
    k = _NOISE_WINDOW
    idx = np.arange(r.size - k + 1)[:, None] + np.arange(k)[None, :]
    x = r[idx] - r[idx[:, k // 2]][:, None]
    scale = np.maximum(np.max(np.abs(x), axis=1, keepdims=True), 1e-300)
    x = x / scale  # conditioning of the Vandermonde matrix
    design = x[..., None] ** np.arange(_NOISE_DEGREE + 1)  # (W, k, 4)
    hat = design @ np.linalg.pinv(design)  # (W, k, k)
    mid = k // 2
    row = -hat[:, mid, :]
    row[:, mid] += 1.0  # (I - H)[mid, :]
    e = np.einsum("wk,wk->w", row, h[idx])
    return e / np.sqrt(row[:, mid])


def likelihood_ratio(loss_elastic: float, loss_viscous: float, sigma2: float):
    """``(statistic, p-value)`` of tau > 0 against tau = 0.

    The statistic is the drop of the sum of squares in units of sigma^2. tau = 0 lies on
    the boundary of the parameter space, so under the elastic film the statistic follows
    a 50:50 mixture of chi^2_0 (a point mass at 0) and chi^2_1 (Self & Liang 1987):
    p = 1/2 P(chi^2_1 > stat) for stat > 0, and 1 at stat = 0.
    """
    stat = max(0.0, (loss_elastic - loss_viscous) / sigma2)
    if stat <= 0.0:
        return 0.0, 1.0
    return stat, 0.5 * math.erfc(math.sqrt(stat / 2.0))


def profiled_loss(jac, res, index):
    """Sum of squares with every other free parameter re-optimised to first order.

    ``|r|^2 - g_o^T (J_o^T J_o)^{-1} g_o`` over the columns o other than ``index``: the
    linearised profile, exact for a model linear in the other parameters.
    """
    others = np.ones(jac.shape[1], dtype=bool)
    others[index] = False
    loss = float(res @ res)
    if not np.any(others):
        return loss, np.zeros(0)
    jo = jac[:, others]
    g = jo.T @ res
    step = -np.linalg.lstsq(jo.T @ jo, g, rcond=None)[0]
    return loss + float(g @ step), step


def profile_bound(evaluate, theta, loss, rise, index, direction, first_step, lower, upper,
                  max_expansions: int = 12, iterations: int = 6, tolerance: float = 0.0):
    """Where the profiled loss has risen by ``rise`` above ``loss`` (its value at the
    optimum ``theta``), walking parameter ``index`` in ``direction`` (+1 or -1).

    ``evaluate(theta) -> (loss, r, J)``. Each trial moves the other parameters along
    their conditional Gauss-Newton step, so the bound is that of the profile likelihood,
    not of a slice through the optimum. With ``tolerance`` > 0 the search stops at a
    trial whose profiled loss is within ``tolerance`` x ``rise`` of the target (0.02: a
    95 % bound's chi^2 within 2 %, the bound to about 1 % of its distance from the
    optimum where the profile is quadratic). Returns the parameter value, or +-inf when
    the loss never reaches the target (the data do not bound the parameter that way).
    """
    theta = np.asarray(theta, dtype=float)
    target = loss + rise
    others = np.arange(theta.size) != index
    base, current = theta.copy(), theta.copy()

    def at(value):
        trial = current.copy()
        trial[index] = value
        trial = np.clip(trial, lower, upper)
        loss, res, jac = evaluate(trial)
        if not math.isfinite(loss):
            return math.inf, trial
        prof, step = profiled_loss(jac, res, index)
        moved = trial.copy()
        moved[others] = np.clip(trial[others] + step, lower[others], upper[others])
        return prof - target, moved

    x_in, f_in = base[index], -rise
    x_out = base[index] + direction * first_step
    f_out = None
    for _ in range(max_expansions):
        f_out, moved = at(x_out)
        if f_out >= 0:
            break
        current = moved
        x_in, f_in = x_out, f_out
        x_out = base[index] + 4.0 * (x_out - base[index])
    else:
        return direction * math.inf
    if not math.isfinite(f_out):  # the model fails out there: the last good point
        return float(x_in)
    for _ in range(iterations):  # regula falsi between a point inside and one outside
        frac = f_in / (f_in - f_out) if f_in != f_out else 0.5
        x_mid = x_in + min(max(frac, 0.1), 0.9) * (x_out - x_in)
        f_mid, moved = at(x_mid)
        if math.isfinite(f_mid) and abs(f_mid) <= tolerance * rise:
            return float(x_mid)
        if not math.isfinite(f_mid) or f_mid >= 0:
            x_out, f_out = x_mid, (f_mid if math.isfinite(f_mid) else f_out)
        else:
            x_in, f_in, current = x_mid, f_mid, moved
    frac = f_in / (f_in - f_out) if f_in != f_out else 0.5
    return float(x_in + frac * (x_out - x_in))


def gauss_newton_shift(jac, res, correction, theta, lower, upper):
    """Parameter change of one Gauss-Newton step when ``correction`` is added to the
    residuals: ``-(J_F^T J_F)^{-1} J_F^T correction`` on the free set F."""
    grad = jac.T @ res
    free = ~np.asarray(active_set(theta, grad, lower, upper))
    shift = np.zeros(jac.shape[1])
    if np.any(free):
        jf = jac[:, free]
        shift[free] = -np.linalg.lstsq(jf.T @ jf, jf.T @ correction, rcond=None)[0]
    return shift


def richardson_correction(res_1, res_2, res_3, q1: float, q2: float):
    """Corrections to the coarsest grid's residuals toward the converged grid (nm).

    The scheme is second order in the spacing h; the three grids have spacings
    h1 > h2 > h3 with ratios ``q1 = h1/h2`` and ``q2 = h2/h3``. ``c_fine`` extrapolates
    from (h2, h3), ``c_coarse`` from (h1, h2). Their difference estimates the error of the
    coarse extrapolation, which bounds that of the fine one. Returns
    ``(c_fine, c_fine - c_coarse)``, both to be added to ``res_1``.
    """
    c_coarse = (res_2 - res_1) * q1**2 / (q1**2 - 1.0)
    c_fine = (res_3 - res_1) + (res_3 - res_2) / (q2**2 - 1.0)
    return c_fine, c_fine - c_coarse
