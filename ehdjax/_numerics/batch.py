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

The program is kept on disk as a ``jax.export`` artifact (``ehdjax._numerics.programs``), keyed
by everything it depends on: a later process deserialises it and never imports the
solver at all. Any failure to read or write it falls back to tracing, never to a wrong
result.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .._physics.parameters import FilmSpec, scene_of
from .._physics.precision import require_x64
from .callbacks import checks_without_callbacks
from .programs import PACKAGE_DIR, source_digest
from .solution import Solution

# Output fields of the program, in order (a subset of ``Solution``'s, all arrays).
_FIELDS = ("r", "h", "p", "w", "x0", "force", "valid", "status", "t_final", "num_steps",
           "num_accepted", "num_rejected")
_FORMAT = "ehdjax-simulate-runs-1"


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


def _program(film: FilmSpec, grid, options):
    """The traced function: parameters (R, K), schedules (R, 2, S), times (R, B) and
    the grid's half-space influence matrix (N, N_free) -> the runs' fields. The matrix is
    an argument, not a constant baked into the program (``_physics.kernel.matrix_operand``)."""
    import jax

    from .integrate import SolverOptions, _simulate
    from .._physics.kernel import matrix_operand

    options = SolverOptions() if options is None else options

    def run_all(params, schedules, ts, matrix):
        def one(args):
            row, schedule, t = args
            # _simulate.__wrapped__: traced inline, so the operand is this trace's argument
            sol = _simulate.__wrapped__(scene_of(film, row, schedule), t, grid, options)
            return tuple(getattr(sol, name) for name in _FIELDS)

        with matrix_operand(grid, matrix):
            return jax.lax.map(one, (params, schedules, ts))

    return run_all


def simulate_runs(film: FilmSpec, rows: Sequence[Sequence[float]],
                  times: Sequence[np.ndarray], grid, options=None,
                  cache: str | os.PathLike | None = None) -> list[Solution]:
    """Solve several runs with one compiled program.

    Args:
        film: the film model's structure.
        rows: one ``ehdjax._physics.parameters.run_parameters`` row per run (SI).
        times: each run's save times in s (strictly increasing, >= 0, last > 0).
        grid: the ``RadialGrid`` shared by the runs.
        options: ``SolverOptions``; None (default) for the defaults, which keeps a
            cached program from importing the solver at all.
        cache: folder for the exported program (None: trace every time).

    Returns one ``Solution`` (numpy arrays) per run, at its own save times.
    """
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
        results.append(Solution(ts=np.asarray(times[i], dtype=np.float64), **fields))
    return results


def _matrix(grid, cache) -> np.ndarray:
    """The grid's half-space influence matrix, from its cache file when there is one
    (building it takes 0.2 s at N = 241; reading it, a millisecond)."""
    from .._physics.kernel import influence_matrix

    if cache is None:
        return influence_matrix(grid)
    h = hashlib.sha256()
    for part in (_FORMAT, source_digest(PACKAGE_DIR), repr(grid)):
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
    (``programs.program``: a fit solves the same runs again for each force cut) and read
    from the exported program on disk when there is one (``programs.exported_lower``)."""
    from .programs import exported_lower, program

    key = (_FORMAT, repr(film), repr(grid), "default" if options is None else repr(options))
    shapes = tuple((tuple(a.shape), str(a.dtype)) for a in args)

    def lower():
        with checks_without_callbacks():
            return exported_lower(lambda: _program(film, grid, options), args, key, cache)

    return program(("runs",) + key + (shapes, None if cache is None else str(cache)), lower)
