"""Reynolds' rigid sphere on the spring, in numpy: the stiff-film limit every run tends to.

``F = 6 pi eta R^2 (-dx0/dt) / x0`` with the spring ``F = k (x0 - h00 + d(t))``, d the
motor's travel toward the film: the spring's deflection delta = F/k obeys
``delta' = v - (k/c) x0 delta``, c = 6 pi eta R^2, ``x0 = h00 - d + delta``. Each step
solves it exactly for the coefficient held at its midpoint value (second order, stable
at any stiffness), on steps of at most 1/4000 of the run. No solver program and no scipy: the
fit's plots draw it, and the data reader uses it to start a force curve's cut.
"""

from __future__ import annotations

import math

import numpy as np


def drive_at(segments, t) -> tuple[np.ndarray, np.ndarray]:
    """The drive's travel (m, approach positive) and velocity (m/s) at times ``t`` (s),
    shape of ``t``; ``segments`` = (durations (S,) s, velocities (S,) m/s), holding after
        the last. A time on a segment's end takes the velocity of the segment it ends (t = 0:
    the first segment's, the motor moving over the first sample's interval)."""
    durations, velocities = (np.asarray(x, dtype=np.float64) for x in segments)
    t = np.asarray(t, dtype=np.float64)
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    travel = np.sum(velocities * np.clip(t[..., None] - starts, 0.0, durations), axis=-1)
    seg = np.searchsorted(np.cumsum(durations), t, side="left")
    velocity = np.where(seg < velocities.size,
                        velocities[np.minimum(seg, velocities.size - 1)], 0.0)
    return travel, velocity


def rigid_gap(viscosity: float, radius: float, stiffness: float, segments, initial_gap: float,
              times) -> np.ndarray:
    """The rigid sphere's gap x0 (m) at ``times`` (s, increasing, >= 0), from rest at
    ``initial_gap`` (m) at t = 0. ``segments``: (durations (S,) s, velocities (S,) m/s);
    viscosity Pa s, radius m, stiffness N/m."""
    gaps, _ = _rigid(viscosity, radius, stiffness, segments, np.asarray([initial_gap]), times)
    return gaps[0]


def rigid_forces(viscosity: float, radius: float, stiffness: float, segments, initial_gaps,
                 times) -> np.ndarray:
    """(C, T) the rigid sphere's force (N, repulsive positive) for the C ``initial_gaps``
    (m) at the T ``times``: k times the spring's deflection, integrated as such (not
    the difference of two gaps, which loses the force of a soft spring to round-off)."""
    _, deflection = _rigid(viscosity, radius, stiffness, segments, initial_gaps, times)
    return stiffness * deflection


def _rigid(viscosity, radius, stiffness, segments, initial_gaps, times):
    """(gaps, deflections) (C, T) m. The deflection delta = F/k obeys
    ``delta' = v - a delta`` with ``a = (k/c) x0``, ``x0 = h00 - d + delta``: each step
    solves it exactly for ``a`` frozen at its midpoint value (predicted with ``a`` at the
    step's start: second order, stable at any stiffness)."""
    rate = stiffness / (6.0 * np.pi * viscosity * radius**2)
    durations, velocities = (np.asarray(x, dtype=float) for x in segments)
    times = np.asarray(times, dtype=float)
    h00 = np.asarray(initial_gaps, dtype=float).ravel()
    # Steps end at the requested times and at the velocity's jumps: none straddles one.
    ends = np.cumsum(durations)
    knots = np.unique(np.concatenate([[0.0], times, ends[ends < times[-1]]]))
    h_max = max(float(times[-1]), 1e-300) / 4000.0
    travel_at_knots, _ = drive_at(segments, knots)
    delta, t = np.zeros_like(h00), 0.0
    out = {0.0: (h00.copy(), delta.copy())}

    def advance(delta, a, v, h):
        ah = a * h
        small = np.abs(ah) < 1e-12
        decay = np.exp(-np.minimum(ah, 700.0))
        grow = np.where(small, h, -np.expm1(-ah) / np.where(small, 1.0, a))
        return delta * decay + v * grow

    for j, b in enumerate(knots[1:]):
        n = max(1, int(math.ceil((b - t) / h_max)))
        h = (b - t) / n
        # One velocity between knots (they include the segment ends).
        start = travel_at_knots[j]
        seg = int(np.searchsorted(ends, 0.5 * (t + b)))
        v = float(velocities[seg]) if seg < len(velocities) else 0.0
        for i in range(n):
            d_mid = start + v * (i + 0.5) * h
            gap0 = np.maximum(h00 - (start + v * i * h) + delta, 0.0)
            half = advance(delta, rate * gap0, v, 0.5 * h)
            a_mid = rate * np.maximum(h00 - d_mid + half, 0.0)
            delta = advance(delta, a_mid, v, h)
        t = b
        # Driven past contact, x0 is held at 1e-100 m (touching, to any purpose).
        out[b] = (np.maximum(h00 - travel_at_knots[j + 1] + delta, 1e-100), delta.copy())
    gaps = np.stack([out[x][0] for x in times], axis=1)
    deflections = np.stack([out[x][1] for x in times], axis=1)
    return gaps, deflections
