"""Measured drives: a recorded motor trajectory as the fewest constant-velocity segments.

An instrument records where its motor (piezo) was at each sample. The solver's drive is a
schedule of constant-velocity segments (``ehdjax.Schedule``), whose velocity steps are
integrator step ends, never smeared. A recorded trajectory becomes such a schedule by the
Ramer-Douglas-Peucker simplification of the polyline (t, travel), which finds where the
velocity changes (an AFM's approach, dwell and retract ramps, a stop), then a
least-squares fit of the travel at those breakpoints (a continuous piecewise-linear fit,
which averages the record's noise instead of keeping single noisy samples as vertices).
The simplification's tolerance follows the record's own noise (six times it, estimated
from second differences, so that a Gaussian excursion never adds a vertex) and is at least
0.1 nm. numpy only.
"""

from __future__ import annotations

import math

import numpy as np

# Below this the simplification never goes (m): far under any gap the model resolves.
_MIN_TOLERANCE_M = 1e-10


def record_noise(travel_m: np.ndarray) -> float:
    """White noise of a recorded trajectory (m), from its second differences (a ramp's
    are zero): the median absolute value scaled to a Gaussian sigma, / sqrt(6)."""
    if travel_m.size < 3:
        return 0.0
    d2 = np.diff(travel_m, 2)
    return float(np.median(np.abs(d2)) / 0.6744897501960817 / math.sqrt(6.0))


def simplify(t_s: np.ndarray, travel_m: np.ndarray, tolerance_m: float | None = None):
    """The recorded drive as a schedule: ``(pairs, deviation_m)``.

    Args:
        t_s: sample times (s), strictly increasing, the first >= 0.
        travel_m: the motor's travel toward the surface at each (m); the motor is at rest
            at travel 0 before the first sample (a first sample after t = 0 gets a hold
            from 0 to it, and its travel is taken as the start).
        tolerance_m: the simplification's tolerance (m): the largest distance of a
            sample from the polyline through the kept vertices; None: 6x the record's
            noise, at least 0.1 nm.

    Returns ((duration s, velocity m/s) pairs, the largest deviation (m) of a sample from
    the schedule's travel).
    """
    t = np.asarray(t_s, dtype=np.float64)
    x = np.asarray(travel_m, dtype=np.float64)
    x = x - x[0]
    if tolerance_m is None:
        tolerance_m = max(_MIN_TOLERANCE_M, 6.0 * record_noise(x))
    keep = _douglas_peucker(t, x, tolerance_m)
    tv = t[keep]
    xv = _fit_knots(t, x, tv)
    xv = xv - xv[0]  # the motor starts at travel 0
    pairs = [(float(b - a), float((xb - xa) / (b - a)))
             for a, b, xa, xb in zip(tv[:-1], tv[1:], xv[:-1], xv[1:])]
    if t[0] > 0:
        pairs.insert(0, (float(t[0]), 0.0))
    deviation = float(np.max(np.abs(np.interp(t, tv, xv) - x)))
    return pairs, deviation


def _fit_knots(t: np.ndarray, x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Least-squares travel at ``knots`` of the continuous piecewise-linear fit to (t, x)
    (hat-function basis)."""
    j = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    lam = (t - knots[j]) / (knots[j + 1] - knots[j])
    basis = np.zeros((t.size, knots.size))
    rows = np.arange(t.size)
    basis[rows, j] = 1.0 - lam
    basis[rows, j + 1] += lam
    return np.linalg.lstsq(basis, x, rcond=None)[0]


def _douglas_peucker(t: np.ndarray, x: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the vertices kept (first and last always), iteratively (no recursion
    depth limit on long records)."""
    keep = np.zeros(t.size, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, t.size - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        inner = slice(a + 1, b)
        chord = x[a] + (x[b] - x[a]) * (t[inner] - t[a]) / (t[b] - t[a])
        offsets = np.abs(x[inner] - chord)
        k = int(np.argmax(offsets))
        if offsets[k] > tolerance:
            m = a + 1 + k
            keep[m] = True
            stack += [(a, m), (m, b)]
    return np.flatnonzero(keep)
