"""The fit's parameters: which are free, their bounds, their scales, and the physics.

The parameter vector ``theta`` holds, in this order, what is free of:

- ``log_E``: log of Young's modulus in Pa. Unbounded: E > 0 has no reachable edge
  (a film too stiff to pin is reported with a lower bound, not fitted to infinity).
- ``tau_s``: the Kelvin-Voigt retardation time ``tau = eta_s / E`` in s, bounded below by
  0 *exactly*: 0 is the elastic film, a physical value the fit must be able to reach
  (a log parameter cannot, and its vanishing Jacobian column wrecks every step).
  tau rather than eta_s because it is the time the film's dynamics depend on, nearly
  uncorrelated with E.
- ``h00_offset_nm[run]``: each free run's starting gap, in nm from the loader's estimate.
- ``apex_x_um[run]`` (and ``apex_y_um[run]`` for an image): each line or image run's
  apex in the instrument's frame, in um from the loader's estimate (the earliest frame's
  parabola); held where the file gives it. With ``apex = "per_frame"`` one per frame,
  ``apex_x_um[run, frame k]`` (``apex_y_um[...]``), each from its own frame's estimate.
- ``distance_offset_nm[run]``: each response run's distance origin, in nm from the
  loader's estimate (the true mean gap is the recorded D minus the offset).

Each parameter has a trust radius in its own scale (a factor e in E, a step of the larger
of tau and the data's time scale in tau, 50 nm in h00, 2 um in an apex, per frame too), applied per
component, so one stiff direction never freezes the others (half the smallest gap in a
distance offset).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

# h00 may come down to this gap (nm) and no closer: the model stops at 1 nm anyway.
_MIN_GAP_NM = 5.0
# The largest step of an apex coordinate per iteration (um). The gap moves with the apex
# as its slope, r/R (0 at the apex, 0.01 at r = 175 um for R = 17.5 mm): linear in the
# apex as long as the step is small beside the scale on which that slope changes, the
# dimple's rim (tens of um) and the spacing of the points (5-10 um for a camera). 2 um
# is that, and still far beyond the standard error of an apex placed by a thousand points
# at 1 nm of noise (0.006-0.009 um in tests/test_line_profiles.py) and beyond the start
# estimate's error (the earliest frame's parabola): a start off by 10 um takes five steps.
_APEX_STEP_UM = 2.0
# log E stays inside 1 mPa .. 1e15 Pa: far outside any film, but finite.
_LOG_E_RANGE = (math.log(1e-3), math.log(1e15))


class Layout(NamedTuple):
    """Which entries of theta are which parameter (static, hashable).

    ``viscoelastic``: the model is Kelvin-Voigt (else the elastic film, no tau at all).
    ``tau_mode``: "free" (tau in theta), "fixed_tau" (tau = fixed[1]) or "fixed_eta"
    (eta_s = fixed[1] held, so tau = eta_s / E follows E).
    """

    fit_e: bool
    viscoelastic: bool
    tau_mode: str
    free_gap_runs: tuple
    n_runs: int
    free_distance_runs: tuple = ()  # response runs (their index among them) with a free D origin
    n_response_runs: int = 0
    # (run, axis, frame) of each free apex coordinate (axis 0: x, 1: y; frame 0 for a
    # run's one apex, else the index into its ``Run.apex_starts_m``), after the h00 offsets
    free_apex: tuple = ()

    @property
    def fit_tau(self) -> bool:
        return self.viscoelastic and self.tau_mode == "free"

    @property
    def n_material(self) -> int:
        return int(self.fit_e) + int(self.fit_tau)

    @property
    def size(self) -> int:
        return self.distance_start + len(self.free_distance_runs)

    @property
    def apex_start(self) -> int:
        """Where the apex coordinates begin in theta (after the h00 offsets)."""
        return self.n_material + len(self.free_gap_runs)

    @property
    def distance_start(self) -> int:
        """Where the distance offsets begin in theta (they come last)."""
        return self.apex_start + len(self.free_apex)

    @property
    def n_apex_frames(self) -> int:
        """F, the apex slots per run: 1, or the most frames of a per-frame run."""
        return 1 + max((frame for _, _, frame in self.free_apex), default=0)

    def per_frame_runs(self) -> set:
        """The runs whose apex is fitted per frame (one with a frame beyond the first)."""
        return {i for i, _, frame in self.free_apex if frame > 0}

    def apex_names(self, run_names) -> list[str]:
        """``apex_x_um[run]`` (``apex_y_um``) per free coordinate; per frame
        ``apex_x_um[run, frame k]``."""
        per_frame = self.per_frame_runs()
        return [f"apex_{'xy'[axis]}_um[{run_names[i]}"
                + (f", frame {frame}]" if i in per_frame else "]")
                for i, axis, frame in self.free_apex]

    def names(self, run_names, response_names=()) -> list[str]:
        out = (["log_E"] if self.fit_e else []) + (["tau_s"] if self.fit_tau else [])
        return (out + [f"h00_offset_nm[{run_names[i]}]" for i in self.free_gap_runs]
                + self.apex_names(run_names)
                + [f"distance_offset_nm[{response_names[i]}]"
                   for i in self.free_distance_runs])

    def apex(self, theta):
        """(n_runs, F, 2) each run's apex (x, y) in um from its start (0 where held), per
        apex slot (``n_apex_frames``); numpy in, numpy out, else JAX."""
        values = theta[self.apex_start:self.distance_start]
        shape = (self.n_runs, self.n_apex_frames, 2)
        if isinstance(theta, np.ndarray):
            out = np.zeros(shape)
            for k, (i, axis, frame) in enumerate(self.free_apex):
                out[i, frame, axis] = values[k]
            return out
        out = jnp.zeros(shape)
        if not self.free_apex:
            return out
        rows, axes, frames = (jnp.asarray(v) for v in zip(*self.free_apex))
        return out.at[rows, frames, axes].set(values)

    def distances(self, theta):
        """(n_response_runs,) each response run's distance offset in nm from its start
        (0 where it is held); numpy in, numpy out, else JAX."""
        values = theta[self.distance_start:]
        if isinstance(theta, np.ndarray):
            out = np.zeros(self.n_response_runs)
            out[list(self.free_distance_runs)] = values
            return out
        out = jnp.zeros(self.n_response_runs)
        if not self.free_distance_runs:
            return out
        return out.at[jnp.asarray(self.free_distance_runs)].set(values)

    def index(self, name: str) -> int | None:
        """Position of ``log_E`` or ``tau_s`` in theta, None when not free."""
        if name == "log_E":
            return 0 if self.fit_e else None
        if name == "tau_s":
            return int(self.fit_e) if self.fit_tau else None
        raise KeyError(name)

    def unpack(self, theta, fixed, n_runs):
        """``(log_E, tau_s, offsets_nm (R,))`` from theta; ``fixed = (log_E, x)`` holds
        the values of what is not free (x: tau in s, or eta_s in Pa s for fixed_eta).
        Numpy in, numpy out (the host's bookkeeping compiles nothing); traced in a
        program, JAX."""
        if isinstance(theta, np.ndarray) and isinstance(fixed, (np.ndarray, tuple, list)):
            return self._unpack(np, np.asarray(theta), np.asarray(fixed, dtype=float), n_runs)
        return self._unpack(jnp, theta, fixed, n_runs)

    def _unpack(self, xp, theta, fixed, n_runs):
        k = 0
        log_e = fixed[0]
        if self.fit_e:
            log_e, k = theta[0], 1
        if self.fit_tau:
            tau, k = theta[k], k + 1
        elif self.tau_mode == "fixed_eta":
            tau = fixed[1] / xp.exp(log_e)
        else:
            tau = fixed[1]
        if not self.free_gap_runs:
            return log_e, tau, xp.zeros(n_runs)
        gaps = theta[k:k + len(self.free_gap_runs)]
        if xp is np:
            offsets = np.zeros(n_runs)
            offsets[list(self.free_gap_runs)] = gaps
            return log_e, tau, offsets
        offsets = jnp.zeros(n_runs).at[jnp.asarray(self.free_gap_runs)].set(gaps)
        return log_e, tau, offsets


def bounds(layout: Layout, runs, response_runs=()) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of theta (tau >= 0 exactly; h00 above a few nm; every
    response point's true gap above 1 nm)."""
    lower, upper = [], []
    if layout.fit_e:
        lower.append(_LOG_E_RANGE[0])
        upper.append(_LOG_E_RANGE[1])
    if layout.fit_tau:
        lower.append(0.0)
        upper.append(np.inf)
    for i in layout.free_gap_runs:
        lower.append(_MIN_GAP_NM - runs[i].initial_gap_m * 1e9)
        upper.append(np.inf)
    for i, axis, frame in layout.free_apex:  # the apex stays among its run's (frame's) points
        run = runs[i]
        at = (run.x_m, run.y_m)[axis][run.apex_frame_index == frame]
        start = run.apex_starts_m[frame, axis]
        lower.append(float(np.min(at) - start) * 1e6)
        upper.append(float(np.max(at) - start) * 1e6)
    for i in layout.free_distance_runs:
        run = response_runs[i]
        lower.append(-np.inf)
        upper.append(float(np.min(run.response_D_m) - run.distance_offset_m) * 1e9 - 1.0)
    return np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)


def time_scale(runs) -> float:
    """The data's time resolution (s): the median spacing of distinct measured times
    (profiles and force)."""
    times = [np.unique(np.concatenate([run.t_s, run.force_t_s])) for run in runs]
    spacings = [np.diff(t) for t in times if t.size > 1]
    if not spacings:
        return 1.0
    return float(np.median(np.concatenate(spacings)))


def trust_radius(layout: Layout, t_scale: float, response_runs=()):
    """``radius(theta) -> (n_theta,)``: the largest step of each parameter per iteration;
    a distance offset's is half its run's smallest true gap there (at least 10 nm), so
    that it moves on the scale where it matters and never steps a gap below zero."""
    smallest = [float(np.min(response_runs[i].response_D_m)
                      - response_runs[i].distance_offset_m) * 1e9
                for i in layout.free_distance_runs]

    def radius(theta):
        theta = np.asarray(theta)
        out = []
        if layout.fit_e:
            out.append(1.0)  # a factor e in E
        if layout.fit_tau:
            out.append(max(float(theta[layout.index("tau_s")]), t_scale))
        out += [50.0] * len(layout.free_gap_runs)  # nm
        out += [_APEX_STEP_UM] * len(layout.free_apex)
        moved = theta[layout.distance_start:]
        out += [max(10.0, 0.5 * (gap - d)) for gap, d in zip(smallest, moved)]  # nm
        return np.asarray(out)

    return radius
