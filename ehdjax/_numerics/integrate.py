"""The integrator: the scene's stiff ODE solved with diffrax, saved at the user's times.

``simulate(scene, ts)`` nondimensionalises the scene, builds the solid's dynamics on the
grid, integrates it with Rodas5P (``rosenbrock``; diffrax's ESDIRK Kvaerno methods
for the ODE forms on request) under adaptive PID step control, stops at a minimum-gap
floor, and returns a ``Solution`` in SI units with the solver's statistics and an
explicit status.
"""

from __future__ import annotations

import dataclasses
import functools

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._physics.grid import RadialGrid, make_grid
from .._physics.motion import MotorTravel, Oscillation, ScheduleTravel, Spring
from .._physics.precision import require_x64
from .._physics.scales import Groups, Scales
from .._physics.scene import Scene, SceneError
from .._physics.validity import warn_if_strained
from .callbacks import checks_without_callbacks
from .linalg import LUFactors
from .rosenbrock import Rodas5P
from .solution import Solution as Solution


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static solver settings (changing one recompiles; parameters never do).

    Attributes:
        rtol, atol: step-controller tolerances on the nondimensional state.
        method: "rodas5p" (default: Rosenbrock, one Jacobian and LU per step, handles
            the differential-algebraic Kelvin-Voigt form and the rigid limit), or
            diffrax's ESDIRK "kvaerno3"/"kvaerno4"/"kvaerno5" (ODE forms only).
        newton_factor: (Kvaerno only) the Newton tolerance is this times the step
            controller's: a looser root finder rejects fewer steps at no loss of accuracy.
        pcoeff, icoeff: PID step-size controller coefficients.
        first_step: the first trial step, as a fraction of the drive time h00 / V (the
            time the motor takes to close the initial gap). The run starts from rest,
            where the pressure is still tiny, so a much smaller first step only costs
            steps spent growing it; one too large is rejected and shrunk.
        unroll_stages: (Rodas5P) the eight stages of a step as a loop (False, default:
            the program compiles faster) or as straight-line code (True: each step is
            faster, as the factors then stay in LAPACK's layout). Unroll when one
            compiled solve runs many times, or the compilation cache is warm: the rows
            ``rodas5p`` (unrolled) and ``rodas5p-loop`` of ``benchmarks/bench_forward.py``
            give both costs.
        max_steps: step limit; reaching it is reported, never silently truncated.
        min_gap_m: the run stops when the minimum gap falls below this (m). Continuum
            lubrication stops holding at about a nanometre.
        adjoint: "recursive" (reverse-mode checkpointing; also fine for no gradient) or
            "forward" (forward-mode: best for a few parameters, as in fitting).
    """

    rtol: float = 1e-6
    atol: float = 1e-6
    method: str = "rodas5p"
    newton_factor: float = 10.0
    pcoeff: float = 0.3
    icoeff: float = 0.3
    first_step: float = 1e-2
    unroll_stages: bool = False
    max_steps: int = 20_000
    min_gap_m: float = 1e-9
    adjoint: str = "recursive"

    def __post_init__(self):
        if self.method not in _METHODS:
            raise ValueError(f"SolverOptions.method must be one of {sorted(_METHODS)}, "
                             f"got {self.method!r}")
        if self.adjoint not in ("recursive", "forward"):
            raise ValueError(f"SolverOptions.adjoint must be 'recursive' or 'forward', "
                             f"got {self.adjoint!r}")
        for name in ("rtol", "atol", "newton_factor", "first_step", "min_gap_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"SolverOptions.{name} must be positive, got {value!r}")


_METHODS = {
    "rodas5p": Rodas5P,
    "kvaerno3": diffrax.Kvaerno3,
    "kvaerno4": diffrax.Kvaerno4,
    "kvaerno5": diffrax.Kvaerno5,
}


def default_grid(scene: Scene | None = None) -> RadialGrid:
    """The default grid: 241 nodes to r_max = 10 sqrt(2 R h00), matched far field.

    On the paper scene its h(0, t) is within 0.1 nm of a converged run (0.07 nm measured
    against N = 801; the error falls as 1/N^2). A film of finite thickness T gets its
    core refined to cells of at most T/2 (``layer_grid``), which needs concrete values.
    """
    thickness = _film_thickness(scene)
    if thickness is None:
        return make_grid(n=241)
    from .._physics.grid import layer_grid

    try:
        t_over_l = float(thickness) / float(
            np.sqrt(2.0 * scene.sphere.radius * scene.drive.initial_gap))
    except (TypeError, jax.errors.ConcretizationTypeError):
        raise SceneError("a traced film thickness or gap needs an explicit grid: pass "
                         "grid=ehdjax.layer_grid(...)") from None
    return layer_grid(241, t_over_l)


def _film_thickness(scene):
    solid = None if scene is None else scene.solid
    solid = getattr(solid, "elastic", solid)  # Kelvin-Voigt wraps an elastic film
    return getattr(solid, "thickness", None)


def simulate(scene: Scene, ts, grid: RadialGrid | None = None,
             options: SolverOptions = SolverOptions()) -> Solution:
    """Integrate ``scene`` from rest at t = 0 and save at ``ts`` (s, increasing, >= 0).

    Compiled once per (solid type, grid, options); every parameter value is traced.
    """
    require_x64()
    ts = _check_times(ts)
    if grid is None:
        grid = default_grid(scene)
    with checks_without_callbacks():
        sol = _simulate(scene, ts, grid, options)
    if not isinstance(sol.p, jax.core.Tracer):
        _warn_outside_validity(scene, sol)
    return sol


def _warn_outside_validity(scene: Scene, sol: Solution) -> None:
    """``ValidityWarning`` when the film's peak strain passes ``MAX_STRAIN``
    (``ehdjax._physics.validity``), attributed to the caller of ``simulate``."""
    if not np.any(np.asarray(sol.valid)):
        return
    thickness = _film_thickness(scene)
    warn_if_strained(sol, None if thickness is None else float(thickness), stacklevel=3)


def _check_times(ts):
    if isinstance(ts, jax.core.Tracer):
        return ts
    arr = np.asarray(ts, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise SceneError(f"save times must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or arr[0] < 0:
        raise SceneError("save times must be finite and >= 0")
    if np.any(np.diff(arr) <= 0):
        i = int(np.argmax(np.diff(arr) <= 0))
        raise SceneError(
            f"save times must be strictly increasing: ts[{i}] = {arr[i]!r} is followed by "
            f"ts[{i + 1}] = {arr[i + 1]!r}"
        )
    return jnp.asarray(arr)


def build_dynamics(scene: Scene, grid: RadialGrid):
    """The nondimensional dynamics of ``scene`` on ``grid``, and the scales used."""
    scales = Scales.of(scene)
    groups = Groups.of(scene, scales)
    drive = scene.drive
    oscillation = None
    if drive.oscillation_amplitude is not None:
        oscillation = Oscillation(
            amplitude=drive.oscillation_amplitude / scales.gap,
            omega=2.0 * jnp.pi * drive.oscillation_frequency * scales.time)
    sigma = scales.force / (drive.stiffness * scales.gap)
    if drive.schedule is None:
        t_stop = None if drive.motor_stop is None else drive.motor_stop / scales.time
        motor, v = MotorTravel(t_stop), groups.velocity
    else:
        # Each segment's velocity in solver units (T / H, from the scale-only speed), so
        # that derivatives reach every segment's own velocity, once.
        sched = drive.schedule
        motor = ScheduleTravel(ends=jnp.cumsum(sched.durations) / scales.time,
                               velocities=sched.velocities * scales.time / scales.gap)
        v = jnp.ones(())
    spring = Spring(sigma=sigma, motor=motor, x00=groups.initial_gap, v=v,
                    oscillation=oscillation)
    return scene.solid.dynamics(scales, groups, grid, spring), scales


def _solver_for(dyn, options: SolverOptions):
    """The diffrax solver and vector field for ``M dy/dt = f``.

    Rodas5P saves through its own continuous extension (built from the stages). A Hermite
    interpolant would need dy/dt = M^-1 f, which for a stiff film multiplies the
    constraint residual left by the step (at tolerance level) by the huge inverse
    compliance: measured on E = 1 GPa with a soft spring, Hermite saves broke the
    fluid-volume balance by 24 %.
    """
    mass = dyn.mass_matrix()
    if options.method == "rodas5p":
        solver = Rodas5P(mass=mass, factor=eqx.Partial(dyn.factor, lu_of=LUFactors.of),
                         mass_matvec=dyn.mass_matvec,
                         unroll_stages=options.unroll_stages)
        return solver, (lambda t, y, args: dyn.implicit_rhs(t, y))
    if dyn.algebraic:
        raise SceneError(
            f"method {options.method!r} integrates ODEs only; this film's model is "
            "differential-algebraic: use SolverOptions(method='rodas5p')"
        )
    solver = _METHODS[options.method](
        root_finder=diffrax.VeryChord(
            rtol=options.rtol * options.newton_factor,
            atol=options.atol * options.newton_factor,
        )
    )
    # Constant mass matrix: inverted once per solve, never per step.
    mass_inverse = jnp.linalg.inv(mass)
    return solver, (lambda t, y, args: mass_inverse @ dyn.implicit_rhs(t, y))


@functools.partial(jax.jit, static_argnames=("grid", "options"))
def _simulate(scene: Scene, ts, grid: RadialGrid, options: SolverOptions) -> Solution:
    dyn, scales = build_dynamics(scene, grid)
    ts_hat = ts / scales.time
    floor = options.min_gap_m / scales.gap

    solver, vector_field = _solver_for(dyn, options)

    def above_floor(t, y, args, **kwargs):
        # A float condition, so the stop time is located by a root find, not a step end.
        return dyn.min_gap(t, y) - floor

    jump_ts = dyn.spring.motor.jump_times()
    if jump_ts is not None:
        # A jump at (or past) the end changes nothing but costs steps (diffrax clips the
        # last steps toward it): moved beyond the end.
        jump_ts = jnp.where(jump_ts < ts_hat[-1], jump_ts, 2.0 * ts_hat[-1] + 1.0)
    controller = diffrax.PIDController(
        rtol=options.rtol, atol=options.atol, pcoeff=options.pcoeff,
        icoeff=options.icoeff, jump_ts=jump_ts,
    )
    adjoint = (diffrax.ForwardMode() if options.adjoint == "forward"
               else diffrax.RecursiveCheckpointAdjoint())
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        solver,
        t0=0.0,
        t1=ts_hat[-1],
        dt0=options.first_step * jnp.minimum(1.0, ts_hat[-1]),
        y0=dyn.initial_state(),
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts_hat), diffrax.SubSaveAt(t1=True)]),
        stepsize_controller=controller,
        event=diffrax.Event(above_floor, optx.Newton(rtol=1e-8, atol=1e-10)),
        max_steps=options.max_steps,
        adjoint=adjoint,
        throw=False,
    )
    status = jnp.select(
        [sol.result == diffrax.RESULTS.successful,
         sol.result == diffrax.RESULTS.event_occurred,
         sol.result == diffrax.RESULTS.max_steps_reached],
        [0, 1, 2], default=3,
    )
    # diffrax fills save times past an early stop with inf; mark them instead.
    ys = sol.ys[0]
    valid = jnp.all(jnp.isfinite(ys), axis=1)
    # A run that says it finished must have every save: anything else is a failure
    # (a poisoned check, see callbacks.checks_without_callbacks), never silent NaN.
    status = jnp.where((status == 0) & ~jnp.all(valid), 3, status)
    safe_ys = jnp.where(valid[:, None], ys, dyn.initial_state()[None, :])
    fields = jax.vmap(dyn.fields)(ts_hat, safe_ys)

    def si(x, scale):
        x = x * scale
        shape = (-1,) + (1,) * (x.ndim - 1)
        return jnp.where(jnp.reshape(valid, shape), x, jnp.nan)

    stats = sol.stats
    return Solution(
        ts=ts,
        r=jnp.asarray(grid.r) * scales.radius,
        h=si(fields.h, scales.gap),
        p=si(fields.p, scales.pressure),
        w=si(fields.w, scales.gap),
        x0=si(fields.x0, scales.gap),
        force=si(fields.force, scales.force),
        valid=valid,
        status=status,
        t_final=sol.ts[1][0] * scales.time,
        num_steps=stats["num_steps"],
        num_accepted=stats["num_accepted_steps"],
        num_rejected=stats["num_rejected_steps"],
    )

