"""Where the recorded distance starts: the offset of D from the rigid far field of G''
(numpy only).

A dynamic SFA or FM-AFM records the mean distance D up to an unknown offset (the
hydrodynamic origin is not where the instrument put its zero). Far from the film, where
the wall is as good as rigid, Reynolds' law gives

    G''(omega, D_true) = 6 pi eta R^2 omega / D_true,   D_true = D_recorded - delta,

so ``6 pi eta R^2 omega / G''`` plotted against D_recorded is a line of slope 1 whose
intercept on the D axis is delta. ``estimate_distance_offset`` reads delta off the points
where that holds, as experimentalists do from their 1/G'' plots, with the slope known
(eta and R given) so that each far-field point is one estimate of delta.
"""

from __future__ import annotations

import math

import numpy as np

#: Far field: points whose |G'| / G'' is below this.
FAR_FIELD_RATIO = 0.1
#: Fewest far-field points an offset is read from.
MIN_FAR_FIELD_POINTS = 3
# Robust scores beyond this many robust sigmas are outliers (as in fitting's model-free
# noise estimate).
_TRIM = 3.5


def estimate_distance_offset(f_Hz, D_m, G, viscosity_Pa_s: float, radius_m: float, *,
                             max_ratio: float = FAR_FIELD_RATIO,
                             min_points: int = MIN_FAR_FIELD_POINTS) -> float:
    """The offset delta (m) of the recorded distance: true mean gap = ``D_m - delta``.

    Args:
        f_Hz: (K,) frequency of each point in Hz (omega = 2 pi f).
        D_m: (K,) recorded mean distance of each point in m.
        G: (K,) complex G* = G' + i G'' in N/m (``ehdjax.response``'s convention,
            G'' > 0 dissipative).
        viscosity_Pa_s: the liquid's viscosity eta in Pa s.
        radius_m: the sphere's radius R in m.
        max_ratio: the far field is the points with ``|G'| / G'' < max_ratio``.
        min_points: fewest far-field points to read delta from.

    Returns:
        delta in m (positive: the recorded distance is larger than the true gap).

    Raises:
        ValueError: inputs of different lengths, not finite, non-positive f, D, eta or
            R, a real-valued G (G' is needed to find the far field), or fewer than
            ``min_points`` far-field points. Too few far-field points is an error, not
            a silent 0.0: no offset is not the same as an unknown one, and the message
            says how close to the far field the data came (the smallest |G'|/G'') so
            that the caller can measure farther out or loosen ``max_ratio`` knowingly.

    Method. Each far-field point k gives ``delta_k = D_k - y_k``, ``y_k = 6 pi eta R^2
    omega_k / G''_k`` (its true gap). They are combined by the weighted mean with weights
    ``1 / y_k^2``: for noise proportional to |G*| (a fixed fraction s of the signal, which
    is ~G'' in the far field) ``sd(delta_k) = s y_k``, so these are the inverse-variance
    (least-squares) weights of the line of known slope; for noise of constant size the
    best weights fall faster still (1/y^4), so 1/y^2 stays unbiased and is between the
    two. A plain median would waste the close points' precision (its scatter is
    dominated by the far, noisy ones), while least squares alone is ruined by one bad
    point; so the mean is made robust: the scores ``(delta_k - delta) / y_k`` get a scale
    from their median absolute deviation, points beyond 3.5 of it are dropped, and the
    weighted mean is taken again over the rest (twice). The result always lies between
    the smallest and the largest ``delta_k`` kept.

    Accuracy. The rigid law is the far field's leading term, not exact. For an elastic
    film G'' falls below the rigid law by a relative amount second order in the
    compliance, ``1.14 rho^2`` for a half-space (rho = G'/G''; 1.135 measured with
    ``ehdjax.response`` on 1601 nodes for rho = 0.004-0.06), so each ``delta_k`` is low by
    ``~ 1.14 rho_k^2 D_k``; for a viscoelastic film (loss angle phi, ``tan phi = omega
    tau`` for Kelvin-Voigt) the shortfall is first order, ``~ rho tan phi``, and
    ``delta_k`` is low by ``~ rho_k tan phi D_k``. In the far field of a half-space ``rho = 0.1735 (D_c / D)^(3/2)`` (D_c = 8 R
    (eta omega / E*)^(2/3)), so the bias is largest at the closest far-field points: at
    max_ratio = 0.1 (D = 1.44 D_c) up to 1.6 % of D_c per point for an elastic film,
    0.14 tan phi D_c for a viscous one; the weighted mean sits below that. Lower
    ``max_ratio`` (or measure farther out) when that is not small against the offset
    sought: at 0.05 the bounds are 0.66 % and 0.11 tan phi of D_c (the viscous one falls
    only as max_ratio^(1/3)). Noise s (relative) adds a bias ``~ s^2 D`` through 1/G'' (1e-4 D at
    1 %) and a scatter ``~ s / sqrt(sum 1/y_k^2)``.
    """
    f, d, g = _checked_inputs(f_Hz, D_m, G, viscosity_Pa_s, radius_m, max_ratio)
    min_points = max(int(min_points), 1)
    far = _far_field(g, max_ratio, min_points)
    omega = 2.0 * math.pi * f[far]
    y = 6.0 * math.pi * viscosity_Pa_s * radius_m**2 * omega / g.imag[far]
    return _robust_offset(d[far] - y, y, min_points)


def _checked_inputs(f_Hz, D_m, G, viscosity_Pa_s: float, radius_m: float,
                    max_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points as flat float64 f (Hz), D (m) and complex128 G (N/m), all checked."""
    f, d, g = (np.asarray(a).ravel() for a in (f_Hz, D_m, G))
    if not f.size == d.size == g.size:
        raise ValueError(f"f_Hz, D_m and G must have the same length, got {f.size}, "
                         f"{d.size}, {g.size}")
    if not np.iscomplexobj(g):
        raise ValueError("G must be complex, G' + i G'' (G' finds the far field)")
    f, d = f.astype(np.float64), d.astype(np.float64)
    g = g.astype(np.complex128)
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(d)) and np.all(np.isfinite(g))):
        raise ValueError("f_Hz, D_m and G must be finite")
    if np.any(f <= 0) or np.any(d <= 0):
        raise ValueError("f_Hz and D_m must be positive")
    for name, value in (("viscosity_Pa_s", viscosity_Pa_s), ("radius_m", radius_m)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    if not max_ratio > 0:
        raise ValueError(f"max_ratio must be positive, got {max_ratio!r}")
    return f, d, g


def _far_field(g: np.ndarray, max_ratio: float, min_points: int) -> np.ndarray:
    """(K,) bool: the points with |G'| / G'' < max_ratio; fewer than min_points raise."""
    g_real, g_imag = g.real, g.imag
    positive = g_imag > 0
    ratio = np.full(g.size, np.inf)
    ratio[positive] = np.abs(g_real[positive]) / g_imag[positive]
    far = ratio < max_ratio
    n_far = int(np.count_nonzero(far))
    if n_far < min_points:
        closest = float(np.min(ratio)) if np.any(positive) else math.inf
        raise ValueError(
            f"too few far-field points to estimate the distance offset: {n_far} with "
            f"|G'|/G'' < {max_ratio:g} (at least {min_points} needed; the smallest "
            f"|G'|/G'' in the data is {closest:.3g}); measure farther from the film or "
            "raise max_ratio, which biases delta low by about max_ratio^2 D (elastic) "
            "or max_ratio tan(loss angle) D (viscoelastic film)")
    return far


def _robust_offset(estimates: np.ndarray, y: np.ndarray, min_points: int) -> float:
    """delta (m): the 1/y^2-weighted mean of the estimates, outliers trimmed (twice)."""
    weights = 1.0 / y**2
    keep = np.ones(estimates.size, dtype=bool)
    delta = _weighted_mean(estimates, weights, keep)
    for _ in range(2):
        scores = (estimates - delta) / y
        centre = np.median(scores)
        scale = np.median(np.abs(scores - centre)) / 0.6744897501960817
        if not scale > 0:
            break
        inside = np.abs(scores - centre) < _TRIM * scale
        if np.count_nonzero(inside) < min_points or np.array_equal(inside, keep):
            break
        keep = inside
        delta = _weighted_mean(estimates, weights, keep)
    return float(delta)


def _weighted_mean(values, weights, keep) -> float:
    """The mean of ``values[keep]`` with weights ``weights[keep]``."""
    return float(np.sum(weights[keep] * values[keep]) / np.sum(weights[keep]))
