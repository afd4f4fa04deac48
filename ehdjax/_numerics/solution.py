"""A simulated run: the fields at the save times, and how the run ended (numpy only)."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .._physics.sampling import gap_at_points
from .status import status_message


class Solution(NamedTuple):
    """A simulated run in SI units: JAX arrays from ``simulate``, numpy arrays from the
    commands' programs (``batch.simulate_runs``). A NamedTuple, so a pytree.

    Attributes:
        ts: save times, shape (T,), s.
        r: node radii, shape (N,), m.
        h, p, w: gap, pressure and film deflection, shape (T, N), in m, Pa, m.
        x0: undeformed central gap (sphere apex to undeformed film), shape (T,), m.
        force: hydrodynamic force = spring force, shape (T,), N.
        valid: shape (T,), False for save times after the run stopped early (those
            entries hold NaN; ``status`` says why).
        status: 0 finished, 1 minimum-gap floor, 2 step limit, 3 solver failure.
        t_final: the time the integration reached, s.
        num_steps, num_accepted, num_rejected: solver statistics.
    """

    ts: Any
    r: Any
    h: Any
    p: Any
    w: Any
    x0: Any
    force: Any
    valid: Any
    status: Any
    t_final: Any
    num_steps: Any
    num_accepted: Any
    num_rejected: Any

    @property
    def finished(self) -> bool:
        return int(self.status) == 0

    @property
    def message(self) -> str:
        return status_message(self.status, self.t_final)

    @property
    def h_center(self):
        return self.h[..., 0]

    def gap_at(self, radius: float, time_index, r_points):
        """Model gap (m) at measured points in numpy (``sampling.gap_at_points``):
        ``time_index`` (P,) into ``ts``; ``r_points`` (P,) in m."""
        return gap_at_points(self, radius, time_index, r_points, xp=np)
