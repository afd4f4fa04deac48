"""Estimates that start a fit from the data alone (numpy only): the apex of profiles
recorded in an instrument's frame, a run's undeformed gap h00 from its earliest profile, from a force curve through Reynolds' rigid law, or from
an AFM approach whose baseline is unknown.

They raise ``ValueError`` saying what is missing; the experiment reader adds the file.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from .reynolds import drive_at, rigid_forces

# Points whose time stamps differ by less than this belong to the same frame.
_SAME_FRAME_S = 1e-9


def estimate_initial_gap(t_s: Any, r_m: Any, h_m: Any, radius_m: float) -> float:
    """Undeformed central gap at rest (m), estimated from the earliest profile.

    Takes the points at the earliest time stamp (within 1e-9 s of ``min(t_s)``), where
    the film is still undeformed, and returns the least-squares ``h00`` of
    ``h = h00 + r**2 / (2 R)``, i.e. the mean of ``h - r**2/(2 R)``. Inputs in SI:
    ``t_s`` (s), ``r_m`` (m), ``h_m`` (m), ``radius_m`` (m).
    """
    t, r, h = (np.asarray(a, dtype=np.float64).ravel() for a in (t_s, r_m, h_m))
    if not t.size == r.size == h.size:
        raise ValueError(
            f"t_s, r_m and h_m must have the same length, got {t.size}, {r.size}, {h.size}"
        )
    if t.size == 0:
        raise ValueError("cannot estimate the initial gap from no points")
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise ValueError(f"radius_m must be a positive number, got {radius_m!r}")
    first = t <= np.min(t) + _SAME_FRAME_S
    return float(np.mean(h[first] - r[first] ** 2 / (2.0 * radius_m)))


def estimate_apex(t_s: Any, x_m: Any, h_m: Any, y_m: Any = None,
                  frame: str = "the earliest frame") -> tuple[float, float]:
    """The apex (x_c, y_c) in m of profiles in an instrument's frame, from the earliest
    frame (within 1e-9 s of ``min(t_s)``), where the gap is still the sphere's parabola.
    (Given one frame's points alone, that frame's apex: ``apex = "per_frame"``; ``frame``
    names it in messages.)

    A line (``y_m`` None): the least-squares symmetric parabola ``h = a + b (x - x_c)^2``,
    linear in (1, x, x^2) as ``A + B x + C x^2``, so ``b = C`` and ``x_c = -B / (2 C)``;
    y_c is 0. An image: the paraboloid of one curvature ``h = a + b ((x - x_c)^2 +
    (y - y_c)^2)``, linear in (1, x, y, x^2 + y^2). Raises ``ValueError`` when the frame
    holds too few points, does not curve upward (b <= 0: no minimum), or puts the apex
    outside its own points (one side of the apex only).
    """
    t, x, h = (np.asarray(a, dtype=np.float64).ravel() for a in (t_s, x_m, h_m))
    first = t <= np.min(t) + _SAME_FRAME_S
    x, h = x[first], h[first]
    # Centred and scaled columns, for the conditioning of the normal equations.
    x0, scale = float(np.mean(x)), float(np.max(np.abs(x - np.mean(x)))) or 1.0
    u = (x - x0) / scale
    columns = [np.ones_like(u), u]
    if y_m is not None:
        y = np.asarray(y_m, dtype=np.float64).ravel()[first]
        y0 = float(np.mean(y))
        v = (y - y0) / scale
        columns += [v, u * u + v * v]
    else:
        columns.append(u * u)
    design = np.stack(columns, axis=1)
    if h.size < design.shape[1] + 1:
        raise ValueError(f"{frame} (t_s = {float(np.min(t)):g}) holds "
                         f"{h.size} points: too few to place the apex")
    coef = np.linalg.lstsq(design, h, rcond=None)[0]
    curvature = float(coef[-1])
    if not curvature > 0:
        raise ValueError(f"{frame} (t_s = {float(np.min(t)):g}) does not bracket "
                         "a minimum (its least-squares parabola curves downward or not at "
                         "all), so its apex cannot be placed")
    x_c = x0 - scale * float(coef[1]) / (2.0 * curvature)
    y_c = 0.0 if y_m is None else y0 - scale * float(coef[2]) / (2.0 * curvature)
    inside = np.min(x) <= x_c <= np.max(x)
    if y_m is not None:
        inside = inside and np.min(y) <= y_c <= np.max(y)
    if not inside:
        where = f"x = {x_c * 1e6:.4g} um" + ("" if y_m is None else f", y = {y_c * 1e6:.4g} um")
        raise ValueError(f"{frame} (t_s = {float(np.min(t)):g}) puts the apex at "
                         f"{where}, outside its own points: both sides of the apex must be "
                         "measured")
    return x_c, y_c


def gap_from_force(t_s: np.ndarray, f_n: np.ndarray, velocity: float, viscosity: float,
                   radius_m: float, stiffness: float | None) -> float:
    """A starting h00 (m) from a force curve: Reynolds' rigid law ``F (h00 - V t + F/k)
    = 6 pi eta R^2 V`` fitted (least squares in h00) to the points of the first
    approach still far from contact (below a third of the largest force). The fit frees
    h00; this is only where it starts."""
    if not velocity > 0 or not viscosity > 0:
        raise ValueError("cannot estimate the initial gap from a force curve whose motor "
                         "does not start by approaching")
    far = (f_n > 0) & (f_n <= np.max(f_n) / 3.0)
    if np.count_nonzero(far) < 3:
        raise ValueError("too few positive forces to estimate the initial gap from")
    f, t = f_n[far], t_s[far]
    c = 6.0 * np.pi * viscosity * radius_m**2 * velocity
    compliance = 0.0 if stiffness is None else 1.0 / stiffness
    gap = float(np.sum(f * (c + (velocity * t - f * compliance) * f)) / np.sum(f * f))
    if not gap > 0:
        raise ValueError(f"the initial gap estimated from the force ({gap * 1e9:.3g} nm) is "
                         "not positive")
    return gap


class ApproachEstimate(NamedTuple):
    """What an approach curve tells before any fit (``gap_from_approach``)."""

    initial_gap_m: float  # h00, the rigid sphere's best start
    explained: int  # leading samples the rigid sphere and the baseline describe
    baseline_N: np.ndarray  # (Q,) the baseline fitted with it, at every sample given


# Candidate starting gaps per decade of the scan, and its range (m).
_PER_DECADE = 25
_LOWEST_GAP_M = 10e-9
_LEVELS = 3


def gap_from_approach(t_s, f_n, segments, baseline, viscosity: float, radius_m: float,
                      stiffness: float) -> ApproachEstimate:
    """A starting h00 from an AFM approach whose baseline is unknown.

    Reynolds' rigid sphere on the spring (``rigid_forces``) from each of a log-spaced scan
    of h00 (10 nm to 20x the travel, at least 20 um), with the linear ``baseline``
    columns ((Q, k) at the samples ``t_s``: an offset, a slope with travel) projected out
    exactly; for each, the longest run of leading approach samples whose chi^2 stays
    within what the noise allows. A film's deformation and contact only ever end that
    run early, and a wrong h00 ends it earlier (too small: the force rises too soon; too
    large: it rises too late), so no flat far field, no particular shape and no window
    fixed in advance is needed: the h00 that explains the most samples wins (ties: the
    least chi^2), then scanned again twice around it, 8x finer each time. The noise is the record's own, from
    third differences of the force.

    ``t_s`` (s, from the drive's start), ``f_n`` (N), ``segments`` = (durations s,
    velocities m/s). The fit frees h00; this is only where it starts.
    """
    t, f = np.asarray(t_s, dtype=np.float64), np.asarray(f_n, dtype=np.float64)
    a_all = np.asarray(baseline, dtype=np.float64).reshape(t.size, -1)
    travel, velocity = drive_at(segments, t)
    if not np.any(velocity > 0) or not viscosity > 0:
        raise ValueError("cannot estimate the initial gap from a force curve whose motor "
                         "does not approach")
    turn = int(np.argmax(travel)) + 1  # the approach: up to the largest travel
    n = max(turn, min(8, t.size))
    t_a, f_a, x_a, a = t[:n], f[:n], travel[:n], a_all[:n]
    noise = _force_noise(f_a)
    top = max(20e-6, 20.0 * float(np.max(x_a)))
    k = a.shape[1]
    m = np.arange(1, n + 1) - k  # degrees of freedom of each prefix
    allowed = np.maximum(m, 0) + 4.0 * np.sqrt(2.0 * np.maximum(m, 1)) + 10.0
    low, high, per_decade = _LOWEST_GAP_M, top, _PER_DECADE
    for _ in range(_LEVELS):  # the scan, then twice around its best, 8x finer each time
        count = int(math.ceil(per_decade * math.log10(high / low))) + 1
        h00 = np.geomspace(low, high, count)
        chi2 = _prefix_chi2(h00, t_a, f_a, a, segments, viscosity, radius_m, stiffness)
        bad = chi2 / noise**2 > allowed
        bad[:, :k + 1] = False
        explained = np.where(bad.any(axis=1), np.argmax(bad, axis=1), n)
        best_n = int(np.max(explained))
        tied = np.flatnonzero(explained == best_n)
        i = int(tied[np.argmin(chi2[tied, best_n - 1])])
        step = math.log(h00[1] / h00[0]) if count > 1 else 0.0
        low, high = h00[i] * math.exp(-2 * step), h00[i] * math.exp(2 * step)
        per_decade *= 8
    gap = float(h00[i])
    model = rigid_forces(viscosity, radius_m, stiffness, segments, np.asarray([gap]), t_a)[0]
    window = slice(0, best_n)
    coef = np.linalg.lstsq(a[window], (f_a - model)[window], rcond=None)[0] if k else []
    return ApproachEstimate(gap, best_n, a_all @ np.asarray(coef) if k else
                            np.zeros(t.size))


def _force_noise(f: np.ndarray) -> float:
    """White noise of a force record (N) from its third differences (a smooth curve's
    are small): the median absolute value scaled to a Gaussian sigma, / sqrt(20); at
    least 1e-6 of the force's range (noise-free data)."""
    spread = float(np.max(f) - np.min(f)) if f.size else 0.0
    floor = max(1e-6 * spread, 1e-18)
    if f.size < 8:
        return floor
    d3 = np.diff(f, 3)
    return max(float(np.median(np.abs(d3))) / 0.6744897501960817 / math.sqrt(20.0), floor)


def _prefix_chi2(h00, t, f, a, segments, viscosity, radius, stiffness):
    """(C, n) chi^2 (N^2) of the first 1..n samples against the rigid sphere from each
    h00, after the least-squares baseline (columns ``a``) of those samples."""
    e = f[None, :] - rigid_forces(viscosity, radius, stiffness, segments, h00, t)
    k = a.shape[1]
    if k == 0:
        return np.cumsum(e * e, axis=1)
    e = e - np.median(f)  # smaller sums to cancel (the baseline's columns take it back)
    s = np.cumsum(e * e, axis=1)
    scale = np.maximum(np.max(np.abs(a), axis=0), 1e-300)
    a = a / scale
    gram = np.cumsum(a[:, :, None] * a[:, None, :], axis=0)  # (n, k, k)
    gram = gram + 1e-12 * np.eye(k) * np.trace(gram, axis1=1, axis2=2)[:, None, None]
    b = np.cumsum(e[:, :, None] * a[None, :, :], axis=1)  # (C, n, k)
    coef = np.linalg.solve(gram[None], b[..., None])[..., 0]
    return np.maximum(s - np.sum(b * coef, axis=-1), 0.0)
