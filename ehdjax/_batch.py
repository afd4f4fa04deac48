"""Every run of an experiment in one compiled program, kept on disk between processes.

``ehdjax simulate`` solves all runs of an experiment with one program: each run's
parameters are one row of a (runs, K) array, its motor program one (2, S) slice of a
(runs, 2, S) array of segment durations and velocities, its save times one row of a
(runs, B) array, and ``jax.lax.map`` solves the rows one after another. The save times
of every run are padded to a common bucketed length B (the next power of two, at least
8) by extra times halfway along the widest gaps, which change nothing (saves come from
the integrator's continuous extension and never force a step end) and are dropped
again. Every motor is a schedule (an approach, with its stop, is one segment), padded to
S segments (a power of two) by holds that end after the run. So an experiment of any
number of runs with up to B save times each is one program, and the same program serves
every later call with the same apparatus structure, grid and buckets.

The program is kept on disk as a ``jax.export`` artifact (``ehdjax._exported``), keyed
by everything it depends on: a later process deserialises it and never imports the
solver at all. Any failure to read or write it falls back to tracing, never to a wrong
result.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ._exported import source_digest
from ._status import status_message

# Output fields of the program, in order (a subset of ``Solution``'s, all arrays).
_FIELDS = ("r", "h", "p", "w", "x0", "force", "valid", "status", "t_final", "num_steps",
           "num_accepted", "num_rejected")
_FORMAT = "ehdjax-simulate-runs-1"


@dataclasses.dataclass(frozen=True)
class RunResult:
    """One run's solution on the host (numpy), with ``Solution``'s attribute names.

    ``ts`` (T,) s; ``r`` (N,) m; ``h``, ``p``, ``w`` (T, N) in m, Pa, m; ``x0``,
    ``force`` (T,) in m, N; ``valid`` (T,); ``status`` (0 finished, 1 minimum-gap floor,
    2 step limit, 3 solver failure); ``t_final`` s; step counts.
    """

    ts: np.ndarray
    r: np.ndarray
    h: np.ndarray
    p: np.ndarray
    w: np.ndarray
    x0: np.ndarray
    force: np.ndarray
    valid: np.ndarray
    status: np.ndarray
    t_final: np.ndarray
    num_steps: np.ndarray
    num_accepted: np.ndarray
    num_rejected: np.ndarray

    @property
    def finished(self) -> bool:
        return int(self.status) == 0

    @property
    def message(self) -> str:
        return status_message(self.status, self.t_final)

    @property
    def h_center(self) -> np.ndarray:
        return self.h[..., 0]

    def gap_at(self, radius: float, time_index: np.ndarray, r_points: np.ndarray):
        """Model gap (m) at measured points: ``ehdjax._sampling.gap_at_points`` in numpy
        (the same formula; jnp on the host would compile a dozen tiny programs, about
        0.5 s per process). ``time_index`` (P,) into ``ts``; ``r_points`` (P,) in m."""
        r = self.r
        j = np.clip(np.searchsorted(r, r_points, side="right") - 1, 0, r.shape[0] - 2)
        lam = (r_points - r[j]) / (r[j + 1] - r[j])
        w = (1.0 - lam) * self.w[time_index, j] + lam * self.w[time_index, j + 1]
        return self.x0[time_index] + r_points**2 / (2.0 * radius) + w


@dataclasses.dataclass(frozen=True)
class FilmSpec:
    """The film model as static structure: a bonded layer or a half-space, elastic or
    Kelvin-Voigt. Its parameters (E Pa, nu, T m, eta_s Pa s) travel as traced values."""

    layer: bool
    kelvin_voigt: bool


def bucket_length(count: int) -> int:
    """Padded number of save times: the next power of two, at least 8."""
    return max(8, 1 << max(0, int(count) - 1).bit_length())


def pad_times(times: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
    """``times`` (s, strictly increasing, last > 0) padded to ``length`` entries.

    Each extra time halves the currently widest interval of [0, last] (between 0 and the
    first time too), so the padded times stay strictly increasing inside the same span.
    Returns (padded times, the index of each original time in them).
    """
    times = np.asarray(times, dtype=np.float64)
    if times.size > length:
        raise ValueError(f"{times.size} save times do not fit a bucket of {length}")
    if not times[-1] > 0:
        raise ValueError("a run needs a save time after t = 0")
    points = list(times)
    original = [True] * len(points)
    while len(points) < length:
        edges = [0.0] + points
        gaps = np.diff(edges)
        i = int(np.argmax(gaps))
        points.insert(i, 0.5 * (edges[i] + edges[i + 1]))
        original.insert(i, False)
    return np.asarray(points), np.flatnonzero(original)


def run_parameters(viscosity, radius, stiffness, segments, initial_gap, young_modulus,
                   poisson_ratio, thickness=None, solid_viscosity=None):
    """One run's parameters (SI units): ``(row, segments)``, the row in the order
    ``_scene_of`` reads it and ``segments`` the motor program (durations s, velocities
    m/s; ``Run.segments``)."""
    row = [viscosity, radius, stiffness, initial_gap, young_modulus, poisson_ratio]
    if thickness is not None:
        row.append(thickness)
    if solid_viscosity is not None:
        row.append(solid_viscosity)
    durations, velocities = (np.asarray(x, dtype=np.float64).reshape(-1) for x in segments)
    return row, (durations, velocities)


def segment_length(count: int) -> int:
    """Padded number of schedule segments: the next power of two."""
    return 1 << max(0, int(count) - 1).bit_length()


def pad_segments(segments, length: int, t_end: float) -> np.ndarray:
    """(2, length): durations then velocities, padded with holds that end long after
    ``t_end`` (s), which change nothing (the motor holds after its program anyway, and a
    segment end past the run's end is no step end)."""
    durations, velocities = segments
    extra = length - durations.size
    hold = 2.0 * max(float(t_end), float(np.sum(durations))) + 1.0
    return np.stack([np.concatenate([durations, np.full(extra, hold)]),
                     np.concatenate([velocities, np.zeros(extra)])])


def _scene_of(film: FilmSpec, row, schedule):
    from ._layer import BondedLayer
    from ._scene import Drive, Fluid, Scene, Schedule, Sphere
    from ._solids import HalfSpace, KelvinVoigt

    elastic = (BondedLayer(row[4], row[5], row[6]) if film.layer
               else HalfSpace(row[4], row[5]))
    solid = KelvinVoigt(elastic, row[-1]) if film.kelvin_voigt else elastic
    drive = Drive(row[2], initial_gap=row[3], schedule=Schedule(schedule[0], schedule[1]))
    return Scene(Fluid(row[0]), Sphere(row[1]), drive, solid)


def _program(film: FilmSpec, grid, options):
    """The traced function: parameters (R, K), schedules (R, 2, S), times (R, B) and
    the grid's half-space influence matrix (N, N_free) -> the runs' fields. The matrix is
    an argument, not a constant baked into the program (``_kernel.matrix_operand``)."""
    import jax

    from ._integrate import SolverOptions, _simulate
    from ._kernel import matrix_operand

    options = SolverOptions() if options is None else options

    def run_all(params, schedules, ts, matrix):
        def one(args):
            row, schedule, t = args
            # _simulate.__wrapped__: traced inline, so the operand is this trace's argument
            sol = _simulate.__wrapped__(_scene_of(film, row, schedule), t, grid, options)
            return tuple(getattr(sol, name) for name in _FIELDS)

        with matrix_operand(grid, matrix):
            return jax.lax.map(one, (params, schedules, ts))

    return run_all


def simulate_runs(film: FilmSpec, rows: Sequence[Sequence[float]],
                  times: Sequence[np.ndarray], grid, options=None,
                  cache: str | os.PathLike | None = None) -> list[RunResult]:
    """Solve several runs with one compiled program.

    Args:
        film: the film model's structure.
        rows: one ``run_parameters`` row per run (SI units).
        times: each run's save times in s (strictly increasing, >= 0, last > 0).
        grid: the ``RadialGrid`` shared by the runs.
        options: ``SolverOptions``; None (default) for the defaults, which keeps a
            cached program from importing the solver at all.
        cache: folder for the exported program (None: trace every time).

    Returns one ``RunResult`` per run, at its own save times.
    """
    from ._config import require_x64

    require_x64()
    length = bucket_length(max(len(t) for t in times))
    padded = [pad_times(t, length) for t in times]
    n_seg = segment_length(max(seg[0].size for _, seg in rows))
    # numpy arguments: the program takes them as they are (a jnp.asarray of each would
    # compile a small program of its own, every process).
    params = np.asarray([row for row, _ in rows], dtype=np.float64)
    schedules = np.stack([pad_segments(seg, n_seg, t[-1]) for (_, seg), t in zip(rows, times)])
    ts = np.stack([p for p, _ in padded])
    args = (params, schedules, ts, _matrix(grid, cache))
    call = _compiled_call(film, grid, options, args, cache)
    out = [np.asarray(x) for x in call(*args)]
    results = []
    for i, (_, keep) in enumerate(padded):
        fields = dict(zip(_FIELDS, (x[i] for x in out)))
        for name in ("h", "p", "w", "x0", "force", "valid"):
            fields[name] = fields[name][keep]
        results.append(RunResult(ts=np.asarray(times[i], dtype=np.float64), **fields))
    return results


def _matrix(grid, cache) -> np.ndarray:
    """The grid's half-space influence matrix, from its cache file when there is one
    (building it takes 0.2 s at N = 241; reading it, a millisecond)."""
    from ._kernel import influence_matrix

    if cache is None:
        return influence_matrix(grid)
    h = hashlib.sha256()
    for part in (_FORMAT, _source_digest(), repr(grid)):
        h.update(part.encode())
        h.update(b"\0")
    path = Path(cache) / "programs" / f"matrix-{h.hexdigest()[:32]}.npy"
    try:
        matrix = np.load(path, allow_pickle=False)
        if matrix.shape == (grid.n, grid.n_free) and matrix.dtype == np.float64:
            return matrix
    except Exception:  # missing, truncated or foreign: build it again
        pass
    matrix = influence_matrix(grid)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.part.npy")
        np.save(tmp, matrix, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        pass  # an unwritable cache only costs the build next time
    return matrix


def _compiled_call(film, grid, options, args, cache):
    """``fn(params, schedules, ts, matrix)``, kept for the process
    (``_exported.program``: a fit solves the same runs again for each force cut) and read
    from the exported program on disk when there is one (``_exported.exported_lower``)."""
    from ._exported import exported_lower, program

    key = (_FORMAT, repr(film), repr(grid), "default" if options is None else repr(options))
    shapes = tuple((tuple(a.shape), str(a.dtype)) for a in args)

    def lower():
        with _callback_free():
            return exported_lower(lambda: _program(film, grid, options), args, key, cache)

    return program(("runs",) + key + (shapes, None if cache is None else str(cache)), lower)


def _callback_free():
    """equinox's checks in their callback-free form while the program is traced (see
    ``_integrate._checks_without_callbacks``). The commands set ``EQX_ON_ERROR=nan``
    before equinox loads, which already is that form: then nothing needs importing."""
    import contextlib

    if os.environ.get("EQX_ON_ERROR") == "nan":
        return contextlib.nullcontext()
    from ._integrate import _checks_without_callbacks

    return _checks_without_callbacks()


def _source_digest() -> str:
    """Digest of ehdjax's own source: an edited solver never loads an old program."""
    return source_digest(Path(__file__).parent)
