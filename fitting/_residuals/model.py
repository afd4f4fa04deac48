"""The residual model: every measured run solved at a parameter vector, as one program.

Residuals are ``h_model - h_measured`` at every measured profile point and
``F_model - F_measured`` at every measured force of every run, one padded (R, P + Q)
array, each data type multiplied by its weight (``Batch.weights``: residual units per m
and per N, so that each type counts by its own noise; profiles alone are in nm). Runs are padded to common shapes and solved one after the other by
``lax.map`` inside one compiled function, so a fit compiles one program per (model,
grid, tolerance), whatever its runs, and the persistent cache keeps it across processes.

Three programs share one per-run residual function (``Model.jacobian``, ``.residuals``,
``.losses``):
- theta -> (loss, r, J), the Jacobian by forward mode (few parameters, many residuals);
  each run is differentiated only along the material parameters and its own h00 offset,
  so R runs cost 3 tangents each, not 2 + R; its apex (line and image runs) moves only
  where the solution is sampled, so its two columns are the derivative of the sampling
  alone, at the solution already computed (no tangent through the solve); an apex per
  frame (``apex = "per_frame"``) moves only its own frame's points, so two tangents of
  the sampling still give every frame's columns (each point's derivative along its own
  apex, scattered to its frame's column);
- theta -> (loss, r), no derivatives (the numerical check's refined grids);
- (K, n_theta) thetas -> (K,) losses in one call (the start scans).
Each is kept on disk as a ``jax.export`` artifact (``ehdjax.internal.program``) when a cache
folder is given, and ``Model.prepare`` builds one in the background ahead of its use. A
failed solve anywhere makes the loss +inf (and zeroes r and J), never NaN.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import ehdjax as ej
from ehdjax.internal import (MODEL_GAP_FLOOR_M, FilmSpec, checks_without_callbacks,
                             gap_at_squared, scene_of)

from .batch import _FRAME, Apparatus, Batch, ResponseData, ResponseSpec, Structure
from .parameters import Layout


def _response_residuals(structure: "Structure", viscoelastic: bool, spec: ResponseSpec,
                        shifted: bool):
    """``g(apparatus, log_e, tau, distances_nm, resp) -> (2K,)``: (G*_model -
    G*_measured), real parts then imaginary parts, in residual units; ``shifted``: the
    points' gaps move by each run's distance offset (nm, ``Layout.distances``), which a
    half-space's factorisation allows (its matrices do not depend on the gap)."""
    import equinox as eqx

    model = spec.model()

    def g(app, log_e, tau, distances, resp):
        resp = ResponseData(*resp)
        contact = ej.Contact(ej.Fluid(app.viscosity), ej.Sphere(app.radius),
                             structure.solid(app, jnp.exp(log_e), tau, viscoelastic))
        moved = model
        if shifted:
            moved = eqx.tree_at(lambda m: m.gaps_m, model,
                                model.gaps_m - 1e-9 * distances[resp.run_index])
        big_g = moved(contact, resp.frequencies)
        return jnp.concatenate([jnp.real(big_g) - resp.g_real,
                                jnp.imag(big_g) - resp.g_imag]) * resp.weight

    return g


class Tolerance(NamedTuple):
    """The solver settings of a residual program (static; ``SolverOptions`` is built only
    when a program is traced, so that a cached program never imports the solver)."""

    rtol: float
    unroll_stages: bool = False
    min_gap_m: float = MODEL_GAP_FLOOR_M  # the runs' floor (``SolverOptions.min_gap_m``)

    def options(self):
        return ej.SolverOptions(rtol=self.rtol, atol=self.rtol, adjoint="forward",
                                unroll_stages=self.unroll_stages, min_gap_m=self.min_gap_m)


def _run_residuals(structure: Structure, viscoelastic: bool, grid, tolerance: Tolerance):
    """``(solve, sample)`` for one run: ``solve(apparatus, log_e, tau, offset_nm, run)
    -> Solution``, and ``sample(apparatus, sol, apex_um (P, 2), run, weights) -> (res
    (P + Q,), ok, fields)``: the profile residuals (the model at r = |(x, y) - apex|,
    each point's apex its own: ``apex_um[frame]`` of the run's (F, 2) slots),
    then the force residuals, each in residual units; ``fields`` the model itself,
    ``Fields`` (for plots; a program that does not return them never computes them)."""
    options = tolerance.options()

    def solve(app, log_e, tau, offset, run):
        h00, schedule, times = run[:3]
        e = jnp.exp(log_e)
        row = [app.viscosity, app.radius, app.stiffness, h00 + 1e-9 * offset, e, app.poisson]
        if structure.layered:
            row.append(app.thickness)
        if viscoelastic:
            row.append(tau * e)
        spec = FilmSpec(layer=structure.layered, kelvin_voigt=viscoelastic)
        return ej.simulate(scene_of(spec, row, schedule), times, grid, options)

    def sample(app, sol, apex, run, weights):
        _, _, _, idx, x, y, _, h, mask, f_idx, force, f_mask, basis = run
        # The square of the distance from the apex: the gap is smooth in it (r = 0 too).
        r2 = (x - 1e-6 * apex[:, 0]) ** 2 + (y - 1e-6 * apex[:, 1]) ** 2
        gaps = gap_at_squared(sol, app.radius, idx, r2)
        res_f = (sol.force[f_idx] - force) * weights[1] * f_mask
        res = jnp.concatenate([(gaps - h) * weights[0] * mask,
                               res_f - basis @ (basis.T @ res_f)])
        ok = sol.status == 0
        return jnp.where(ok, res, jnp.nan), ok, Fields(gaps, sol.h[:, 0], sol.force, sol.valid)

    return solve, sample


class Fields(NamedTuple):
    """The model of one run at its padded save times (T,) and points (P,), SI units."""

    gaps: jax.Array  # (P,) m, the model gap at each measured profile point
    central_gap: jax.Array  # (T,) m
    force: jax.Array  # (T,) N
    valid: jax.Array  # (T,) whether the solve reached that time


def _per_run(batch: Batch):
    """The fields of ``batch`` mapped over runs (all but the weights), in ``f``'s order."""
    return tuple(batch)[:-1]


def _finish(res, ok, jac=None):
    """Loss and flat residuals; a failed or non-finite evaluation is loss = inf."""
    r_flat = res.reshape(-1)
    good = jnp.all(ok) & jnp.all(jnp.isfinite(r_flat))
    if jac is not None:
        good = good & jnp.all(jnp.isfinite(jac))
    loss = jnp.where(good, jnp.sum(jnp.where(good, r_flat, 0.0) ** 2), jnp.inf)
    out = (loss, jnp.where(good, r_flat, 0.0))
    return out if jac is None else out + (jnp.where(good, jac, 0.0),)


def _residual_program(structure: Structure, layout: Layout, grid, options, spec):
    """``(evaluate, losses)``, plain functions of (theta, batch, apparatus, fixed, resp)
    with batch, apparatus and resp as tuples (what ``jax.export`` serialises); an empty
    batch (no time-domain run) or resp (no response run) contributes nothing."""
    solve, sample = _run_residuals(structure, layout.viscoelastic, grid, options)
    g = None if spec is None else _response_residuals(
        structure, layout.viscoelastic, spec, bool(layout.free_distance_runs))

    def one(app, log_e, tau, args, weights):
        run, offset, apex = args[:-2], args[-2], args[-1]
        sol = solve(app, log_e, tau, offset, run)
        return sample(app, sol, apex[run[_FRAME]], run, weights)[:2]

    def residuals(theta, batch, app, fixed, resp):
        app = Apparatus(*app)
        parts, ok = [], jnp.asarray(True)
        log_e, tau, offsets = layout.unpack(theta, fixed, layout.n_runs)
        if batch:
            batch = Batch(*batch)
            res, run_ok = jax.lax.map(
                lambda a: one(app, log_e, tau, a, batch.weights),
                _per_run(batch) + (offsets, layout.apex(theta)))
            parts.append(res.reshape(-1))
            ok = ok & jnp.all(run_ok)
        if g is not None:
            parts.append(g(app, log_e, tau, layout.distances(theta), resp))
        return jnp.concatenate(parts), ok

    def evaluate(theta, batch, app, fixed, resp):
        return _finish(*residuals(theta, batch, app, fixed, resp))

    def losses(thetas, batch, app, fixed, resp):
        return jax.lax.map(lambda th: _finish(*residuals(th, batch, app, fixed, resp))[0],
                           thetas)

    return evaluate, losses


def _jacobian_program(structure: Structure, layout: Layout, grid, options, spec):
    """``evaluate(theta, batch, apparatus, fixed, resp) -> (loss, r, J, fields)``, the
    ``fields`` those of ``Fields``, each with a leading run axis (an empty tuple without
    time-domain runs): a plain tuple, as ``jax.export`` serialises it."""
    solve, sample = _run_residuals(structure, layout.viscoelastic, grid, options)
    g = None if spec is None else _response_residuals(
        structure, layout.viscoelastic, spec, bool(layout.free_distance_runs))
    n_material, n_distance = layout.n_material, len(layout.free_distance_runs)
    onehot, apex_column = _columns(layout)
    n_apex = len(layout.free_apex)

    def evaluate(theta, batch, app, fixed, resp):
        app = Apparatus(*app)
        n_runs = layout.n_runs
        _, _, offsets = layout.unpack(theta, fixed, n_runs)

        def material(free):
            full = jnp.concatenate([free, theta[n_material:]])
            log_e, tau, _ = layout.unpack(full, fixed, n_runs)
            return log_e, tau

        res_parts, jac_parts, ok, fields = [], [], jnp.asarray(True), ()
        if batch:
            batch = Batch(*batch)

            def one(args):
                run, offset, apex, columns = args[:-3], args[-3], args[-2], args[-1]
                at = apex[run[_FRAME]]  # (P, 2): each point's own apex

                def h(free, off):
                    log_e, tau = material(free)
                    sol = solve(app, log_e, tau, off, run)
                    res, run_ok, fields = sample(app, sol, at, run, batch.weights)
                    return res, (res, run_ok, fields, sol)

                (j_mat, j_off), (res, run_ok, fields, sol) = jax.jacfwd(
                    h, argnums=(0, 1), has_aux=True)(theta[:n_material], offset)
                if not n_apex:
                    return res, run_ok, j_mat, j_off, jnp.zeros(res.shape + (0,)), fields
                # The apex moves only where the (primal) solution is sampled, and each
                # point only with its own apex: one shift of every point's apex along x
                # (then y) gives each point's derivative along its own (P + Q, 2), which
                # goes to its frame's column (force rows: 0).
                d = jax.jacfwd(lambda shift: sample(app, sol, at + shift, run,
                                                    batch.weights)[0])(jnp.zeros(2))
                n_q = res.shape[0] - at.shape[0]
                slot = jnp.concatenate([run[_FRAME], jnp.zeros(n_q, dtype=run[_FRAME].dtype)])
                col = columns[:, slot]  # (2, P + Q)
                hit = col[:, :, None] == jnp.arange(n_apex)  # (2, P + Q, n_apex)
                j_apex = jnp.einsum("pa,apk->pk", d, hit.astype(d.dtype))
                return res, run_ok, j_mat, j_off, j_apex, fields

            res, run_ok, j_mat, j_off, j_apex, fields = jax.lax.map(
                one, _per_run(batch) + (offsets, layout.apex(theta),
                                        jnp.asarray(apex_column)))
            # Material columns, then one h00 column per free run (zero for the others),
            # then each free apex coordinate's, then the response runs' distance offsets
            # (no time-domain run has one).
            j_gap = j_off[:, :, None] * jnp.asarray(onehot)[:, None, :]
            j_none = jnp.zeros(j_gap.shape[:2] + (n_distance,))
            res_parts.append(res.reshape(-1))
            jac_parts.append(jnp.concatenate([j_mat, j_gap, j_apex, j_none], axis=2)
                             .reshape(-1, theta.shape[0]))
            ok = ok & jnp.all(run_ok)
        if g is not None:
            r, j = _response_jacobian(g, layout, material, theta, app, resp)
            res_parts.append(r)
            jac_parts.append(j)
        return _finish(jnp.concatenate(res_parts), ok, jnp.concatenate(jac_parts)) + (
            tuple(fields),)

    return evaluate


def _columns(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """Where each run's parameters sit in the Jacobian: (R, G) one-hot of each run's free
    h00 column (zero rows for held runs), and (R, 2, F) the column within the apex block
    of each run's apex coordinate in each frame slot (-1: held)."""
    onehot = np.zeros((layout.n_runs, len(layout.free_gap_runs)))
    for col, run_index in enumerate(layout.free_gap_runs):
        onehot[run_index, col] = 1.0
    apex_column = np.full((layout.n_runs, 2, layout.n_apex_frames), -1, dtype=np.int64)
    for col, (run_index, axis, frame) in enumerate(layout.free_apex):
        apex_column[run_index, axis, frame] = col
    return onehot, apex_column


def _response_jacobian(g, layout: Layout, material, theta, app, resp):
    """The response points' residuals (2K,) and Jacobian (2K, n_theta): forward mode
    along the material parameters and the distance offsets, zero along the time-domain
    runs' h00 and apexes. ``material(free) -> (log_e, tau)``."""
    n_material, start = layout.n_material, layout.distance_start

    def k(x):  # the material parameters, then the distance offsets
        free = x[:n_material]
        moved = jnp.concatenate([theta[:start], x[n_material:]])
        r = g(app, *material(free), layout.distances(moved), resp)
        return r, r

    x = jnp.concatenate([theta[:n_material], theta[start:]])
    j_x, r = jax.jacfwd(k, has_aux=True)(x)
    return r, jnp.concatenate([j_x[:, :n_material], jnp.zeros((r.shape[0], start - n_material)),
                               j_x[:, n_material:]], axis=1)


def _compiled(kind: str, structure, layout, grid, options, spec, args, cache,
              background: bool = False):
    """The compiled program of ``kind`` for ``args``, kept for the process
    (``ehdjax.internal.program``): a fit calls each many times, the tests run many
    fits, and a fit builds the programs it needs next in the background (``prepare``)."""
    from ehdjax.internal import exported_lower, program

    inputs = _program_inputs(kind, structure, layout, grid, options, spec, args, cache)

    def lower():
        # The whole program is traced without host callbacks, so that the persistent
        # cache can keep it.
        with checks_without_callbacks():
            return exported_lower(**inputs)

    return program(("fitting",) + inputs["key"] + (cache,), lower, background)


def _shapes(args) -> tuple:
    return tuple(jax.tree_util.tree_leaves(jax.tree_util.tree_map(
        lambda a: (tuple(a.shape), str(a.dtype)), args)))


def _program_inputs(kind: str, structure, layout, grid, options, spec, args, cache) -> dict:
    """``exported_lower``'s arguments for the program of ``kind``."""

    def make():
        if kind == "jacobian":
            return _jacobian_program(structure, layout, grid, options, spec)
        return _residual_program(structure, layout, grid, options, spec)[kind == "losses"]

    return dict(make_fn=make, example_args=args,
                key=(kind, structure, layout, grid, options, spec, _shapes(args)),
                cache=cache, sources=[Path(__file__).parent])


class Model:
    """The residual model of one experiment's runs on one grid and tolerance.

    ``fixed`` holds the values of parameters that are not free (log E, tau or eta_s: see
    ``Layout.unpack``); ``cache`` a folder for the compiled programs
    (``ehdjax.internal.program``), or None. Calls run outside any trace and return numpy
    values.
    """

    def __init__(self, experiment, layout: Layout, batch: Batch | None, fixed, grid, options,
                 cache=None, response: tuple | None = None, lanes=None):
        self.experiment, self.layout, self.batch, self.grid, self.options = (
            experiment, layout, batch, grid, options)
        # ``fitting._maps.lanes.Lanes`` when this fit is one lane of many (a force map): every
        # evaluation then goes in one call with the other lanes' (None: alone).
        self.lanes = lanes
        # (ResponseSpec, ResponseData) of the response runs, or None
        self.spec, self.response = (None, ()) if response is None else (
            response[0], tuple(response[1]))
        self.structure = Structure(experiment.thickness_m is not None)
        self.apparatus = Apparatus.of(experiment)
        self.fixed = np.asarray(fixed, dtype=np.float64)
        self.cache = cache
        self.evaluation_times: list[float] = []
        self._fields: dict = {}  # theta bytes -> the jacobian program's fields there

    def jacobian(self, theta):
        """(loss, residuals (R * (P + Q) + 2 K,), Jacobian (.., n_theta)), residual
        units (nm for profiles). The model's ``Fields`` at the last few theta evaluated
        are kept (``fields``)."""
        theta = np.asarray(theta, dtype=np.float64)
        *out, fields = self._call("jacobian", theta)
        self._fields[theta.tobytes()] = tuple(np.asarray(x) for x in fields)
        while len(self._fields) > 4:
            del self._fields[next(iter(self._fields))]
        return tuple(out)

    def fields(self, theta) -> list[Fields]:
        """The model of each time-domain run at ``theta`` (``Fields`` of numpy arrays, at
        the batch's padded times and points): kept from ``jacobian`` at that theta (a
        fit's last evaluation is its optimum), else evaluated once more."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.tobytes() not in self._fields:
            self.jacobian(theta)
        stacked = self._fields[theta.tobytes()]
        if not stacked:
            return []
        return [Fields(*(x[i] for x in stacked)) for i in range(len(stacked[0]))]

    def probe_jacobian(self, theta):
        """(residuals, Jacobian) as ``jacobian``'s, with no baseline projected out of the
        force residuals: those of the probe's force alone, from which the baseline's
        coefficients and their errors follow (``fitting._statistics.baseline``)."""
        theta = np.asarray(theta, dtype=np.float64)
        _, res, jac, _ = self._call("jacobian", theta, self.batch.without_baseline())
        return res, jac

    def residuals(self, theta, probe: bool = False):
        """(loss, residuals (R * (P + Q) + 2 K,)), residual units; ``probe``: with no
        baseline projected out (``probe_jacobian``)."""
        batch = self.batch.without_baseline() if probe and self.batch is not None else None
        return self._call("residuals", np.asarray(theta, dtype=np.float64), batch)

    def project(self, residuals) -> np.ndarray:
        """Flat residuals with each run's baseline projected off its force residuals, as
        the programs do (``Batch.baseline``)."""
        residuals = np.array(residuals, dtype=np.float64)
        if self.batch is None:
            return residuals
        basis = np.asarray(self.batch.baseline)
        n_runs, q = basis.shape[:2]
        width = int(np.asarray(self.batch.mask).shape[1]) + q
        head = residuals[:n_runs * width].reshape(n_runs, width)
        force = head[:, width - q:]
        head[:, width - q:] = force - np.einsum("rqk,rk->rq", basis,
                                               np.einsum("rqk,rq->rk", basis, force))
        residuals[:n_runs * width] = head.reshape(-1)
        return residuals

    def losses(self, thetas):
        """Losses (K,) of K parameter vectors (K, n_theta), in one compiled call."""
        return self._call("losses", np.asarray(thetas, dtype=np.float64))[0]

    def prepare(self, kind: str, count: int | None = None) -> None:
        """Start building the program of ``kind`` ("jacobian", "residuals", or "losses"
        of ``count`` parameter vectors) in the background, where programs may be
        traced there (``ehdjax.internal.can_build_in_background``); the first call of
        that kind then waits for it instead of building its own."""
        from ehdjax.internal import can_build_in_background

        # A lane's programs are built where the lanes meet (``Lanes.call``).
        if self.lanes is None and can_build_in_background():
            shape = (self.layout.size,) if count is None else (count, self.layout.size)
            _compiled(kind, self.structure, self.layout, self.grid, self.options,
                      self.spec, self._args(np.zeros(shape)), self.cache, background=True)

    def _args(self, theta, batch=None):
        batch = self.batch if batch is None else batch
        batch = () if batch is None else tuple(batch)
        return (theta, batch, tuple(self.apparatus), self.fixed, self.response)

    def _call(self, kind, theta, batch=None):
        start = time.perf_counter()
        args = self._args(theta, batch)
        if self.lanes is not None:
            out = self.lanes.call(_program_inputs(
                kind, self.structure, self.layout, self.grid, self.options, self.spec,
                args, self.cache), args)
        else:
            program = _compiled(kind, self.structure, self.layout, self.grid, self.options,
                                self.spec, args, self.cache)
            out = jax.block_until_ready(program(*args))
        self.evaluation_times.append(time.perf_counter() - start)
        out = out if isinstance(out, tuple) else (out,)
        return tuple(o if isinstance(o, tuple) else float(o) if o.ndim == 0 else np.asarray(o)
                     for o in out)
