"""The paper's observables, computed in numpy from a ``Solution`` (SI units throughout).

Every function takes a ``Solution`` (or any object with the same array attributes:
``ts`` (T,), ``r`` (N,), ``h``/``p``/``w`` (T, N), ``x0``/``force`` (T,), ``valid`` (T,))
of ONE run (no batch axis). Rows with ``valid == False`` (save times after an early stop,
filled with NaN by the solver) are ignored: per-time outputs hold NaN there, scalar
outputs are computed from the valid rows only. If ``valid`` is missing, a row is valid when
its gap profile is finite.

Observables (Wang, Dhong & Frechette; defined in ``docs/model.md``):

- ``central_gap``, ``minimum_gap``, ``rim_radius``: h(0, t), min_r h(r, t) and its radius
  r_b (the barrier rim of the dimple), with sub-grid accuracy;
- ``central_curvature`` and ``dimple_time``: d2h/dr2 at r = 0 and the first time it turns
  negative;
- ``long_time_gap``: h_inf, the central gap once |dh(0)/dt| < 1 % of V;
- ``cumulative_force`` and ``hertz_cumulative_force``: radial cumulative force F(<r)/F;
- ``force_vs_gap``: (central gap, force) pairs, to plot beside a rigid run's;
- ``rim_growth_prediction`` and ``rim_growth_slope``: r_b = sqrt(R V (t - t_d) / 2);
- ``peak_strain``: the film's peak strain (surface slope, and w/T for a layer).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "central_gap",
    "minimum_gap",
    "rim_radius",
    "central_curvature",
    "dimple_time",
    "long_time",
    "long_time_gap",
    "cumulative_force",
    "hertz_contact_radius",
    "hertz_cumulative_force",
    "force_vs_gap",
    "rim_growth_prediction",
    "rim_growth_slope",
    "peak_strain",
]


# --------------------------------------------------------------------------- helpers


def _ts(sol) -> np.ndarray:
    ts = np.asarray(sol.ts, dtype=np.float64)
    if ts.ndim != 1:
        raise ValueError(f"observables take one run: ts must be 1-D, got shape {ts.shape}")
    return ts


def _r(sol) -> np.ndarray:
    r = np.asarray(sol.r, dtype=np.float64)
    if r.ndim != 1:
        raise ValueError(f"observables take one run: r must be 1-D, got shape {r.shape}")
    return r


def _field(sol, name) -> np.ndarray:
    x = np.asarray(getattr(sol, name), dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"observables take one run: {name} must be (T, N), got {x.shape}")
    return x


def _valid(sol) -> np.ndarray:
    """Boolean mask (T,): rows the solver reached (and whose gap profile is finite)."""
    h = _field(sol, "h")
    finite = np.all(np.isfinite(h), axis=1)
    valid = getattr(sol, "valid", None)
    if valid is None:
        return finite
    valid = np.asarray(valid, dtype=bool)
    if valid.shape != finite.shape:
        raise ValueError(f"valid must have shape {finite.shape}, got {valid.shape}")
    return valid & finite


def _parabola_vertex(x0, x1, x2, y0, y1, y2):
    """Vertex (x*, y*) of the parabola through three points (vectorised, x0 < x1 < x2).

    Newton form ``y = y0 + d1 (x - x0) + a (x - x0)(x - x1)``. Where the parabola is not
    convex (a <= 0, e.g. equal values) the middle node is returned; x* is clipped to
    [x0, x2].
    """
    d1 = (y1 - y0) / (x1 - x0)
    d2 = (y2 - y1) / (x2 - x1)
    a = (d2 - d1) / (x2 - x0)
    convex = a > 0
    safe_a = np.where(convex, a, 1.0)
    xs = np.clip(0.5 * (x0 + x1) - d1 / (2.0 * safe_a), x0, x2)
    ys = y0 + d1 * (xs - x0) + safe_a * (xs - x0) * (xs - x1)
    return np.where(convex, xs, x1), np.where(convex, ys, y1)


def _minimum(sol):
    """(h_min, r_min), each (T,), NaN on invalid rows; see ``minimum_gap``."""
    r = _r(sol)
    h = _field(sol, "h")
    valid = _valid(sol)
    n_t, n = h.shape
    h_min = np.full(n_t, np.nan)
    r_min = np.full(n_t, np.nan)
    if not np.any(valid):
        return h_min, r_min
    hv = h[valid]
    j = np.argmin(hv, axis=1)
    rows = np.arange(hv.shape[0])
    # Defaults: the node itself (centre: r_b = 0; outer edge: no neighbour beyond).
    hm = hv[rows, j].copy()
    rm = r[j].copy()
    inner = (j > 0) & (j < n - 1)
    if np.any(inner):
        ji, ri = j[inner], rows[inner]
        xs, ys = _parabola_vertex(r[ji - 1], r[ji], r[ji + 1],
                                  hv[ri, ji - 1], hv[ri, ji], hv[ri, ji + 1])
        hm[inner] = np.minimum(ys, hv[ri, ji])
        rm[inner] = xs
    h_min[valid] = hm
    r_min[valid] = rm
    return h_min, r_min


# --------------------------------------------------------------------------- gaps


def central_gap(sol) -> np.ndarray:
    """Central gap h(0, t), shape (T,), m (NaN on invalid rows)."""
    h = _field(sol, "h")
    out = np.full(h.shape[0], np.nan)
    valid = _valid(sol)
    out[valid] = h[valid, 0]
    return out


def minimum_gap(sol) -> np.ndarray:
    """Minimum gap min_r h(r, t), shape (T,), m (NaN on invalid rows).

    Sub-grid: the vertex of the parabola through the discrete minimum node and its two
    neighbours (non-uniform spacing allowed). A minimum at the centre node is h(0, t)
    (h is even in r, so the mirrored parabola has its vertex at r = 0); a minimum at the
    outer node is that node's value.
    """
    return _minimum(sol)[0]


def rim_radius(sol) -> np.ndarray:
    """Radius of the minimum gap, r_b (the dimple's barrier rim), shape (T,), m.

    0 while the discrete minimum is at the centre node (no dimple, or a rim still inside
    the first cell); otherwise the abscissa of the parabola vertex through the minimum node
    and its two neighbours (see ``minimum_gap``). NaN on invalid rows.
    """
    return _minimum(sol)[1]


def central_curvature(sol, n_fit: int = 4) -> np.ndarray:
    """Central curvature d2h/dr2 at r = 0, shape (T,), 1/m (NaN on invalid rows).

    Least-squares fit ``h = c0 + c2 r^2`` over the first ``n_fit`` nodes (r = 0 included;
    default 4, about 9 um on the default grid of the paper scene), returning ``2 c2``. The
    even fit respects dh/dr = 0 at the centre; it is exact for a parabolic profile and its
    bias from the r^4 term is ``~ c4 r^2`` over the fitted nodes, far below the curvature
    scale 1/R once the dimple (tens of um wide) is resolved.
    """
    r = _r(sol)
    h = _field(sol, "h")
    if not 2 <= n_fit <= r.size:
        raise ValueError(f"n_fit must lie in [2, {r.size}], got {n_fit}")
    valid = _valid(sol)
    out = np.full(h.shape[0], np.nan)
    x = r[:n_fit] ** 2
    design = np.stack([np.ones_like(x), x], axis=1)  # (n_fit, 2)
    coef, *_ = np.linalg.lstsq(design, h[valid, :n_fit].T, rcond=None)  # (2, T_valid)
    out[valid] = 2.0 * coef[1]
    return out


def dimple_time(sol, n_fit: int = 4) -> float | None:
    """First time (s) the central curvature turns negative, or None if it never does.

    Linear interpolation of ``central_curvature(sol, n_fit)`` between the last save time
    with curvature >= 0 and the first with curvature < 0 (valid rows only). If the first
    valid row already has a negative curvature, its time is returned.
    """
    ts = _ts(sol)
    c = central_curvature(sol, n_fit)
    valid = np.isfinite(c)
    t, c = ts[valid], c[valid]
    neg = np.flatnonzero(c < 0)
    if neg.size == 0:
        return None
    k = int(neg[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * c[k - 1] / (c[k - 1] - c[k]))


def long_time(sol, velocity: float, fraction: float = 0.01):
    """(t_inf, h_inf): the first time (s) and central gap (m) with |dh(0)/dt| < fraction V.

    ``velocity`` is the drive velocity V (m/s). dh(0)/dt is taken by central differences
    over the valid save times (``np.gradient``: second order on non-uniform times,
    one-sided at the ends). The run starts from rest (dh/dt = 0 at t = 0), so the search
    starts at the save time of the fastest central approach; the crossing time and gap are
    interpolated linearly between the two save times around it. None if never reached.
    """
    ts = _ts(sol)
    hc = central_gap(sol)
    valid = np.isfinite(hc)
    t, hc = ts[valid], hc[valid]
    if t.size < 3:
        return None
    speed = np.abs(np.gradient(hc, t))
    threshold = fraction * abs(float(velocity))
    start = int(np.argmax(speed))
    below = np.flatnonzero(speed[start:] < threshold)
    if below.size == 0:
        return None
    k = start + int(below[0])
    if k == start:
        return float(t[k]), float(hc[k])
    s = (speed[k - 1] - threshold) / (speed[k - 1] - speed[k])
    return (float(t[k - 1] + s * (t[k] - t[k - 1])),
            float(hc[k - 1] + s * (hc[k] - hc[k - 1])))


def long_time_gap(sol, velocity: float, fraction: float = 0.01) -> float | None:
    """h_inf (m): the central gap once |dh(0)/dt| < 1 % of V; see ``long_time``."""
    point = long_time(sol, velocity, fraction)
    return None if point is None else point[1]


# --------------------------------------------------------------------------- forces


def cumulative_force(sol, i: int, normalise: str = "total") -> np.ndarray:
    """Radial cumulative force F(<r)/F at save index ``i``, shape (N,), dimensionless.

    F(<r) is the trapezoid rule on ``2 pi r p`` from 0 to each node. With
    ``normalise="total"`` (default) it is divided by ``sol.force[i]``, the total
    hydrodynamic force (which includes the far-field tail outside r_max, so the curve ends
    slightly below 1, about 1-2 % at the paper's grid); ``"domain"`` divides by the
    trapezoid integral over the grid, so it ends at exactly 1.
    """
    r = _r(sol)
    p = _field(sol, "p")
    valid = _valid(sol)
    n_t = p.shape[0]
    if not -n_t <= i < n_t:
        raise IndexError(f"save index {i} out of range for {n_t} save times")
    if not valid[i]:
        raise ValueError(f"save index {i} is not valid (the run stopped before it)")
    integrand = 2.0 * np.pi * r * p[i]
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(r))])
    if normalise == "total":
        total = float(np.asarray(sol.force, dtype=np.float64)[i])
    elif normalise == "domain":
        total = float(cum[-1])
    else:
        raise ValueError(f"normalise must be 'total' or 'domain', got {normalise!r}")
    if not (np.isfinite(total) and total > 0):
        raise ValueError(f"the force at save index {i} is {total!r}: nothing to normalise by")
    return cum / total


def hertz_contact_radius(force, radius, young_modulus, poisson_ratio) -> float:
    """Hertz contact radius a = (3 F R / (4 E*))^(1/3), m; E* = E / (1 - nu^2).

    ``force`` N, ``radius`` m (sphere on a flat), ``young_modulus`` Pa.
    """
    e_star = young_modulus / (1.0 - poisson_ratio**2)
    return float((3.0 * force * radius / (4.0 * e_star)) ** (1.0 / 3.0))


def hertz_cumulative_force(r, force, radius, young_modulus, poisson_ratio) -> np.ndarray:
    """Cumulative force fraction F(<r)/F of a Hertz contact at the same load, shape of r.

    Pressure ``p0 sqrt(1 - r^2/a^2)`` with ``a`` from ``hertz_contact_radius``; its
    integral gives ``1 - (1 - r^2/a^2)^(3/2)`` for r <= a and 1 outside. ``r`` in m.
    """
    r = np.asarray(r, dtype=np.float64)
    a = hertz_contact_radius(force, radius, young_modulus, poisson_ratio)
    inside = np.clip(1.0 - (r / a) ** 2, 0.0, 1.0)
    return 1.0 - inside**1.5


def force_vs_gap(sol):
    """(central gap (m), force (N)), each shape (T_valid,): the valid rows, in time order.

    For plotting the EHD force against the central gap beside a rigid (Reynolds) run's,
    whose central gap is its x0.
    """
    valid = _valid(sol)
    h = _field(sol, "h")
    force = np.asarray(sol.force, dtype=np.float64)
    return h[valid, 0], force[valid]


# --------------------------------------------------------------------------- rim growth


def rim_growth_prediction(t, t_dimple, radius, velocity) -> np.ndarray:
    """The paper's barrier-ring law r_b = sqrt(R V (t - t_d) / 2), m; 0 before t_d.

    ``t`` s (any shape), ``t_dimple`` s, ``radius`` R m, ``velocity`` V m/s.
    """
    dt = np.maximum(np.asarray(t, dtype=np.float64) - t_dimple, 0.0)
    return np.sqrt(radius * velocity * dt / 2.0)


def rim_growth_slope(sol, radius, velocity, t_dimple=None, t_max=None) -> float | None:
    """Least-squares slope through the origin of r_b against sqrt(R V (t - t_d) / 2).

    Uses the valid save times with t_d < t <= t_max (t_max: the last save time if None)
    and r_b > 0. ``t_dimple`` defaults to ``dimple_time(sol)``. 1 is the paper's law.
    None if no dimple forms or no rim is seen.
    """
    if t_dimple is None:
        t_dimple = dimple_time(sol)
        if t_dimple is None:
            return None
    ts = _ts(sol)
    rb = rim_radius(sol)
    pred = rim_growth_prediction(ts, t_dimple, radius, velocity)
    keep = np.isfinite(rb) & (ts > t_dimple) & (rb > 0)
    if t_max is not None:
        keep &= ts <= t_max
    if not np.any(keep):
        return None
    x, y = pred[keep], rb[keep]
    return float(np.dot(x, y) / np.dot(x, x))


# --------------------------------------------------------------------------- strain


def peak_strain(sol, thickness=None) -> float:
    """Peak strain of the film over the run (dimensionless), for the small-strain check.

    The surface slope ``max |dw/dr|`` over the valid saves (w the film deflection in m,
    differenced between grid nodes); for a bonded layer of thickness ``thickness`` (m)
    the larger of that and ``max |w| / thickness``. 0 for a rigid film; NaN when no save
    is valid. ``ehdjax.MAX_STRAIN`` (1 %) is the bound the solver warns beyond.
    """
    r = _r(sol)
    w = _field(sol, "w")[_valid(sol)]
    if w.shape[0] == 0:
        return float("nan")
    strain = float(np.max(np.abs(np.diff(w, axis=1) / np.diff(r)))) if r.size > 1 else 0.0
    if thickness is not None:
        strain = max(strain, float(np.max(np.abs(w))) / float(thickness))
    return strain
