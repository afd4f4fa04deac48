"""Curves of a map with no film to fit, found before fitting: noise only, or contact from
the start. Both leave the force a straight line in the baseline's columns (offset, travel,
drive velocity): the probe never came near the surface, or it was already pressed into
it, where the force rises with travel at a good part of the lever's stiffness. A fit of
either ends without a modulus (not converged, or E at its bound), at many times the cost
of a fit that works; the screen says which and why."""

from __future__ import annotations

import math

import numpy as np

from ehdjax.internal import baseline_columns

from .._statistics import uncertainty as unc

# A baseline that explains the curve to within this chi^2 per degree of freedom leaves
# no signal to fit: 1 + 10 standard deviations of chi^2/dof (sqrt(2 / dof)) for ~800
# samples is 1.5, where the film curves of a map give 10^3 or more.
_SIGMAS = 10.0
# A slope of the force with travel above this share of the lever's stiffness is contact:
# a virtual deflection (optical cross-talk) is a few 1e-4 of it.
_CONTACT_SLOPE = 0.1


def no_film_reason(run, stiffness: float) -> str | None:
    """Why the AFM run has nothing to fit (noise only, contact from the start), or None.

    ``run``: a force run (``Run``, every sample: its ``force_all_*`` where it has a cut);
    ``stiffness``: the lever's (N/m)."""
    t = run.force_all_t_s if run.force_all_t_s.size else run.force_t_s
    f = run.force_all_N if run.force_all_N.size else run.force_N
    if f.size < 20:
        return None
    columns = baseline_columns(("offset", "slope", "drag"), t, run.segments)
    coef, *_ = np.linalg.lstsq(columns, f, rcond=None)
    residual = f - columns @ coef
    noise = unc.model_free_force_noise([run])
    if noise is None or not noise[0] > 0:
        return None
    dof = f.size - columns.shape[1]
    chi2 = float(residual @ residual) / dof / noise[0] ** 2
    if chi2 > 1.0 + _SIGMAS * math.sqrt(2.0 / dof):
        return None
    slope = float(coef[1])
    if abs(slope) > _CONTACT_SLOPE * stiffness:
        return (f"in contact from the start: the force rises with travel at {slope:.3g} "
                f"N/m ({slope / stiffness:.2g} of the lever's stiffness) from the first "
                f"sample, and no hydrodynamic approach precedes it")
    return (f"noise only: a baseline (offset, slope, drag) explains the force to the "
            f"noise (chi^2/dof {chi2:.3g} at {noise[0]:.3g} N): no approach to the surface "
            "to fit")
