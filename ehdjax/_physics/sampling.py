"""Predicting measured points: the solver's h(r, t) at each measured (t, r).

The gap is ``h = x0(t) + r^2/(2R) + w(r, t)``: the parabola is exact, so only the film
deflection w, which varies on the scale of the pressure footprint, is interpolated
(linearly in r between grid nodes, and in r^2 on the first cell, where w is even in r:
so the gap is a smooth function of r^2, and of an apex position the fit moves, down to
r = 0, where sqrt is not differentiable). Save times are the distinct measured times, so
no interpolation in time is needed.
"""

from __future__ import annotations

import numpy as np


def save_times_for(t_s: np.ndarray):
    """Distinct measured times (sorted) and, per point, the index of its time."""
    times, index = np.unique(np.asarray(t_s, dtype=np.float64), return_inverse=True)
    return times, index


def gap_at_points(sol, radius, time_index, r_points, xp=None):
    """Model gap at measured points, shape (P,), in m.

    Args:
        sol: a ``Solution`` saved at the distinct measured times.
        radius: sphere radius R in m (traced or float).
        time_index: (P,) integer index into ``sol.ts`` of each point's time.
        r_points: (P,) radial positions in m (within the grid's r_max).
        xp: the array module: ``jax.numpy`` (the default, traced) or numpy (host).
    """
    return gap_at_squared(sol, radius, time_index, r_points * r_points, xp)


def gap_at_squared(sol, radius, time_index, r2_points, xp=None):
    """``gap_at_points`` at squared radii ``r2_points`` (P,) m^2: differentiable
    everywhere, r = 0 included (r is taken only where it is positive, and the first
    cell is interpolated in r^2, so no derivative of sqrt at 0 is ever formed)."""
    if xp is None:
        import jax.numpy as xp
    r_nodes = sol.r
    r2_nodes = r_nodes * r_nodes
    j = xp.clip(xp.searchsorted(r2_nodes, r2_points, side="right") - 1, 0,
                r_nodes.shape[0] - 2)
    first = j == 0
    # sqrt only of positive squares (the double-where: no NaN tangent from the branch
    # not taken).
    r = xp.sqrt(xp.where(first, 1.0, r2_points))
    lam = xp.where(first, (r2_points - r2_nodes[0]) / (r2_nodes[1] - r2_nodes[0]),
                   (r - r_nodes[j]) / (r_nodes[j + 1] - r_nodes[j]))
    w = (1.0 - lam) * sol.w[time_index, j] + lam * sol.w[time_index, j + 1]
    return sol.x0[time_index] + r2_points / (2.0 * radius) + w
