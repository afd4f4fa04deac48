"""An AFM record's baseline: what the instrument adds to the probe's force (numpy only).

The force an AFM records is the probe's force plus a deflection offset, a virtual
deflection that grows with the piezo travel, and the drag of the fluid on the cantilever
body, proportional to the drive velocity (so it flips sign on the retract and vanishes in
a hold):

    F_recorded(t) = F_probe(t) + b_offset + b_slope * travel(t) + b_drag * velocity(t)

with travel (m, toward the surface) and velocity (m/s) those of the drive. The three
enter linearly, so the fit eliminates them exactly (variable projection): its residuals
are those of the probe's force with their projection on these columns removed, and the
coefficients follow from the residuals at the optimum (``fitting``).
"""

from __future__ import annotations

import numpy as np

from .._physics.reynolds import drive_at

#: The terms, in the order their columns are taken (a later one that depends on earlier
#: ones is the one dropped: on an approach at one velocity, the drag is the offset).
TERMS = ("offset", "slope", "drag")

#: ``afm_baseline`` values: the terms each fits.
BASELINES = {"offset+slope+drag": TERMS, "offset+slope": ("offset", "slope"),
             "offset": ("offset",), "none": ()}

#: The key that fixes each term, and its unit.
KEYS = {"offset": "afm_force_offset_N", "slope": "afm_baseline_slope_N_per_m",
        "drag": "afm_drag_N_s_per_m"}
BASELINE_UNITS = {"offset": "N", "slope": "N_per_m", "drag": "N_s_per_m"}

# A column whose part independent of the earlier ones is below this fraction of its
# norm adds nothing the data can tell apart (the drag on a single-velocity approach).
_INDEPENDENT = 1e-6


def baseline_columns(terms, t, segments) -> np.ndarray:
    """(Q, len(terms)) the baseline's columns at the force samples ``t`` (s), SI units:
    1 (N per N of offset), travel (m), velocity (m/s)."""
    travel, velocity = drive_at(segments, t)
    by_term = {"offset": np.ones_like(travel), "slope": travel, "drag": velocity}
    return np.stack([by_term[name] for name in terms], axis=1) if terms else np.zeros(
        (np.size(t), 0))


def identifiable_terms(terms, t, segments) -> tuple[tuple, tuple]:
    """(the terms the samples at ``t`` can tell apart, those they cannot), in ``TERMS``
    order: a column that is (to 1e-6 of its norm) a combination of earlier ones is
    dropped."""
    a = baseline_columns(terms, t, segments)
    kept, dropped, basis = [], [], []
    for name, col in zip(terms, a.T):
        norm = float(np.linalg.norm(col))
        v = col / norm if norm > 0 else col
        for q in basis:
            v = v - q * float(q @ v)
        if norm > 0 and float(np.linalg.norm(v)) > _INDEPENDENT:
            basis.append(v / np.linalg.norm(v))
            kept.append(name)
        else:
            dropped.append(name)
    return tuple(kept), tuple(dropped)


def baseline_basis(terms, t, segments) -> np.ndarray:
    """(Q, k) orthonormal columns spanning the identifiable terms' columns at ``t``:
    ``r - B (B^T r)`` removes a baseline from residuals ``r``."""
    kept, _ = identifiable_terms(terms, t, segments)
    a = baseline_columns(kept, t, segments)
    if not kept:
        return a
    q, _ = np.linalg.qr(a / np.linalg.norm(a, axis=0))
    return q
