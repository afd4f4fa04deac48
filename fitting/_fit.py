"""Joint fit of E, the film viscosity eta_s and each run's h00 to measured gap profiles.

The residuals ``h_model - h_measured`` (nm) of all runs are one vector; the free
parameters live in unconstrained form (log E, log eta_s, and h00 offsets in nm); the
Jacobian comes from forward-mode differentiation through the whole simulation (few
parameters, many residuals), and a Levenberg-Marquardt step (an optax transformation,
``_gauss_newton``) moves them. Runs are padded to common shapes and solved one after the
other by ``lax.map`` inside one compiled function, so a fit compiles once.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import ehdjax as ej
from ehdjax._experiment import Experiment
from ehdjax._integrate import _checks_without_callbacks
from ehdjax._runs import grid_for, sampling_for
from ehdjax._sampling import gap_at_points

from ._gauss_newton import adjust_damping, levenberg_marquardt

# A run without a motor stop gets one far beyond any experiment (s).
_NO_STOP_S = 1e12
# Relative standard error beyond which a parameter is reported as not identifiable.
_IDENTIFIABLE_REL_ERR = 0.5


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """What is free, where to start, how finely to solve, when to stop.

    Attributes:
        fit_young_modulus: fit E (else hold it at ``young_modulus_start``).
        fit_solid_viscosity: fit the Kelvin-Voigt eta_s; False with no start value
            means an elastic film.
        fit_initial_gap: fit each run's h00 as a nuisance parameter; None (default)
            frees it for the runs whose file does not give ``initial_gap_nm``.
        young_modulus_start: Pa; None scans 1 kPa..1 GPa for the best elastic fit.
        solid_viscosity_start: Pa s; None starts at ``0.1 s * E``.
        noise_nm: the measurement's noise if known (sets chi^2); None estimates it.
        grid_n: radial nodes of the solver grid.
        max_iterations: the fit stops there, marked not converged.
        step_tolerance: converged when the Gauss-Newton step of every parameter is
            below this fraction of its standard error.
        rtol: the solver's tolerance (rtol = atol) in every evaluation.
        unroll_stages: the solver's ``SolverOptions.unroll_stages``. False (default):
            a fit runs few evaluations, so the compile of its forward-mode program
            (much longer unrolled: ``benchmarks/bench_fit.py --unroll-stages``) matters
            more than the time per step that unrolling saves.
    """

    fit_young_modulus: bool = True
    fit_solid_viscosity: bool = True
    fit_initial_gap: bool | None = None
    young_modulus_start: float | None = None
    solid_viscosity_start: float | None = None
    noise_nm: float | None = None
    grid_n: int = 121
    max_iterations: int = 30
    step_tolerance: float = 0.01
    rtol: float = 1e-6
    unroll_stages: bool = False

    def __post_init__(self):
        for name in ("young_modulus_start", "solid_viscosity_start", "noise_nm"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not self.fit_young_modulus and self.young_modulus_start is None:
            raise ValueError("E is held fixed: give its value as young_modulus_start")
        if self.grid_n < 21:
            raise ValueError(f"grid_n must be >= 21, got {self.grid_n}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")


@dataclasses.dataclass
class FitResult:
    """Fitted parameters (SI), their standard errors, and how the fit went."""

    young_modulus_Pa: float
    young_modulus_stderr_Pa: float
    solid_viscosity_Pa_s: float | None
    solid_viscosity_stderr_Pa_s: float | None
    initial_gap_nm: dict
    initial_gap_stderr_nm: dict
    parameter_names: list
    correlation: list
    chi2_per_dof: float
    noise_nm: float
    n_points: int
    n_parameters: int
    iterations: int
    converged: bool
    reason: str
    identifiability: dict
    loss_history: list
    wall_time_s: float
    timing_s: dict
    settings: dict


class _Batch(NamedTuple):
    """Runs padded to common shapes; every field has a leading run axis."""

    velocity: jax.Array  # (R,) m/s
    h00: jax.Array  # (R,) m, the starting estimate
    t_stop: jax.Array  # (R,) s
    times: jax.Array  # (R, T) s
    time_index: jax.Array  # (R, P)
    r: jax.Array  # (R, P) m
    h: jax.Array  # (R, P) m
    mask: jax.Array  # (R, P) 1 for real points, 0 for padding


def _batch(experiment: Experiment, runs) -> _Batch:
    samplings = [sampling_for(run, 1.0) for run in runs]
    n_t = max(s.times.size for s in samplings)
    n_p = max(s.r_m.size for s in samplings)

    def pad_times(t):
        extra = t[-1] + 1e-3 * np.arange(1, n_t - t.size + 1)
        return np.concatenate([t, extra])

    def pad(x, fill=0.0):
        return np.concatenate([x, np.full(n_p - x.size, fill, dtype=x.dtype)])

    return _Batch(
        velocity=jnp.asarray([run.velocity_m_per_s for run in runs]),
        h00=jnp.asarray([run.initial_gap_m for run in runs]),
        t_stop=jnp.asarray([_NO_STOP_S if run.motor_stop_s is None else run.motor_stop_s
                            for run in runs]),
        times=jnp.asarray(np.stack([pad_times(s.times) for s in samplings])),
        time_index=jnp.asarray(np.stack([pad(s.time_index, 0) for s in samplings])),
        r=jnp.asarray(np.stack([pad(s.r_m) for s in samplings])),
        h=jnp.asarray(np.stack([pad(s.h_m) for s in samplings])),
        mask=jnp.asarray(np.stack([pad(np.ones(s.r_m.size)) for s in samplings])),
    )


class _Layout(NamedTuple):
    """Which entries of theta are which parameter (static)."""

    fit_e: bool
    fit_eta: bool
    viscoelastic: bool
    free_gap_runs: tuple  # run positions whose h00 is free

    def names(self, runs):
        out = []
        if self.fit_e:
            out.append("log_E")
        if self.fit_eta:
            out.append("log_eta_s")
        out += [f"h00_offset_nm[{runs[i].name}]" for i in self.free_gap_runs]
        return out


def _unpack(theta, layout: _Layout, fixed_log_e, fixed_log_eta, n_runs):
    k = 0
    log_e = fixed_log_e
    if layout.fit_e:
        log_e, k = theta[0], 1
    log_eta = fixed_log_eta
    if layout.fit_eta:
        log_eta, k = theta[k], k + 1
    offsets = jnp.zeros(n_runs)
    if layout.free_gap_runs:
        offsets = offsets.at[jnp.asarray(layout.free_gap_runs)].set(theta[k:])
    return log_e, log_eta, offsets


class _Constants(NamedTuple):
    """The experiment's known apparatus values (hashable, so compiled fits are shared)."""

    viscosity: float
    radius: float
    stiffness: float
    poisson: float
    thickness: float | None  # m; None for a half-space

    @staticmethod
    def of(experiment: Experiment) -> "_Constants":
        thickness = None if experiment.thickness_m is None else float(experiment.thickness_m)
        return _Constants(float(experiment.viscosity_Pa_s), float(experiment.radius_m),
                          float(experiment.stiffness_N_per_m), float(experiment.poisson_ratio),
                          thickness)

    def elastic(self, young_modulus):
        if self.thickness is None:
            return ej.HalfSpace(young_modulus, self.poisson)
        return ej.BondedLayer(young_modulus, self.poisson, self.thickness)


def _run_residuals(consts: _Constants, layout: _Layout, grid, options):
    """``f(material, offset, run) -> (res_nm (P,), ok)`` for one padded run.

    ``material`` = (log E, log eta_s); ``offset`` = this run's h00 offset in nm.
    """

    def f(material, offset, run):
        log_e, log_eta = material[0], material[1]
        v, h00, t_stop, times, idx, r, h, mask = run
        elastic = consts.elastic(jnp.exp(log_e))
        solid = ej.KelvinVoigt(elastic, jnp.exp(log_eta)) if layout.viscoelastic else elastic
        scene = ej.Scene(
            fluid=ej.Fluid(consts.viscosity),
            sphere=ej.Sphere(consts.radius),
            drive=ej.Drive(consts.stiffness, v, h00 + 1e-9 * offset, t_stop),
            solid=solid,
        )
        sol = ej.simulate(scene, times, grid, options)
        model = gap_at_points(sol, consts.radius, idx, r)
        ok = sol.status == 0
        return jnp.where(ok, (model - h) * 1e9 * mask, jnp.nan), ok

    return f


def make_residuals(consts: _Constants, layout: _Layout, grid, options) -> Callable:
    """``residuals(theta, batch, fixed_log_e, fixed_log_eta) -> (res_nm (R, P), ok (R,))``."""
    f = _run_residuals(consts, layout, grid, options)

    def residuals(theta, batch: _Batch, fixed_log_e, fixed_log_eta):
        n_runs = batch.velocity.shape[0]
        log_e, log_eta, offsets = _unpack(theta, layout, fixed_log_e, fixed_log_eta, n_runs)
        material = jnp.stack([log_e, log_eta])
        return jax.lax.map(lambda args: f(material, args[-1], args[:-1]),
                           tuple(batch) + (offsets,))

    return residuals


@functools.lru_cache(maxsize=16)
def _evaluator(consts: _Constants, layout: _Layout, grid, options):
    """Compiled ``theta -> (loss, residuals, Jacobian)``; one compile per configuration.

    Each run is differentiated only along the parameters it depends on (E, eta_s and
    its own h00): forward mode costs a solve per tangent, so with R runs this is 3
    tangents per run instead of 2 + R.
    """
    f = _run_residuals(consts, layout, grid, options)
    n_material = int(layout.fit_e) + int(layout.fit_eta)

    @jax.jit
    def evaluate(theta, batch, fixed_log_e, fixed_log_eta):
        n_runs = batch.velocity.shape[0]
        log_e, log_eta, offsets = _unpack(theta, layout, fixed_log_e, fixed_log_eta, n_runs)
        free_material = theta[:n_material]

        def material_of(free):
            k = 0
            le, leta = log_e, log_eta
            if layout.fit_e:
                le, k = free[0], 1
            if layout.fit_eta:
                leta = free[k]
            return jnp.stack([le, leta])

        def one(args):
            run, offset = args[:-1], args[-1]

            def g(free, off):
                res, ok = f(material_of(free), off, run)
                return res, (res, ok)

            (j_mat, j_off), (res, ok) = jax.jacfwd(g, argnums=(0, 1), has_aux=True)(
                free_material, offset)
            return res, ok, j_mat, j_off

        res, ok, j_mat, j_off = jax.lax.map(one, tuple(batch) + (offsets,))
        # Assemble the full Jacobian: material columns, then one h00 column per free run.
        onehot = np.zeros((n_runs, len(layout.free_gap_runs)))
        for col, run_index in enumerate(layout.free_gap_runs):
            onehot[run_index, col] = 1.0
        j_gap = j_off[:, :, None] * jnp.asarray(onehot)[:, None, :]
        jac = jnp.concatenate([j_mat, j_gap], axis=2).reshape(-1, theta.shape[0])
        r_flat = res.reshape(-1)
        good = jnp.all(ok) & jnp.all(jnp.isfinite(r_flat)) & jnp.all(jnp.isfinite(jac))
        loss = jnp.where(good, jnp.sum(jnp.where(good, r_flat, 0.0) ** 2), jnp.inf)
        return loss, jnp.where(good, r_flat, 0.0), jnp.where(good, jac, 0.0)

    return evaluate


def fit(experiment: Experiment, settings: FitSettings = FitSettings(),
        progress: Callable[[str], None] | None = None) -> FitResult:
    """Fit the film of ``experiment`` to its measured profiles (all runs jointly)."""
    ej.require_x64()
    started = time.perf_counter()
    say = progress or (lambda text: None)
    runs = [run for run in experiment.runs if run.t_s.size]
    if not runs:
        raise ej._experiment.ExperimentError(
            f"{experiment.path}: no run has measured profiles to fit")
    free_gap = settings.fit_initial_gap
    free_gap_runs = tuple(i for i, run in enumerate(runs)
                          if (free_gap if free_gap is not None else not run.initial_gap_given))
    viscoelastic = settings.fit_solid_viscosity or settings.solid_viscosity_start is not None
    layout = _Layout(settings.fit_young_modulus, settings.fit_solid_viscosity,
                     viscoelastic, free_gap_runs)
    grid = grid_for(experiment, runs, n=settings.grid_n)
    options = ej.SolverOptions(rtol=settings.rtol, atol=settings.rtol, adjoint="forward",
                               unroll_stages=settings.unroll_stages)
    batch = _batch(experiment, runs)
    timing = {}

    # Start values: E from a scan of elastic fits unless given.
    t0 = time.perf_counter()
    if settings.young_modulus_start is None:
        e_start = _scan_young_modulus(experiment, runs, batch, say)
    else:
        e_start = settings.young_modulus_start
    timing["start_scan"] = time.perf_counter() - t0
    eta_start = settings.solid_viscosity_start or 0.1 * e_start
    fixed_log_e = jnp.log(e_start)
    fixed_log_eta = jnp.log(eta_start)

    theta = []
    if layout.fit_e:
        theta.append(math.log(e_start))
    if layout.fit_eta:
        theta.append(math.log(eta_start))
    theta += [0.0] * len(free_gap_runs)
    theta = jnp.asarray(theta, dtype=jnp.float64)
    names = layout.names(runs)
    if theta.size == 0:
        raise ValueError("nothing to fit: every parameter is held fixed")

    compiled = _evaluator(_Constants.of(experiment), layout, grid, options)

    evaluation_times = []

    def evaluate(theta):
        # The whole program, not only its simulate calls: derivative rules (the event's
        # root find) are traced after those calls return. No callbacks, so the
        # persistent cache can keep it.
        t_eval = time.perf_counter()
        with _checks_without_callbacks():
            out = jax.block_until_ready(compiled(theta, batch, fixed_log_e, fixed_log_eta))
        evaluation_times.append(time.perf_counter() - t_eval)
        return out

    optimizer = levenberg_marquardt()
    opt_state = optimizer.init(theta)

    t0 = time.perf_counter()
    loss, res, jac = evaluate(theta)
    loss = float(loss)
    timing["compile_and_first_evaluation"] = time.perf_counter() - t0
    if not math.isfinite(loss):
        raise RuntimeError("the forward model failed at the start values; give "
                           "young_modulus_start / solid_viscosity_start closer to the film")
    history = [loss]
    say(_progress_line(0, loss, theta, layout))
    converged, reason = False, f"stopped after max_iterations = {settings.max_iterations}"
    iterations = 0
    t_iter = time.perf_counter()
    rejected_in_row = 0
    dof = max(1, int(np.sum(np.asarray(batch.mask))) - int(theta.size))
    while iterations < settings.max_iterations:
        if _gauss_newton_step_negligible(jac, res, loss, dof, settings.step_tolerance):
            converged, reason = True, (f"Gauss-Newton step below {settings.step_tolerance:g} "
                                       "of every standard error")
            break
        iterations += 1
        grad = jac.T @ res
        step, opt_state = optimizer.update(grad, opt_state, theta, jacobian=jac, residuals=res)
        # A trust region on the raw step: at most a factor e in E or eta_s and 50 nm in
        # h00 per iteration, so a far start cannot jump into a regime the data never saw.
        limit = jnp.asarray([1.0] * (layout.fit_e + layout.fit_eta)
                            + [50.0] * len(layout.free_gap_runs))
        step = step * jnp.minimum(1.0, jnp.min(limit / jnp.maximum(jnp.abs(step), 1e-300)))
        trial = theta + step
        t_loss, t_res, t_jac = evaluate(trial)
        t_loss = float(t_loss)
        accepted = math.isfinite(t_loss) and t_loss <= loss
        opt_state = adjust_damping(opt_state, accepted)
        if accepted:
            theta, loss, res, jac = trial, t_loss, t_res, t_jac
            rejected_in_row = 0
            history.append(loss)
            say(_progress_line(iterations, loss, theta, layout))
        else:
            rejected_in_row += 1
            why = "solver failed" if not math.isfinite(t_loss) else "loss rose"
            say(f"iter {iterations:3d}  step rejected ({why}); damping "
                f"{float(opt_state.damping):.1e}")
            if rejected_in_row >= 8:
                reason = ("eight rejected steps in a row: the loss is flatter than the "
                          "solver's noise here; tighten the solver tolerance (rtol)")
                break
    timing["iterations"] = time.perf_counter() - t_iter
    # Residuals and Jacobian of every run (the "gradient"), after the compiling call.
    timing["evaluations"] = len(evaluation_times) - 1
    if len(evaluation_times) > 1:
        timing["evaluation_median_s"] = float(np.median(evaluation_times[1:]))

    return _summarise(evaluate, loss, experiment, runs, settings, layout, names, theta, res,
                      jac, batch,
                      fixed_log_e, fixed_log_eta, history, iterations, converged, reason,
                      time.perf_counter() - started, timing)


def _gauss_newton_step_negligible(jac, res, loss, dof, fraction) -> bool:
    """Converged when the undamped Gauss-Newton step is below ``fraction`` of every
    parameter's standard error: iterating further cannot change the answer by a
    meaningful amount (the criterion is in units of the data's own resolution)."""
    j = np.asarray(jac)
    jtj = j.T @ j
    try:
        step = -np.linalg.solve(jtj, j.T @ np.asarray(res))
        se = np.sqrt(np.diag(np.linalg.inv(jtj)) * loss / dof)
    except np.linalg.LinAlgError:
        return False
    return bool(np.all(np.isfinite(step)) and np.all(np.abs(step) <= fraction * se))


def _progress_line(it, loss, theta, layout):
    parts = [f"iter {it:3d}  loss {loss:.6g} nm^2"]
    k = 0
    if layout.fit_e:
        parts.append(f"E {math.exp(float(theta[0])):.6g} Pa")
        k = 1
    if layout.fit_eta:
        parts.append(f"eta_s {math.exp(float(theta[k])):.6g} Pa s")
    return "  ".join(parts)


@functools.lru_cache(maxsize=8)
def _scan_losses(consts: _Constants, grid):
    """Compiled ``(log E values, batch) -> elastic loss per value``, shared between fits."""
    layout = _Layout(True, False, False, ())
    residuals = make_residuals(consts, layout, grid, ej.SolverOptions(rtol=1e-4, atol=1e-4))

    @jax.jit
    def losses(log_es, batch):
        def one(log_e):
            res, ok = residuals(jnp.reshape(log_e, (1,)), batch, 0.0, 0.0)
            return jnp.where(jnp.all(ok), jnp.sum(res**2), jnp.inf)

        return jax.lax.map(one, log_es)

    return losses


def _scan_young_modulus(experiment, runs, batch, say) -> float:
    """Best elastic E on a log grid 1 kPa..1 GPa (coarse grid, loose tolerance)."""
    grid = grid_for(experiment, runs, n=61)
    candidates = np.log(np.logspace(3, 9, 13))
    losses = _scan_losses(_Constants.of(experiment), grid)
    with _checks_without_callbacks():
        values = np.asarray(losses(jnp.asarray(candidates), batch))
    if not np.any(np.isfinite(values)):
        raise RuntimeError("no modulus between 1 kPa and 1 GPa could simulate these runs")
    best = int(np.nanargmin(np.where(np.isfinite(values), values, np.inf)))
    # A parabola through the best three log-values refines the start.
    log_e = candidates[best]
    if 0 < best < len(candidates) - 1 and np.all(np.isfinite(values[best - 1:best + 2])):
        y0, y1, y2 = values[best - 1:best + 2]
        denom = y0 - 2 * y1 + y2
        if denom > 0:
            log_e += 0.5 * (y0 - y2) / denom * (candidates[1] - candidates[0])
    say(f"start: scan of elastic fits gives E ~ {math.exp(log_e):.3g} Pa")
    return float(math.exp(log_e))


def _summarise(evaluate, loss, experiment, runs, settings, layout, names, theta, res, jac, batch,
               fixed_log_e, fixed_log_eta, history, iterations, converged, reason,
               wall, timing) -> FitResult:
    mask = np.asarray(batch.mask).reshape(-1) > 0
    r = np.asarray(res)[mask]
    j = np.asarray(jac)[mask]
    n_points, n_par = r.size, int(theta.size)
    dof = max(1, n_points - n_par)
    noise = float(np.sqrt(np.sum(r**2) / dof))
    sigma = settings.noise_nm if settings.noise_nm is not None else noise
    chi2 = float(np.sum((r / sigma) ** 2) / dof)
    jtj = j.T @ j
    try:
        cov = sigma**2 * np.linalg.inv(jtj)
        if not np.all(np.isfinite(cov)):
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        cov = np.full((n_par, n_par), np.inf)
    se = np.sqrt(np.clip(np.diag(cov), 0, np.inf))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    theta = np.asarray(theta)
    log_e, log_eta, offsets = _unpack(jnp.asarray(theta), layout, fixed_log_e, fixed_log_eta,
                                      len(runs))
    e = float(np.exp(log_e))
    k = 0
    ident = {}
    e_se = 0.0
    if layout.fit_e:
        e_se = e * float(se[0])
        ident["E"] = _identifiability(
            float(se[0]), "lower",
            lambda: _loss_bound(evaluate, theta, 0, -1.0, loss, sigma**2))
        k = 1
    eta = eta_se = None
    if layout.viscoelastic:
        eta = float(np.exp(log_eta))
        eta_se = 0.0
        if layout.fit_eta:
            eta_se = eta * float(se[k])
            ident["eta_s"] = _identifiability(
                float(se[k]), "upper",
                lambda k=k: _loss_bound(evaluate, theta, k, +1.0, loss, sigma**2))
            k += 1
    h00 = {}
    h00_se = {}
    free = dict(zip(layout.free_gap_runs, range(k, k + len(layout.free_gap_runs))))
    for i, run in enumerate(runs):
        h00[run.name] = run.initial_gap_m * 1e9 + float(offsets[i])
        h00_se[run.name] = float(se[free[i]]) if i in free else 0.0
    return FitResult(
        young_modulus_Pa=e, young_modulus_stderr_Pa=e_se,
        solid_viscosity_Pa_s=eta, solid_viscosity_stderr_Pa_s=eta_se,
        initial_gap_nm=h00, initial_gap_stderr_nm=h00_se,
        parameter_names=names,
        correlation=np.where(np.isfinite(corr), corr, np.nan).tolist(),
        chi2_per_dof=chi2, noise_nm=noise, n_points=n_points, n_parameters=n_par,
        iterations=iterations, converged=converged, reason=reason, identifiability=ident,
        loss_history=[float(x) for x in history], wall_time_s=wall, timing_s=timing,
        settings=dataclasses.asdict(settings),
    )


def _identifiability(rel_se: float, bound: str, profile_bound) -> dict:
    """Whether the data pin a log-parameter, and a 95 % one-sided bound when they don't.

    The bound comes from the loss itself (``profile_bound``: where the sum of squares has
    risen by 2.71 sigma^2, the one-sided 95 % point of a chi^2 with one degree of
    freedom), because a linearisation is meaningless exactly when the parameter is not
    pinned.
    """
    if math.isfinite(rel_se) and rel_se < _IDENTIFIABLE_REL_ERR:
        return {"identifiable": True}
    value = profile_bound()
    if bound == "lower":
        return {"identifiable": False, "lower_bound_95": value,
                "note": "the profiles hardly change with this parameter: only a lower "
                        "bound is supported by the data"}
    return {"identifiable": False, "upper_bound_95": value,
            "note": "no viscous signature in the data: only an upper bound is supported"}


def _loss_bound(evaluate, theta, index, direction, loss, sigma2):
    """Walk log-parameter ``index`` by factors of 2 in ``direction`` until the loss rises
    by 2.71 sigma^2; the crossing (interpolated in log) as the parameter's value."""
    theta = np.asarray(theta, dtype=float)
    target = loss + 2.71 * sigma2
    previous = (theta[index], loss)
    for step in range(1, 41):
        trial = theta.copy()
        trial[index] = theta[index] + direction * step * math.log(2.0)
        value = float(evaluate(jnp.asarray(trial))[0])
        if not math.isfinite(value) or value >= target:
            if not math.isfinite(value):
                return float(math.exp(previous[0]))
            x0, y0 = previous
            frac = (target - y0) / (value - y0)
            return float(math.exp(x0 + frac * (trial[index] - x0)))
        previous = (trial[index], value)
    return float(math.exp(previous[0]))


def predict(experiment: Experiment, young_modulus: float, solid_viscosity: float | None,
            initial_gaps_nm: dict | None = None, grid_n: int = 121):
    """Model solutions of every profiled run at the given parameters (for plots)."""
    out = {}
    from ehdjax._runs import scene_for, solid_for

    runs = [run for run in experiment.runs if run.t_s.size]
    grid = grid_for(experiment, runs, n=grid_n)
    solid = solid_for(experiment, young_modulus, solid_viscosity)
    for run in runs:
        gap = None if not initial_gaps_nm else initial_gaps_nm[run.name] * 1e-9
        s = sampling_for(run, 1.0)
        sol = ej.simulate(scene_for(experiment, run, solid, gap), s.times, grid)
        model = np.asarray(gap_at_points(sol, experiment.radius_m, s.time_index, s.r_m))
        out[run.name] = (s, sol, model)
    return out
