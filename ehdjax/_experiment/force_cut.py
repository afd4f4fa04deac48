"""Which force samples a force curve's fit starts with: the fit's policy for curves that
end in contact (``fit_until_gap_nm``, ``afm_max_force_N``).

The force is fitted until the model's minimum gap falls to a floor. The first pass stops
before the samples where Reynolds' rigid sphere, the stiff limit, reaches that gap (and
before a quarter of the largest force); the fit then moves the cut to where its own
model reaches it (``fitting``, with ``cut_force``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .._physics.reynolds import rigid_gap
from .model import MODEL_GAP_FLOOR_M, ExperimentError, Run, _frozen


# A force fitted until the model's minimum gap reaches a floor starts from the samples
# before this fraction of the largest force (the hydrodynamic approach, before contact);
# the fit then moves the cut to where its model reaches the floor.
_START_FORCE_FRACTION = 0.25


def gap_cut(gap_nm: float | None, where: str, force_n: np.ndarray,
            default_m: float | None, start: int | None = None) -> tuple[float | None, int]:
    """``(until_gap_m, start)``: the model gap (m) down to which the force is fitted
    (``gap_nm``, the run's ``fit_until_gap_nm``, else ``default_m``; None: every sample),
    and the samples of the fit's first pass: ``start`` if given (at least 8), else those
    before the force first passes a quarter of its largest value. ``where`` names the run
    in messages."""
    until = gap_nm / 1e9 if gap_nm is not None else default_m
    if until is None:
        return None, force_n.size
    if until < MODEL_GAP_FLOOR_M * (1 - 1e-12):
        raise ExperimentError(
            f"{where}: fit_until_gap_nm = {gap_nm:g} is below the model's minimum-gap floor "
            f"of {MODEL_GAP_FLOOR_M * 1e9:g} nm, where its runs stop")
    if start is not None:
        return until, int(min(max(start, 8), force_n.size))
    above = np.flatnonzero(force_n > _START_FORCE_FRACTION * float(np.max(force_n)))
    start = int(above[0]) if above.size else force_n.size
    if start < 8:
        raise ExperimentError(f"{where}: only {start} force samples come before a quarter of "
                              "the largest force; a fit needs more")
    return until, start


def rigid_start(t: np.ndarray, segments, gap_m: float, viscosity: float, radius_m: float,
                 stiffness: float | None, until: float, start: int) -> int:
    """The first pass of a force cut at the model's gap ``until`` (m): at most ``start``
    samples, and none after Reynolds' rigid sphere on the drive ``segments`` ((S,)
    durations s, (S,) velocities m/s), from ``gap_m`` (the h00 estimate),
    reaches that gap. The rigid sphere is the stiff limit: a film's deformation holds the
    gap open (on the JPK test curve, films of 1e4-1e8 Pa reached 1 nm at most a sample
    before it, on a 61-node grid, or later), and the fit's solver floor is a tenth of
    the gap besides, so the first models stay above the floor over these samples; the
    fit then moves the cut to where its own model reaches the gap."""
    if stiffness is None or not viscosity > 0:
        return start
    x0 = rigid_gap(viscosity, radius_m, stiffness, segments, gap_m, np.maximum(t, 0.0))
    closed = np.flatnonzero(x0 <= until)
    return max(8, min(start, int(closed[0]) if closed.size else t.size))


def cut_force(run: Run, samples: int) -> Run:
    """``run`` with its force fitted over the first ``samples`` candidates (a run with
    ``force_until_gap_m``)."""
    samples = int(min(max(samples, 0), run.force_all_t_s.size))
    return replace(run, force_t_s=_frozen(run.force_all_t_s[:samples]),
                   force_N=_frozen(run.force_all_N[:samples]))
