"""The fit's inputs as arrays: its grid, the apparatus, the runs padded to one batch
(profiles and force), and the dynamic-response points.

Runs are padded to common shapes (``make_batch``), so that a fit compiles one program
per (model, grid, tolerance) whatever its runs, and the curves of a map share theirs.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import numpy as np

import ehdjax as ej
from ehdjax.internal import ExperimentError, FilmSpec, film
from ehdjax.internal import experiment_grid as grid_for
from ehdjax.internal import run_sampling as sampling_for


def wider(grid):
    """The grid continued outward to twice its r_max: the same nodes, then more cells of
    the same geometric growth, so only the domain changes, not the spacing."""
    r = grid.r
    q = (r[-1] - r[-2]) / (r[-2] - r[-3])
    step, edge, extra = r[-1] - r[-2], r[-1], 0
    while edge < 2.0 * grid.r_max:
        step *= q
        edge += step
        extra += 1
    return dataclasses.replace(grid, n=grid.n + extra, r_max=float(edge))


def fit_grid(experiment, runs, n: int):
    """The fit's grid of ``n`` nodes over the data (``grid_for``), continued outward to
    four times its r_max (about 16 more nodes): the outer boundary moved the fitted h00
    by a few tenths of their standard errors on 19k points at r_max = 10 sqrt(2 R h00),
    and moving it costs little once the cells grow geometrically."""
    return wider(wider(grid_for(experiment, runs, n=n)))


class Structure(NamedTuple):
    """What changes the program (static): only whether the film is a bonded layer."""

    layered: bool

    def solid(self, apparatus: "Apparatus", young_modulus, tau, viscoelastic: bool):
        """The film (``ehdjax.internal.film``, the one builder): elastic, or Kelvin-Voigt
        with retardation time ``tau`` (s)."""
        spec = FilmSpec(layer=self.layered, kelvin_voigt=viscoelastic)
        return film(spec, young_modulus, apparatus.poisson, apparatus.thickness,
                    tau * young_modulus if viscoelastic else None)


class Apparatus(NamedTuple):
    """The experiment's known values, traced (so another apparatus reuses the program)."""

    viscosity: jax.Array  # Pa s
    radius: jax.Array  # m
    stiffness: jax.Array  # N/m
    poisson: jax.Array
    thickness: jax.Array  # m; unused for a half-space

    @staticmethod
    def of(experiment) -> "Apparatus":
        thickness = experiment.thickness_m or 0.0
        return Apparatus(*(np.asarray(float(x)) for x in (
            experiment.viscosity_Pa_s, experiment.radius_m, experiment.stiffness_N_per_m,
            experiment.poisson_ratio, thickness)))


class Batch(NamedTuple):
    """Runs padded to common shapes; every field but ``weights`` has a leading run axis.

    A run's residuals are its P profile points, then its Q force points; a data type no
    run has gets no columns (P or Q = 0)."""

    h00: jax.Array  # (R,) m, the starting estimate
    schedule: jax.Array  # (R, 2, S): segment durations (s), then velocities (m/s)
    times: jax.Array  # (R, T) s
    time_index: jax.Array  # (R, P)
    # (R, P) m: each point's position from the run's start apex (``Run.apex_x_m``,
    # ``apex_y_m``; per frame its own frame's, ``Run.apex_starts_m``) in the instrument's
    # frame; r data: x = r, y = 0 (its apex held at 0)
    x: jax.Array
    y: jax.Array
    frame: jax.Array  # (R, P) int: each point's apex slot (``Run.apex_frame_index``)
    h: jax.Array  # (R, P) m
    mask: jax.Array  # (R, P) 1 for real points, 0 for padding
    force_index: jax.Array  # (R, Q)
    force: jax.Array  # (R, Q) N
    force_mask: jax.Array  # (R, Q)
    # (R, Q, 3) orthonormal columns spanning each run's baseline at its force samples
    # (``ehdjax.internal.baseline_basis``; zero columns where a run has fewer terms): the
    # force residuals are projected off them, which eliminates the baseline exactly.
    baseline: jax.Array
    weights: jax.Array  # (2,): residual units per m (profiles) and per N (force)

    @property
    def point_mask(self) -> np.ndarray:
        """(R * (P + Q),) 1 for the real points of the flat residual vector."""
        return np.concatenate([np.asarray(self.mask), np.asarray(self.force_mask)],
                              axis=1).reshape(-1)

    @property
    def n_profile_columns(self) -> int:
        return int(self.mask.shape[1])

    @property
    def n_baseline(self) -> int:
        """The baseline coefficients eliminated, over every run (fitted parameters too)."""
        return int(np.sum(np.linalg.norm(np.asarray(self.baseline), axis=1) > 0))

    def without_baseline(self) -> "Batch":
        """The same runs with no baseline projected out: the residuals of the probe's
        force itself (what the baseline's coefficients are computed from)."""
        return self._replace(baseline=np.zeros_like(np.asarray(self.baseline)))


# Where each point's apex slot lies in a run's fields (``model._per_run``).
_FRAME = Batch._fields.index("frame")


def make_batch(runs, weights=(1e9, 1e12), shapes=(0, 0, 0, 0)) -> Batch:
    """Pad the runs' save times, motor programs and points to common lengths (padding is
    masked). ``weights``: the residual units per metre of gap and per newton of force;
    ``shapes``: the least lengths (save times T, profile points P, force points Q,
    segments S), so that the curves of a map share their programs (``fitting._maps.lanes``).

    Save times are padded as the commands pad theirs (``ehdjax.internal.simulate_runs``:
    bucketed to a power of two, extra times inside the run's span), so that shapes, and
    with them the compiled programs, repeat across data sets.
    """
    from ehdjax.internal import (baseline_basis, bucket_length, pad_segments, pad_times,
                                 segment_length)

    samplings = [sampling_for(run, 1.0) for run in runs]
    least_t, least_p, least_q, least_s = shapes
    n_t = max(least_t, bucket_length(max(s.times.size for s in samplings)))
    has_h, has_f = any(r.has_profiles for r in runs), any(r.has_force for r in runs)
    n_p = max(least_p, bucket_length(max(s.r_m.size for s in samplings))) if has_h else 0
    n_q = (max(least_q, bucket_length(max(s.force_index.size for s in samplings)))
           if has_f else 0)
    n_s = max(least_s, segment_length(max(run.segments[0].size for run in runs)))
    padded = []
    for run, s in zip(runs, samplings):
        if not s.times[-1] > 0:
            path = run.profiles_path or run.force_path
            raise ExperimentError(f"{path}: every measurement is at t = 0; a fit needs "
                                  "data after the motor started")
        padded.append(pad_times(s.times, n_t))

    def pad(x, n, fill=0.0):
        x = np.asarray(x)
        return np.concatenate([x, np.full(n - x.size, fill, dtype=x.dtype)])

    def stack(rows):
        return np.stack(rows)

    def basis(run):
        b = baseline_basis(run.baseline_terms, run.force_t_s, run.segments)
        out = np.zeros((n_q, 3))
        out[:b.shape[0], :b.shape[1]] = b
        return out

    profiled = [s.h_m.size > 0 for s in samplings]
    return Batch(
        h00=np.asarray([run.initial_gap_m for run in runs], dtype=np.float64),
        schedule=stack([pad_segments(run.segments, n_s, s.times[-1])
                        for run, s in zip(runs, samplings)]),
        times=stack([t for t, _ in padded]),
        time_index=stack([pad(keep[s.time_index] if p else [], n_p, 0).astype(np.int64)
                          for s, (_, keep), p in zip(samplings, padded, profiled)]),
        x=stack([pad(_positions(run, s)[0] if p else [], n_p)
                 for run, s, p in zip(runs, samplings, profiled)]),
        y=stack([pad(_positions(run, s)[1] if p else [], n_p)
                 for run, s, p in zip(runs, samplings, profiled)]),
        frame=stack([pad(run.apex_frame_index if p else [], n_p, 0).astype(np.int64)
                     for run, p in zip(runs, profiled)]),
        h=stack([pad(s.h_m, n_p) for s in samplings]),
        mask=stack([pad(np.ones(s.h_m.size), n_p) for s in samplings]),
        force_index=stack([pad(keep[s.force_index], n_q, 0).astype(np.int64)
                           for s, (_, keep) in zip(samplings, padded)]),
        force=stack([pad(run.force_N, n_q) for run in runs]),
        force_mask=stack([pad(np.ones(run.force_N.size), n_q) for run in runs]),
        baseline=stack([basis(run) for run in runs]),
        weights=np.asarray(weights, dtype=np.float64),
    )


def _positions(run, sampling):
    """(x, y) of a run's profile points (m) from its start apex (per frame, its frame's);
    r data: (r, 0)."""
    if run.profile_kind == "radial":
        return sampling.r_m, np.zeros_like(sampling.r_m)
    start = run.apex_starts_m[run.apex_frame_index]
    y = run.y_m - start[:, 1] if run.y_m.size else np.zeros_like(run.x_m)
    return run.x_m - start[:, 0], y


class ResponseData(NamedTuple):
    """Measured dynamic-response points, traced: frequencies (K,) Hz, G' and G'' (K,) N/m,
    and their weight (residual units per N/m). Their mean gaps are static
    (``ResponseSpec``): the film's matrices are factored for them."""

    frequencies: jax.Array
    g_real: jax.Array
    g_imag: jax.Array
    weight: jax.Array
    run_index: jax.Array  # (K,) int: the response run of each point


@dataclasses.dataclass(frozen=True)
class ResponseSpec:
    """What a response term's program is built for (static): the K mean gaps (m), the
    apparatus values the film's matrices depend on, and the response grid's nodes.

    The response has its own grid (``ehdjax.internal.default_response_grid``), refined
    with the time-domain one (``for_grid``: 401 nodes beside 81), so that the numerical
    check's refinements cover it too."""

    gaps_m: tuple
    radius_m: float
    poisson: float
    thickness_m: float | None
    grid_n: int = 401

    @staticmethod
    def of(experiment, runs) -> "ResponseSpec | None":
        gaps = tuple(float(d) for run in runs
                     for d in run.response_D_m - run.distance_offset_m)
        if not gaps:
            return None
        return ResponseSpec(gaps, float(experiment.radius_m), float(experiment.poisson_ratio),
                            experiment.thickness_m)

    def for_grid(self, n: int) -> "ResponseSpec":
        """The response grid that goes with a time-domain grid of ``n`` nodes: 5 (n - 1)
        + 1 nodes, so that halving the one's spacing halves the other's."""
        return dataclasses.replace(self, grid_n=5 * (n - 1) + 1)

    def model(self):
        """The factored ``ehdjax.ResponseModel`` (numpy work at build time)."""
        from ehdjax.internal import default_response_grid

        elastic = film(FilmSpec.of(self.thickness_m, None), 1e6, self.poisson, self.thickness_m)
        return ej.response_model(ej.Contact(ej.Fluid(1.0), ej.Sphere(self.radius_m), elastic),
                                 np.asarray(self.gaps_m), default_response_grid(self.grid_n))


def response_data(runs, weight: float) -> ResponseData:
    """The response runs' points, in ``ResponseSpec.of``'s order."""
    g = np.concatenate([run.response_G for run in runs])
    index = np.concatenate([np.full(run.response_G.size, i) for i, run in enumerate(runs)])
    return ResponseData(np.concatenate([run.response_f_Hz for run in runs]),
                        np.ascontiguousarray(g.real), np.ascontiguousarray(g.imag),
                        np.asarray(weight, dtype=np.float64), index.astype(np.int64))
