"""A misfit test that needs no model-free noise: the smooth part of the residuals.

Under a model that describes the data, with white noise, the residuals carry nothing that
varies smoothly along a series: a profile along r, a force curve along t, one frequency's
G' or G'' along log D. Low-order Legendre polynomials on each series (degree up to 3,
fewer on short series), made orthogonal to the fit's own directions (its Jacobian, and
for a force curve the baseline the fit eliminated), span such structure; their share of
the residuals' sum of squares, against the rest's (or, where points are repeated, the
pure error among the repeats, which needs no model at all), is F(k, nu) distributed. A
p-value below 1e-3 is a MISFIT (``noise.summaries``).

This catches what the comparison of the residual rms with the noise estimated without
the model cannot: structure much smaller than the noise but systematic (an unmodelled
distance offset of G* is 0.3 of the noise per point yet stands out over 300 points), and
series too short or too sparse for local fits (six gaps per frequency).
"""

from __future__ import annotations

import numpy as np

#: A p-value of the smooth residual structure below this is a misfit.
MISFIT_ALPHA = 1e-3
_DEGREE = 3
# Repeated points give the noise by themselves from this many degrees of freedom on.
_MIN_PURE_ERROR_DOF = 10


def series_of(batch, response) -> dict:
    """{type: (ids (n,), coordinate (n,))} of the real points of each data type, in the
    order of ``noise.split`` (``response``: the context's (ResponseSpec, ResponseData)
    or None): a profile is one run at one time (along r), a force curve
    one run (along t), a response series one run's G' or G'' at one frequency (along
    log D)."""
    out = {}
    if batch is not None:
        mask = np.asarray(batch.mask) > 0
        n_runs = mask.shape[0]
        runs = np.broadcast_to(np.arange(n_runs)[:, None], mask.shape)
        if mask.any():
            frames = np.asarray(batch.time_index)
            radius = np.hypot(np.asarray(batch.x), np.asarray(batch.y))  # from the start apex
            out["profiles"] = (runs[mask] * (frames.max() + 1) + frames[mask], radius[mask])
        f_mask = np.asarray(batch.force_mask) > 0
        if f_mask.any():
            times = np.take_along_axis(np.asarray(batch.times), np.asarray(batch.force_index),
                                       axis=1)
            out["force"] = (np.broadcast_to(np.arange(n_runs)[:, None], f_mask.shape)[f_mask],
                            times[f_mask])
    if response is not None:
        spec, data = response
        f, d = np.asarray(data.frequencies), np.asarray(spec.gaps_m)
        keys = np.stack([np.asarray(data.run_index), f], axis=1)
        ids = np.unique(keys, axis=0, return_inverse=True)[1].ravel()
        out["response"] = (np.concatenate([2 * ids, 2 * ids + 1]),
                           np.log(np.concatenate([d, d])))
    return out


def lack_of_fit(residuals, jacobian, ids, coordinate, span=None) -> dict | None:
    """The smooth-structure test of one data type's residuals (n,) with the fit's
    Jacobian rows (n, p) and, optionally, further directions the fit removed (``span``,
    (n, m): a force curve's baseline). Returns {"F", "p_value", "k", "nu", "pure_error"}
    or None where nothing can be tested."""
    from scipy import stats

    r = np.asarray(residuals, dtype=np.float64)
    cols = []
    for s in np.unique(ids):
        sel = ids == s
        x = coordinate[sel]
        degree = min(_DEGREE, np.unique(x).size // 4 - 1)
        if degree < 0:
            continue
        u = 2.0 * (x - x.min()) / max(float(np.ptp(x)), 1e-300) - 1.0
        for j in range(degree + 1):
            c = np.zeros(r.size)
            c[sel] = np.polynomial.legendre.legval(u, np.eye(degree + 1)[j])
            cols.append(c)
    if not cols:
        return None
    own = np.asarray(jacobian, dtype=np.float64)
    if span is not None:
        own = np.concatenate([own, np.asarray(span, dtype=np.float64)], axis=1)
    q_own = _orthonormal(own)
    b = np.stack(cols, axis=1)
    b = b - q_own @ (q_own.T @ b)
    q_b = _orthonormal(b)
    k = q_b.shape[1]
    if k == 0:
        return None
    smooth = float(np.sum((q_b.T @ r) ** 2))
    key = np.unique(np.stack([ids, coordinate], axis=1), axis=0, return_inverse=True)[1].ravel()
    groups = int(key.max()) + 1
    nu_pure = r.size - groups
    if nu_pure >= _MIN_PURE_ERROR_DOF:
        means = np.bincount(key, r) / np.bincount(key)
        nu, denominator, pure = nu_pure, float(np.sum((r - means[key]) ** 2)) / nu_pure, True
    else:
        nu = r.size - q_own.shape[1] - k
        if nu < 1:
            return None
        denominator, pure = (float(r @ r) - smooth) / nu, False
    if not denominator > 0:
        return None
    f = smooth / k / denominator
    return {"F": f, "p_value": float(stats.f.sf(f, k, nu)), "k": int(k), "nu": int(nu),
            "pure_error": pure}


def _orthonormal(a: np.ndarray) -> np.ndarray:
    """Orthonormal columns spanning ``a``'s columns (those above 1e-10 of the largest
    singular value)."""
    if a.size == 0 or a.shape[1] == 0:
        return np.zeros((a.shape[0], 0))
    norms = np.linalg.norm(a, axis=0)
    a = a[:, norms > 0] / norms[norms > 0]
    if a.shape[1] == 0:
        return np.zeros((a.shape[0], 0))
    u, sv, _ = np.linalg.svd(a, full_matrices=False)
    return u[:, sv > 1e-10 * sv[0]]


def baseline_span(batch) -> np.ndarray | None:
    """(n, 3 R) each force curve's baseline columns on its own rows of the force type's
    real points (``noise.split``'s order), or None without force data."""
    f_mask = np.asarray(batch.force_mask) > 0
    if not f_mask.any():
        return None
    basis = np.asarray(batch.baseline)  # (R, Q, 3)
    n_runs = basis.shape[0]
    full = np.zeros(f_mask.shape + (3 * n_runs,))
    for i in range(n_runs):
        full[i, :, 3 * i:3 * i + 3] = basis[i]
    return full[f_mask]
