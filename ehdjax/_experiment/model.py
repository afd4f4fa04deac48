"""The data model of an experiment: the apparatus and its runs, in SI units, and the
errors a reader raises (numpy only)."""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np



#: Header of a profiles CSV: time (s), radial position (um), film thickness (nm).
PROFILE_COLUMNS = ("t_s", "r_um", "h_nm")


#: Header of a line profile (a line through the apex, as an SFA's spectrometer slit
#: sees it): time (s), position in the instrument's frame (um), film thickness (nm).
LINE_COLUMNS = ("t_s", "x_um", "h_nm")


#: Header of an image: time (s), position (x, y) in the instrument's frame (um), film
#: thickness (nm).
IMAGE_COLUMNS = ("t_s", "x_um", "y_um", "h_nm")


#: Header of a force CSV: time (s), force on the sphere (N, repulsive positive).
FORCE_COLUMNS = ("t_s", "F_N")


#: Header of a measured-drive CSV: time (s), motor travel toward the film (nm).
DRIVE_COLUMNS = ("t_s", "travel_nm")


#: Header of a dynamic-response CSV: frequency (Hz), mean gap (nm), G' and G'' (N/m).
RESPONSE_COLUMNS = ("f_Hz", "D_nm", "G_real_N_per_m", "G_imag_N_per_m")


#: The model's minimum-gap floor (m), ``SolverOptions.min_gap_m``'s default: an AFM curve
#: is fitted until the model's gap reaches it unless ``afm_max_force_N`` or
#: ``fit_until_gap_nm`` says otherwise.
MODEL_GAP_FLOOR_M = 1e-9


class ExperimentError(ValueError):
    """Bad experiment input; the message names the file, the line or key, and the problem."""


class ExperimentWarning(UserWarning):
    """Legal but suspicious experiment input (unknown key, a value in the wrong unit?)."""


@dataclass(frozen=True, eq=False)
class Run:
    """One measured (or to-be-simulated) run, in SI units.

    ``t_s`` (s), ``r_m`` (m) and ``h_m`` (m) are the measured profile points in file
    order, one entry per CSV row, read-only; empty (shape ``(0,)``) for a run without a
    profiles file. ``force_t_s`` (s) and ``force_N`` (N, repulsive positive) are the
    measured force, likewise. ``initial_gap_m`` is the undeformed central gap at rest (m),
    given (``initial_gap_given``) or estimated from the earliest profile.

    The motor: ``velocity_m_per_s`` with an optional ``motor_stop_s``, or a
    ``schedule`` of (duration s, velocity m/s) segments; then ``velocity_m_per_s`` is the
    schedule's largest |velocity| (the solver's scale) and ``segments`` is the one form
    every consumer reads.
    """

    index: int
    name: str
    velocity_m_per_s: float
    t_s: np.ndarray
    r_m: np.ndarray
    h_m: np.ndarray
    initial_gap_m: float
    initial_gap_given: bool
    motor_stop_s: float | None
    duration_s: float | None
    profiles_path: Path | None
    schedule: tuple[tuple[float, float], ...] | None = None
    force_t_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    force_N: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    force_path: Path | None = None
    # A measured drive (``drive`` CSV or an AFM file's height) reduced to ``schedule``:
    # its source and the largest distance (m) of a recorded sample from the schedule.
    drive_path: Path | None = None
    drive_deviation_m: float | None = None
    # A measured dynamic response G*(f, D) (``response`` CSV): frequencies (Hz), mean
    # gaps (m) and G* = G' + i G'' (N/m), shape (K,) each. Such a run has no drive.
    response_f_Hz: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    response_D_m: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    response_G: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=complex))
    response_path: Path | None = None
    # A response run's distance origin (m): its true mean gaps are ``response_D_m`` minus
    # this; given (``distance_offset_nm``) or the estimate the fit starts from.
    distance_offset_m: float = 0.0
    distance_offset_given: bool = True
    # The force fitted until the model's minimum gap falls to ``force_until_gap_m`` (m;
    # None: every sample in ``force_t_s``). Then ``force_t_s``/``force_N`` hold the samples
    # of the current cut and ``force_all_t_s``/``force_all_N`` every candidate sample;
    # the fit moves the cut to where its fitted model reaches that gap
    # (``force_cut.cut_force``).
    force_until_gap_m: float | None = None
    force_all_t_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    force_all_N: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    # An AFM record's baseline (``baseline``): the terms the fit eliminates from the force
    # ("offset", "slope", "drag"), and (term, value) pairs fixed by the user, already
    # taken off ``force_N`` (N, N/m, N s/m).
    baseline_terms: tuple = ()
    baseline_fixed: tuple = ()
    # Profiles in the instrument's frame (``t_s,x_um,h_nm`` or ``t_s,x_um,y_um,h_nm``):
    # each point's position (m; ``y_m`` empty for a line, both empty for ``r_um`` data),
    # and the apex (m) the fit starts from, given (``apex_x_um``, ``apex_y_um``: held)
    # or estimated from the earliest frame (fitted). ``r_m`` is then the distance from
    # that apex.
    x_m: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    y_m: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    apex_x_m: float = 0.0
    apex_y_m: float = 0.0
    apex_x_given: bool = True
    apex_y_given: bool = True
    # ``apex = "per_frame"`` (a drifting apparatus): each frame its own apex, the
    # distinct times ``apex_frame_t_s`` (F,) and each frame's start ``apex_frame_m`` (F,
    # 2) (m, estimated from that frame alone; ``apex_x_m``, ``apex_y_m`` the earliest
    # frame's); ``r_m`` is then each point's distance from its own frame's apex. Empty
    # for one apex per run.
    apex_frame_t_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    apex_frame_m: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((0, 2))))

    @property
    def has_profiles(self) -> bool:
        """Whether the run has measured profile points to compare against."""
        return self.t_s.size > 0

    @property
    def profile_kind(self) -> str:
        """"radial" (``r_um`` data, or none), "line" (``x_um``) or "image" (``x_um``,
        ``y_um``)."""
        if self.x_m.size == 0:
            return "radial"
        return "image" if self.y_m.size else "line"

    @property
    def free_apex_axes(self) -> tuple:
        """The apex coordinates the fit frees: 0 (x) and, for an image, 1 (y), unless
        the file gives them."""
        kind = self.profile_kind
        if kind == "radial":
            return ()
        axes = (0,) if not self.apex_x_given else ()
        return axes + ((1,) if kind == "image" and not self.apex_y_given else ())

    @property
    def apex_per_frame(self) -> bool:
        """Whether each frame has its own apex (``apex = "per_frame"``)."""
        return self.apex_frame_t_s.size > 0

    @property
    def apex_starts_m(self) -> np.ndarray:
        """(F, 2) the apex (x, y) in m each apex of the run starts from: one per frame
        (``apex_frame_m``), or the run's one (F = 1)."""
        if self.apex_per_frame:
            return np.asarray(self.apex_frame_m)
        return np.asarray([[self.apex_x_m, self.apex_y_m]])

    @property
    def apex_frame_index(self) -> np.ndarray:
        """(P,) which of ``apex_starts_m`` each profile point is measured from: its
        frame's (``apex = "per_frame"``), else 0."""
        if self.apex_per_frame:
            return np.searchsorted(self.apex_frame_t_s, self.t_s).astype(np.int64)
        return np.zeros(self.t_s.size, dtype=np.int64)

    @property
    def has_force(self) -> bool:
        """Whether the run has a measured force curve to compare against."""
        return self.force_t_s.size > 0

    @property
    def has_response(self) -> bool:
        """Whether the run is a measured dynamic response G*(f, D) (no time domain)."""
        return self.response_f_Hz.size > 0

    @property
    def has_data(self) -> bool:
        """Whether the run has time-domain data (profiles or force) to fit."""
        return self.has_profiles or self.has_force

    @property
    def t_end_s(self) -> float:
        """End of the run (s): ``duration_s`` or the schedule's total if given, else the
        last measured time."""
        if self.duration_s is not None:
            return float(self.duration_s)
        if self.schedule is not None:
            return float(sum(d for d, _ in self.schedule))
        if not self.has_data:
            raise ValueError(f"run {self.name!r} has neither duration_s nor data")
        return float(max(np.max(self.t_s, initial=0.0), np.max(self.force_t_s, initial=0.0)))

    @property
    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """The motor program as (durations s, velocities m/s), shape (S,) each, after
        which the motor holds: the schedule, or one approach segment (to the motor stop,
        or to the end of the run)."""
        if self.schedule is not None:
            arr = np.asarray(self.schedule, dtype=np.float64)
            return arr[:, 0].copy(), arr[:, 1].copy()
        end = self.t_end_s if self.motor_stop_s is None else self.motor_stop_s
        return np.asarray([float(end)]), np.asarray([self.velocity_m_per_s])


    @property
    def max_approach_m(self) -> float:
        """The motor's largest approach travel from its start (m; 0 if it only retracts)."""
        durations, velocities = self.segments
        travel = np.cumsum(durations * velocities)
        return float(max(0.0, np.max(travel)))


@dataclass(frozen=True)
class Experiment:
    """The apparatus and its runs, in SI units.

    ``viscosity_Pa_s`` (Pa s), ``radius_m`` (m), ``stiffness_N_per_m`` (N/m; None only
    when loaded with ``require_runs=False`` from a file without ``[spring]``),
    ``poisson_ratio`` (-), ``thickness_m`` (m, ``None`` for a half-space).
    """

    path: Path
    viscosity_Pa_s: float
    radius_m: float
    stiffness_N_per_m: float | None
    poisson_ratio: float
    thickness_m: float | None
    runs: tuple[Run, ...]


def _warn(message: str) -> None:
    """Warn, attributing the warning to the user's call rather than to this module."""
    frame, level = sys._getframe(0), 1
    while frame is not None and frame.f_globals.get("__name__") == __name__:
        frame, level = frame.f_back, level + 1
    warnings.warn(message, ExperimentWarning, stacklevel=level)


def _frozen(values: np.ndarray) -> np.ndarray:
    """A read-only float64 copy, so a frozen Run cannot be changed through its arrays."""
    out = np.array(values, dtype=np.float64)
    out.setflags(write=False)
    return out
