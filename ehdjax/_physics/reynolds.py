"""Reynolds' rigid sphere on the spring, in numpy: the stiff-film limit every run tends to.

``F = 6 pi eta R^2 (-dx0/dt) / x0`` with the spring ``F = k (x0 - h00 + d(t))``, d the
motor's travel toward the film, is a Bernoulli equation: u = 1/x0 obeys the linear
``u' = -a(t) u + k/c`` with ``a = (k/c) (h00 - d(t))`` and c = 6 pi eta R^2. Each step
solves it exactly for ``a`` held at its midpoint value (second order, stable at any
stiffness), on steps of at most 1/4000 of the run. No solver program and no scipy: the
fit's plots draw it, and the data reader uses it to start a force curve's cut.
"""

from __future__ import annotations

import math

import numpy as np


def motor_travel(durations, velocities, t) -> float:
    """The motor's travel (m, approach positive) at time t (s) of a segment program:
    ``durations`` (S,) s, ``velocities`` (S,) m/s; after the last segment it holds."""
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    return float(np.sum(velocities * np.clip(t - starts, 0.0, durations)))


def rigid_gap(viscosity: float, radius: float, stiffness: float, segments, initial_gap: float,
              times) -> np.ndarray:
    """The rigid sphere's gap x0 (m) at ``times`` (s, increasing, >= 0), from rest at
    ``initial_gap`` (m) at t = 0. ``segments``: (durations (S,) s, velocities (S,) m/s);
    viscosity Pa s, radius m, stiffness N/m."""
    rate = stiffness / (6.0 * np.pi * viscosity * radius**2)
    durations, velocities = (np.asarray(x, dtype=float) for x in segments)
    times = np.asarray(times, dtype=float)
    # Steps end at the requested times and at the velocity's jumps: none straddles one.
    ends = np.cumsum(durations)
    knots = np.unique(np.concatenate([[0.0], times, ends[ends < times[-1]]]))
    h_max = max(float(times[-1]), 1e-300) / 4000.0
    u, t, out = 1.0 / initial_gap, 0.0, {0.0: initial_gap}
    for b in knots[1:]:
        n = max(1, int(math.ceil((b - t) / h_max)))
        h = (b - t) / n
        # One velocity between knots (they include the segment ends).
        start = motor_travel(durations, velocities, t)
        seg = int(np.searchsorted(ends, 0.5 * (t + b)))
        v = float(velocities[seg]) if seg < len(velocities) else 0.0
        t_knot = t
        for _ in range(n):
            a = rate * (initial_gap - start - v * (t + 0.5 * h - t_knot))
            ah = a * h
            grow = h if abs(ah) < 1e-12 else -math.expm1(-ah) / a
            # Driven past contact, 1/x0 grows exponentially: held at x0 = 1e-100 m
            # (touching, to any purpose) instead of overflowing.
            u = min(u * math.exp(min(-ah, 700.0)) + rate * grow, 1e100)
            t += h
        t = b
        out[b] = 1.0 / u
    return np.asarray([out[x] for x in times])
