"""Predicting measured points: the solver's h(r, t) at each measured (t, r).

The gap is ``h = x0(t) + r^2/(2R) + w(r, t)``: the parabola is exact, so only the film
deflection w, which varies on the scale of the pressure footprint, is interpolated
(linearly in r between grid nodes). Save times are the distinct measured times, so no
interpolation in time is needed.
"""

from __future__ import annotations


def gap_at_points(sol, radius, time_index, r_points, xp=None):
    """Model gap at measured points, shape (P,), in m.

    Args:
        sol: a ``Solution`` saved at the distinct measured times.
        radius: sphere radius R in m (traced or float).
        time_index: (P,) integer index into ``sol.ts`` of each point's time.
        r_points: (P,) radial positions in m (within the grid's r_max).
        xp: the array module: ``jax.numpy`` (the default, traced) or numpy (host).
    """
    if xp is None:
        import jax.numpy as xp
    return sol.x0[time_index] + r_points**2 / (2.0 * radius) + _deflection(
        sol, time_index, r_points, xp)


def gap_at_squared(sol, radius, time_index, r2_points, xp=None):
    """``gap_at_points`` at squared radii ``r2_points`` (P,) m^2 (for r = |(x, y) - apex|
    formed from an apex the fit moves): the parabola exact in r^2, w linear in r, the same
    numbers as ``gap_at_points`` (sqrt(r^2) is r exactly). Differentiable everywhere:
    sqrt is taken only of positive squares (the double-where, so the branch not taken
    gives no NaN tangent), and at r = 0 itself the derivative of r is 0, the symmetric
    one (that of a central difference)."""
    if xp is None:
        import jax.numpy as xp
    positive = r2_points > 0
    r_points = xp.where(positive, xp.sqrt(xp.where(positive, r2_points, 1.0)), 0.0)
    return sol.x0[time_index] + r2_points / (2.0 * radius) + _deflection(
        sol, time_index, r_points, xp)


def _deflection(sol, time_index, r_points, xp):
    """The film's deflection w at each point, linear in r between grid nodes."""
    r_nodes = sol.r
    j = xp.clip(xp.searchsorted(r_nodes, r_points, side="right") - 1, 0, r_nodes.shape[0] - 2)
    lam = (r_points - r_nodes[j]) / (r_nodes[j + 1] - r_nodes[j])
    return (1.0 - lam) * sol.w[time_index, j] + lam * sol.w[time_index, j + 1]
