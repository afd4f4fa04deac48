"""When the model stops holding: the small-strain bound of linear elasticity.

numpy only (no JAX), so that the commands can check results they load from a cached
program without importing the solver.

The film's strain is measured by two numbers (see ``docs/model.md``, "Limits"):

- the surface slope ``max |dw/dr|`` over the valid saves, the shear strain of the
  film's surface (for a half-space the strains near the surface are of this order);
- for a bonded layer of thickness T also ``max |w| / T``, its mean through-thickness
  compression.

``peak_strain`` (``ehdjax._physics.observables``) is the larger of the two. Linear elasticity
drops terms of relative size of the strain itself, so the deflection it gets wrong is of
order ``strain x max |w|``; the warning gives that estimate in nanometres.
"""

from __future__ import annotations

import warnings

import numpy as np

#: Small-strain bound (dimensionless): beyond 1 % the linear film model warns.
MAX_STRAIN = 0.01


class ValidityWarning(UserWarning):
    """The run left the regime where the model (small strain) holds."""


def strain_message(sol, thickness=None, label: str = "") -> str | None:
    """The warning text when ``sol``'s peak strain passes ``MAX_STRAIN``, else None.

    Args:
        sol: one run's ``Solution`` (or anything with ``r`` (N,), ``w`` (T, N) in m and
            ``valid`` (T,)).
        thickness: the bonded layer's thickness T in m, or None for a half-space.
        label: prefix naming the run (e.g. ``"run 2 (v137): "``).
    """
    from .observables import peak_strain

    strain = peak_strain(sol, thickness)
    if not strain > MAX_STRAIN:
        return None
    w = np.asarray(sol.w, dtype=np.float64)[np.asarray(sol.valid, dtype=bool)]
    w_max = float(np.nanmax(np.abs(w)))
    return (f"{label}peak film strain {100 * strain:.2g} % exceeds the small-strain bound "
            f"of {100 * MAX_STRAIN:g} % of the linear-elastic model; what it neglects is "
            f"of order strain x deflection = {strain * w_max * 1e9:.2g} nm (max deflection "
            f"{w_max * 1e9:.3g} nm)")


def warn_if_strained(sol, thickness=None, label: str = "", stacklevel: int = 2) -> float:
    """Warn (``ValidityWarning``) past the small-strain bound; return the peak strain."""
    from .observables import peak_strain

    text = strain_message(sol, thickness, label)
    if text is not None:
        warnings.warn(text, ValidityWarning, stacklevel=stacklevel + 1)
    return peak_strain(sol, thickness)
