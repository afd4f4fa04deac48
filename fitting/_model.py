"""The residual model: every profiled run solved at a parameter vector, as one program.

Residuals are ``h_model - h_measured`` in nm at every measured point of every run, one
padded (R, P) array. Runs are padded to common shapes and solved one after the other by
``lax.map`` inside one compiled function, so a fit compiles one program per (model,
grid, tolerance), whatever its runs, and the persistent cache keeps it across processes.

Three programs share one per-run residual function (``Model.jacobian``, ``.residuals``,
``.losses``):
- theta -> (loss, r, J), the Jacobian by forward mode (few parameters, many residuals);
  each run is differentiated only along the material parameters and its own h00 offset,
  so R runs cost 3 tangents each, not 2 + R;
- theta -> (loss, r), no derivatives (the numerical check's refined grids);
- (K, n_theta) thetas -> (K,) losses in one call (the start scans).
Each is kept on disk as a ``jax.export`` artifact (``ehdjax._exported``) when a cache
folder is given. A failed solve anywhere makes the loss +inf (and zeroes r and J), never
NaN.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import ehdjax as ej
from ehdjax._experiment import ExperimentError
from ehdjax._layout import experiment_grid as grid_for
from ehdjax._layout import run_sampling as sampling_for
from ehdjax._sampling import gap_at_points

from ._parameters import Layout

# A run without a motor stop gets one far beyond any experiment (s).
_NO_STOP_S = 1e12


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
        """The film: elastic, or Kelvin-Voigt with retardation time ``tau`` (s)."""
        if self.layered:
            elastic = ej.BondedLayer(young_modulus, apparatus.poisson, apparatus.thickness)
        else:
            elastic = ej.HalfSpace(young_modulus, apparatus.poisson)
        return ej.KelvinVoigt(elastic, tau * young_modulus) if viscoelastic else elastic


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
        return Apparatus(*(jnp.asarray(float(x)) for x in (
            experiment.viscosity_Pa_s, experiment.radius_m, experiment.stiffness_N_per_m,
            experiment.poisson_ratio, thickness)))


class Batch(NamedTuple):
    """Runs padded to common shapes; every field has a leading run axis."""

    velocity: jax.Array  # (R,) m/s
    h00: jax.Array  # (R,) m, the starting estimate
    t_stop: jax.Array  # (R,) s
    times: jax.Array  # (R, T) s
    time_index: jax.Array  # (R, P)
    r: jax.Array  # (R, P) m
    h: jax.Array  # (R, P) m
    mask: jax.Array  # (R, P) 1 for real points, 0 for padding


def make_batch(runs) -> Batch:
    """Pad the runs' save times and points to common lengths (padding is masked).

    Save times are padded as the commands pad theirs (``ehdjax._batch``: bucketed to a
    power of two, extra times inside the run's span), so that shapes, and with them the
    compiled programs, repeat across data sets.
    """
    from ehdjax._batch import bucket_length, pad_times

    samplings = [sampling_for(run, 1.0) for run in runs]
    n_t = bucket_length(max(s.times.size for s in samplings))
    n_p = bucket_length(max(s.r_m.size for s in samplings))
    padded = []
    for run, s in zip(runs, samplings):
        if not s.times[-1] > 0:
            raise ExperimentError(f"{run.profiles_path}: every profile is at t = 0; a fit "
                                  "needs profiles after the motor started")
        padded.append(pad_times(s.times, n_t))

    def pad(x, fill=0.0):
        return np.concatenate([x, np.full(n_p - x.size, fill, dtype=x.dtype)])

    return Batch(
        velocity=jnp.asarray([run.velocity_m_per_s for run in runs]),
        h00=jnp.asarray([run.initial_gap_m for run in runs]),
        t_stop=jnp.asarray([_NO_STOP_S if run.motor_stop_s is None else run.motor_stop_s
                            for run in runs]),
        times=jnp.asarray(np.stack([t for t, _ in padded])),
        time_index=jnp.asarray(np.stack([pad(keep[s.time_index], 0)
                                         for s, (_, keep) in zip(samplings, padded)])),
        r=jnp.asarray(np.stack([pad(s.r_m) for s in samplings])),
        h=jnp.asarray(np.stack([pad(s.h_m) for s in samplings])),
        mask=jnp.asarray(np.stack([pad(np.ones(s.r_m.size)) for s in samplings])),
    )


class Tolerance(NamedTuple):
    """The solver settings of a residual program (static; ``SolverOptions`` is built only
    when a program is traced, so that a cached program never imports the solver)."""

    rtol: float
    unroll_stages: bool = False

    def options(self):
        return ej.SolverOptions(rtol=self.rtol, atol=self.rtol, adjoint="forward",
                                unroll_stages=self.unroll_stages)


def _run_residuals(structure: Structure, viscoelastic: bool, grid, tolerance: Tolerance):
    """``f(apparatus, log_e, tau, offset_nm, run) -> (res_nm (P,), ok)`` for one run."""
    options = tolerance.options()

    def f(app, log_e, tau, offset, run):
        v, h00, t_stop, times, idx, r, h, mask = run
        scene = ej.Scene(
            fluid=ej.Fluid(app.viscosity),
            sphere=ej.Sphere(app.radius),
            drive=ej.Drive(app.stiffness, v, h00 + 1e-9 * offset, t_stop),
            solid=structure.solid(app, jnp.exp(log_e), tau, viscoelastic),
        )
        sol = ej.simulate(scene, times, grid, options)
        model = gap_at_points(sol, app.radius, idx, r)
        ok = sol.status == 0
        return jnp.where(ok, (model - h) * 1e9 * mask, jnp.nan), ok

    return f


def _finish(res, ok, jac=None):
    """Loss and flat residuals; a failed or non-finite evaluation is loss = inf."""
    r_flat = res.reshape(-1)
    good = jnp.all(ok) & jnp.all(jnp.isfinite(r_flat))
    if jac is not None:
        good = good & jnp.all(jnp.isfinite(jac))
    loss = jnp.where(good, jnp.sum(jnp.where(good, r_flat, 0.0) ** 2), jnp.inf)
    out = (loss, jnp.where(good, r_flat, 0.0))
    return out if jac is None else out + (jnp.where(good, jac, 0.0),)


def _residual_program(structure: Structure, layout: Layout, grid, options):
    """``(evaluate, losses)``, plain functions of (theta, batch, apparatus, fixed) with
    batch and apparatus as tuples (what ``jax.export`` serialises)."""
    f = _run_residuals(structure, layout.viscoelastic, grid, options)

    def residuals(theta, batch, app, fixed):
        batch, app = Batch(*batch), Apparatus(*app)
        log_e, tau, offsets = layout.unpack(theta, fixed, batch.velocity.shape[0])
        return jax.lax.map(lambda a: f(app, log_e, tau, a[-1], a[:-1]),
                           tuple(batch) + (offsets,))

    def evaluate(theta, batch, app, fixed):
        return _finish(*residuals(theta, batch, app, fixed))

    def losses(thetas, batch, app, fixed):
        return jax.lax.map(lambda th: _finish(*residuals(th, batch, app, fixed))[0], thetas)

    return evaluate, losses


def _jacobian_program(structure: Structure, layout: Layout, grid, options):
    """``evaluate(theta, batch, apparatus, fixed) -> (loss, r, J)``, a plain function."""
    f = _run_residuals(structure, layout.viscoelastic, grid, options)
    n_material = layout.n_material
    onehot = np.zeros((layout.n_runs, len(layout.free_gap_runs)))
    for col, run_index in enumerate(layout.free_gap_runs):
        onehot[run_index, col] = 1.0

    def evaluate(theta, batch, app, fixed):
        batch, app = Batch(*batch), Apparatus(*app)
        n_runs = batch.velocity.shape[0]
        _, _, offsets = layout.unpack(theta, fixed, n_runs)

        def one(args):
            run, offset = args[:-1], args[-1]

            def g(free, off):
                full = jnp.concatenate([free, theta[n_material:]])
                log_e, tau, _ = layout.unpack(full, fixed, n_runs)
                res, ok = f(app, log_e, tau, off, run)
                return res, (res, ok)

            (j_mat, j_off), (res, ok) = jax.jacfwd(g, argnums=(0, 1), has_aux=True)(
                theta[:n_material], offset)
            return res, ok, j_mat, j_off

        res, ok, j_mat, j_off = jax.lax.map(one, tuple(batch) + (offsets,))
        # Material columns, then one h00 column per free run (zero for the others).
        j_gap = j_off[:, :, None] * jnp.asarray(onehot)[:, None, :]
        jac = jnp.concatenate([j_mat, j_gap], axis=2).reshape(-1, theta.shape[0])
        return _finish(res, ok, jac)

    return evaluate


def _without_callbacks():
    """equinox's checks in their callback-free form while a program is traced. The
    commands set ``EQX_ON_ERROR=nan`` before equinox loads, which already is that form:
    then nothing (not even the solver) needs importing here."""
    if os.environ.get("EQX_ON_ERROR") == "nan":
        return contextlib.nullcontext()
    from ehdjax._integrate import _checks_without_callbacks

    return _checks_without_callbacks()


# Compiled programs of this process, by (kind, structure, layout, grid, options, shapes,
# cache): a fit calls each many times, and the tests run many fits.
_COMPILED: dict = {}


def _compiled(kind: str, structure, layout, grid, options, args, cache):
    from ehdjax._exported import exported_jit

    shapes = tuple(jax.tree_util.tree_leaves(jax.tree_util.tree_map(
        lambda a: (tuple(a.shape), str(a.dtype)), args)))
    key = (kind, structure, layout, grid, options, shapes, cache)
    if key not in _COMPILED:
        def make():
            if kind == "jacobian":
                return _jacobian_program(structure, layout, grid, options)
            return _residual_program(structure, layout, grid, options)[kind == "losses"]

        _COMPILED[key] = exported_jit(make, args, key[:-1], cache,
                                      sources=[Path(__file__).parent])
    return _COMPILED[key]


class Model:
    """The residual model of one experiment's runs on one grid and tolerance.

    ``fixed`` holds the values of parameters that are not free (log E, tau or eta_s: see
    ``Layout.unpack``); ``cache`` a folder for the compiled programs (``_exported``), or
    None. Calls run outside any trace and return numpy values.
    """

    def __init__(self, experiment, layout: Layout, batch: Batch, fixed, grid, options,
                 cache=None):
        self.experiment, self.layout, self.batch, self.grid, self.options = (
            experiment, layout, batch, grid, options)
        self.structure = Structure(experiment.thickness_m is not None)
        self.apparatus = Apparatus.of(experiment)
        self.fixed = jnp.asarray(fixed, dtype=jnp.float64)
        self.cache = cache
        self.evaluation_times: list[float] = []

    def jacobian(self, theta):
        """(loss nm^2, residuals (R*P,) nm, Jacobian (R*P, n_theta))."""
        return self._call("jacobian", jnp.asarray(theta, dtype=jnp.float64))

    def residuals(self, theta):
        """(loss nm^2, residuals (R*P,) nm)."""
        return self._call("residuals", jnp.asarray(theta, dtype=jnp.float64))

    def losses(self, thetas):
        """Losses (K,) of K parameter vectors (K, n_theta), in one compiled call."""
        return self._call("losses", jnp.asarray(thetas, dtype=jnp.float64))[0]

    def _call(self, kind, theta):
        start = time.perf_counter()
        args = (theta, tuple(self.batch), tuple(self.apparatus), self.fixed)
        # The whole program traces without host callbacks, so the persistent cache
        # can keep it (derivative rules are traced after simulate returns).
        with _without_callbacks():
            program = _compiled(kind, self.structure, self.layout, self.grid, self.options,
                                args, self.cache)
            out = jax.block_until_ready(program(*args))
        self.evaluation_times.append(time.perf_counter() - start)
        out = out if isinstance(out, tuple) else (out,)
        return tuple(float(o) if o.ndim == 0 else np.asarray(o) for o in out)
