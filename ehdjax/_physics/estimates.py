"""Estimates that start a fit from the data alone (numpy only): a run's undeformed gap
h00 from its earliest profile, or from a force curve through Reynolds' rigid law.

They raise ``ValueError`` saying what is missing; the experiment reader adds the file.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# Points whose time stamps differ by less than this belong to the same frame.
_SAME_FRAME_S = 1e-9


def estimate_initial_gap(t_s: Any, r_m: Any, h_m: Any, radius_m: float) -> float:
    """Undeformed central gap at rest (m), estimated from the earliest profile.

    Takes the points at the earliest time stamp (within 1e-9 s of ``min(t_s)``), where
    the film is still undeformed, and returns the least-squares ``h00`` of
    ``h = h00 + r**2 / (2 R)``, i.e. the mean of ``h - r**2/(2 R)``. Inputs in SI:
    ``t_s`` (s), ``r_m`` (m), ``h_m`` (m), ``radius_m`` (m).
    """
    t, r, h = (np.asarray(a, dtype=np.float64).ravel() for a in (t_s, r_m, h_m))
    if not t.size == r.size == h.size:
        raise ValueError(
            f"t_s, r_m and h_m must have the same length, got {t.size}, {r.size}, {h.size}"
        )
    if t.size == 0:
        raise ValueError("cannot estimate the initial gap from no points")
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise ValueError(f"radius_m must be a positive number, got {radius_m!r}")
    first = t <= np.min(t) + _SAME_FRAME_S
    return float(np.mean(h[first] - r[first] ** 2 / (2.0 * radius_m)))


def gap_from_force(t_s: np.ndarray, f_n: np.ndarray, velocity: float, viscosity: float,
                   radius_m: float, stiffness: float | None) -> float:
    """A starting h00 (m) from a force curve: Reynolds' rigid law ``F (h00 - V t + F/k)
    = 6 pi eta R^2 V`` fitted (least squares in h00) to the points of the first
    approach still far from contact (below a third of the largest force). The fit frees
    h00; this is only where it starts."""
    if not velocity > 0 or not viscosity > 0:
        raise ValueError("cannot estimate the initial gap from a force curve whose motor "
                         "does not start by approaching")
    far = (f_n > 0) & (f_n <= np.max(f_n) / 3.0)
    if np.count_nonzero(far) < 3:
        raise ValueError("too few positive forces to estimate the initial gap from")
    f, t = f_n[far], t_s[far]
    c = 6.0 * np.pi * viscosity * radius_m**2 * velocity
    compliance = 0.0 if stiffness is None else 1.0 / stiffness
    gap = float(np.sum(f * (c + (velocity * t - f * compliance) * f)) / np.sum(f * f))
    if not gap > 0:
        raise ValueError(f"the initial gap estimated from the force ({gap * 1e9:.3g} nm) is "
                         "not positive")
    return gap
