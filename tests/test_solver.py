"""The forward solver: conservation, limits, statuses, retracing, gradients, bad input."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ehdjax as ej
from ehdjax._physics import lubrication as lub
from ehdjax._numerics.integrate import _simulate, build_dynamics

# Small grid shared by most tests so compiled functions are reused.
GRID = ej.make_grid(n=61)
TS = np.linspace(0.0, 30.0, 31)
E = 1.08e6


def _scene(solid=None, **kw):
    return ej.paper_scene(solid=ej.HalfSpace(E, 0.5) if solid is None else solid, **kw)


@pytest.mark.parametrize("far_field", ["matched", "zero_pressure"])
def test_discrete_volume_balance_of_the_operator(far_field):
    # sum_i A_i dh_i/dt equals the flux through r_max to round-off, for any gap and
    # pressure: the finite-volume fluxes telescope.
    grid = ej.make_grid(n=61, far_field=far_field)
    rng = np.random.default_rng(0)
    h = jnp.asarray(0.1 + rng.random(grid.n) + grid.r**2)
    p = jnp.asarray(rng.standard_normal(grid.n))
    if far_field == "zero_pressure":
        p = p.at[-1].set(0.0)
    area = jnp.asarray(grid.cell_area[: grid.n_free])
    dh = lub.gap_rate(grid, h, p)
    lhs = float(jnp.sum(area * dh))
    rhs = float(lub.boundary_flux(grid, h, p))
    assert abs(lhs - rhs) < 1e-12 * float(jnp.sum(jnp.abs(area * dh)))


def _volume_balance_error(scene, sol):
    """max |volume change - time integral of the boundary flux| / max |volume change|,
    the integral by the trapezoid rule on the saves of ``sol`` (a run of ``scene``)."""
    assert sol.finished, sol.message
    ts = np.asarray(sol.ts)
    dyn, scales = build_dynamics(scene, GRID)
    h_hat = np.asarray(sol.h) / float(scales.gap)
    p_hat = np.asarray(sol.p) / float(scales.pressure)
    m = GRID.n_free
    volume = h_hat[:, :m] @ GRID.cell_area[:m]
    flux = np.array([float(lub.boundary_flux(GRID, jnp.asarray(h), jnp.asarray(p)))
                     for h, p in zip(h_hat, p_hat)])
    t_hat = ts / float(scales.time)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (flux[1:] + flux[:-1]) * np.diff(t_hat))])
    change = volume - volume[0]
    return np.max(np.abs(change - integral)) / np.max(np.abs(change))


# Saves spaced geometrically over the start-up transient (it lasts milliseconds), then
# every 0.01 s to 10 s: the trapezoid rule's error is then ~1e-6 of the change.
_BALANCE_TS = np.concatenate([[0.0], np.logspace(-5, -1, 200, endpoint=False),
                              np.linspace(0.1, 10.0, 1000)])


@pytest.mark.parametrize("kind", ["elastic", "viscoelastic"])
def test_volume_balance_along_a_run(kind):
    # Fluid volume inside r_max changes by the time integral of the boundary flux; the
    # solver tolerance 1e-9 keeps the time-stepping error below the trapezoid's 1e-6.
    solid = ej.HalfSpace(E, 0.5) if kind == "elastic" else ej.KelvinVoigt(ej.HalfSpace(E, 0.5), 1e5)
    scene = _scene(solid)
    sol = ej.simulate(scene, _BALANCE_TS, GRID, ej.SolverOptions(rtol=1e-9, atol=1e-9))
    assert _volume_balance_error(scene, sol) < 1e-5


def test_volume_balance_of_interpolated_saves_on_a_stiff_film():
    # The saves fall between steps and come from Rodas5P's continuous extension. On a
    # nearly rigid film with a soft spring the pressure is almost algebraic: an
    # interpolant that needs dy/dt = M^-1 f (Hermite) broke this balance by 24 %; one
    # built from the stages keeps it to the step error (default tolerance 1e-6). 1e-3
    # separates the two by more than two decades.
    scene = ej.Scene(fluid=ej.Fluid(0.2), sphere=ej.Sphere(0.0175),
                     drive=ej.Drive(1.0, 137e-9, 2.5e-6), solid=ej.HalfSpace(1e9, 0.5))
    sol = ej.simulate(scene, _BALANCE_TS, GRID)
    assert int(sol.num_steps) < len(_BALANCE_TS) / 4  # most saves are interpolated
    assert _volume_balance_error(scene, sol) < 1e-3


def _h_center(scene, grid=GRID, ts=TS, **opts):
    sol = ej.simulate(scene, ts, grid, ej.SolverOptions(**opts))
    assert sol.finished, sol.message
    return np.asarray(sol.h[:, 0])


def test_stiff_film_recovers_rigid_reynolds():
    # E -> inf: the elastic solution tends to Reynolds' rigid ODE with the same spring.
    # The gap perturbation is linear in the compliance, so the difference falls as 1/E
    # until the grid's own Reynolds error (O(dr^2), ~1e-3 nm here) is reached.
    rigid = _h_center(_scene(ej.Rigid()), rtol=1e-8, atol=1e-8)
    errs = [np.max(np.abs(_h_center(_scene(ej.HalfSpace(e, 0.5)), rtol=1e-8, atol=1e-8) - rigid))
            for e in (1e8, 1e9)]
    assert errs[1] < 1e-9  # under a nanometre at 1 GPa (8 nm at 100 MPa)
    ratio = errs[0] / errs[1]
    assert 7.0 < ratio < 13.0, (errs, ratio)


def test_small_solid_viscosity_recovers_elastic():
    # tau = eta_s / E -> 0: the Kelvin-Voigt film tends to the elastic one, linearly in tau.
    elastic = _h_center(_scene(), rtol=1e-8, atol=1e-8)
    errs = []
    for tau in (1e-2, 1e-3):
        kv = ej.KelvinVoigt(ej.HalfSpace(E, 0.5), tau * E)
        errs.append(np.max(np.abs(_h_center(_scene(kv), rtol=1e-8, atol=1e-8) - elastic)))
    ratio = errs[0] / errs[1]
    assert errs[1] < 1e-9
    assert 7.0 < ratio < 13.0, (errs, ratio)


def test_rigid_contact_stops_at_floor():
    # Rigid surfaces under a steady drive reach contact: the run must stop at the floor
    # with everything before it finite and everything after it marked invalid.
    ts = np.linspace(0, 60, 61)
    sol = ej.simulate(_scene(ej.Rigid()), ts, GRID, ej.SolverOptions(min_gap_m=2e-9))
    assert int(sol.status) == 1
    assert "minimum gap" in sol.message
    valid = np.asarray(sol.valid)
    assert valid[0] and not valid[-1]
    assert np.all(np.isfinite(np.asarray(sol.h)[valid]))
    assert np.all(np.isnan(np.asarray(sol.h)[~valid]))
    t_stop = float(sol.t_final)
    assert ts[valid][-1] <= t_stop < ts[~valid][0]
    # Stopping time located by a root find: the last valid gap is above the floor.
    assert np.asarray(sol.x0)[valid][-1] > 2e-9


def test_step_limit_is_reported():
    sol = ej.simulate(_scene(), TS, GRID, ej.SolverOptions(max_steps=5))
    assert int(sol.status) == 2
    assert "max_steps" in sol.message


def test_new_parameter_values_do_not_recompile():
    opts = ej.SolverOptions()
    ej.simulate(_scene(), TS, GRID, opts)
    before = _simulate._cache_size()
    ej.simulate(ej.paper_scene(velocity=200e-9, solid=ej.HalfSpace(2e6, 0.4), initial_gap=3e-6),
                TS, GRID, opts)
    ej.simulate(_scene(ej.HalfSpace(5e5, 0.5)), TS + 1.0, GRID, opts)
    assert _simulate._cache_size() == before


def _loss(log_e, log_eta, adjoint):
    solid = ej.KelvinVoigt(ej.HalfSpace(jnp.exp(log_e), 0.5), jnp.exp(log_eta))
    sol = ej.simulate(ej.paper_scene(solid=solid), jnp.asarray([5.0, 15.0]), GRID,
                      ej.SolverOptions(rtol=1e-9, atol=1e-9, adjoint=adjoint))
    return sol.h[-1, 0] * 1e9  # nm


def test_gradients_match_finite_differences():
    # Central differences with step 1e-4 in log-parameters: truncation ~1e-8 relative,
    # solver noise ~rtol/step = 1e-5 relative; so 1e-4 relative agreement is meaningful.
    x = (np.log(E), np.log(1e5))
    fwd = jax.jacfwd(_loss, argnums=(0, 1))(*x, "forward")
    rev = jax.grad(_loss, argnums=(0, 1))(*x, "recursive")
    step = 1e-4
    fd = [(_loss(x[0] + step, x[1], "recursive") - _loss(x[0] - step, x[1], "recursive")) / (2 * step),
          (_loss(x[0], x[1] + step, "recursive") - _loss(x[0], x[1] - step, "recursive")) / (2 * step)]
    for g in (fwd, rev):
        for gi, fi in zip(g, fd):
            assert abs(float(gi) - float(fi)) < 1e-4 * abs(float(fi)) + 1e-6, (g, fd)
    assert abs(float(fd[0])) > 1.0  # the gap does depend on E at this scale


@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda: ej.Fluid(-0.2), "Fluid.viscosity"),
        (lambda: ej.Sphere(0.0), "Sphere.radius"),
        (lambda: ej.Drive(0.0, 1e-7, 1e-6), "Drive.stiffness"),
        (lambda: ej.Drive(100.0, 1e-7, -1e-6), "Drive.initial_gap"),
        (lambda: ej.Drive(100.0, float("nan"), 1e-6), "Drive.velocity"),
        (lambda: ej.HalfSpace(-1e6, 0.5), "young_modulus"),
        (lambda: ej.HalfSpace(1e6, 0.6), "poisson_ratio"),
        (lambda: ej.KelvinVoigt(ej.HalfSpace(1e6, 0.5), -1.0), "solid_viscosity"),
        (lambda: ej.KelvinVoigt(ej.Rigid(), 1.0), "elastic film"),
        (lambda: ej.HalfSpace("soft", 0.5), "must be a number"),
    ],
)
def test_bad_scene_parameters_are_refused(make, fragment):
    with pytest.raises(ej.SceneError, match=fragment):
        make()


@pytest.mark.parametrize("kind", ["elastic", "viscoelastic"])
def test_unrolled_stages_equal_the_loop(kind):
    # The same Rodas5P step written two ways (SolverOptions.unroll_stages): only the
    # order of the floating-point sums differs (dense 8-row products against the
    # tableau's nonzero terms), so the step sequences must match and the gaps agree to
    # round-off. 1e-6 nm is far below the controller's local error budget at the default
    # rtol = atol = 1e-6 on the gap in units of h00 = 2.5 um (2.5e-3 nm), and far above
    # the round-off of a 30-step run; a wrong tableau term moves h by nanometres.
    solid = ej.HalfSpace(E, 0.5) if kind == "elastic" else ej.KelvinVoigt(ej.HalfSpace(E, 0.5), 1e5)
    loop = ej.simulate(_scene(solid), TS, GRID, ej.SolverOptions())
    unrolled = ej.simulate(_scene(solid), TS, GRID, ej.SolverOptions(unroll_stages=True))
    assert loop.finished and unrolled.finished
    assert int(loop.num_steps) == int(unrolled.num_steps)
    assert float(np.max(np.abs(np.asarray(loop.h) - np.asarray(unrolled.h)))) < 1e-15


def test_bad_solver_options_are_refused():
    with pytest.raises(ValueError, match="first_step must be positive"):
        ej.SolverOptions(first_step=0.0)


def test_bad_save_times_are_refused():
    with pytest.raises(ej.SceneError, match="strictly increasing"):
        ej.simulate(_scene(), [0.0, 2.0, 1.0], GRID)
    with pytest.raises(ej.SceneError, match=">= 0"):
        ej.simulate(_scene(), [-1.0, 2.0], GRID)


def test_float32_mode_is_refused_with_instructions():
    code = "import ehdjax as ej; ej.paper_scene()"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"JAX_ENABLE_X64": "0", "PATH": ""})
    assert out.returncode != 0
    assert "jax_enable_x64" in out.stderr and "Float32Error" in out.stderr


def test_traced_program_holds_no_host_callbacks():
    # A program with host callbacks is never written to JAX's persistent compilation
    # cache, and CPU devices run such programs one at a time. diffrax's input checks
    # (eqx.error_if) are callbacks by default; ehdjax traces them in their callback-free
    # form. Fails if a callback creeps back in (a new check, a debug print).
    from ehdjax._numerics.callbacks import checks_without_callbacks

    scene = _scene(ej.KelvinVoigt(ej.HalfSpace(E, 0.5), 1e5))
    with checks_without_callbacks():
        text = _simulate.lower(scene, jnp.asarray(TS), GRID, ej.SolverOptions()).as_text()
    assert "callback" not in text.lower()
    # ...and outside that context the same program does hold them, so the check above
    # looks at the right thing.
    plain = jax.jit(lambda s, t: _simulate.__wrapped__(s, t, GRID, ej.SolverOptions()))
    assert "callback" in plain.lower(scene, jnp.asarray(TS)).as_text().lower()


def test_equinox_private_error_internals():
    # ehdjax._numerics.callbacks.checks_without_callbacks patches these private globals of
    # equinox for library users who did not set EQX_ON_ERROR=nan. Fails loudly the day
    # an equinox release renames or removes them (the patch would then do nothing, and
    # programs would stop reaching JAX's persistent cache).
    import equinox._errors as errors

    for name in ("EQX_ON_ERROR", "branched_error_if_impl_jit", "branched_error_if_impl"):
        assert hasattr(errors, name), f"equinox._errors.{name} is gone: update ehdjax"
    assert errors.EQX_ON_ERROR in ("raise", "breakpoint", "nan", "off")
    # this test process did not set EQX_ON_ERROR, so the patch is the route in use
    from ehdjax._numerics.callbacks import default_checks_are_callback_free

    assert not default_checks_are_callback_free()


def test_commands_route_eqx_on_error_nan_needs_no_patch():
    # The commands set the documented EQX_ON_ERROR=nan before equinox is imported; then
    # equinox's checks are callback-free as they stand and the patch is skipped.
    code = ("from ehdjax._commands.environment import configure_for_cli; configure_for_cli(); "
            "from ehdjax._numerics.callbacks import default_checks_are_callback_free as f; "
            "print(f())")
    env = {k: v for k, v in os.environ.items() if k != "EQX_ON_ERROR"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=dict(env, EHDJAX_CACHE_DIR="0"), timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"


def test_rodas5p_continuous_extension_is_fourth_order():
    # Prothero-Robinson y' = -lam (y - cos t) - sin t, exact y = cos t, on fixed steps,
    # read between step ends (a third of the way in). The continuous extension has order
    # 4, so halving the step cuts that error ~16x (step ends alone would be order 5);
    # a wrong coefficient drops it to order 1-2. The band 11-24 allows the pre-asymptotic
    # drift seen between h = 0.2 and 0.1.
    import diffrax

    from ehdjax._numerics.rosenbrock import Rodas5P

    def rhs(t, y, args):
        return -2.0 * (y - jnp.cos(t)) - jnp.sin(t)

    def interior_error(h):
        ts = jnp.arange(0.0, 2.0, h) + h / 3
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(rhs), Rodas5P(mass=jnp.eye(1)), t0=0.0, t1=2.0, dt0=h,
            y0=jnp.ones(1), saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.ConstantStepSize())
        return float(jnp.max(jnp.abs(sol.ys[:, 0] - jnp.cos(ts))))

    ratio = interior_error(0.2) / interior_error(0.1)
    assert 11.0 < ratio < 24.0, ratio


@pytest.mark.parametrize("far_field", ["matched", "zero_pressure"])
@pytest.mark.parametrize("kind", ["elastic", "viscoelastic"])
def test_structured_stage_factorisation_matches_dense_jacobian(far_field, kind):
    # The stage matrix W = M/c - df/dy is assembled from its structure (banded
    # d(rate)/dh, Schur complement for Kelvin-Voigt), while derivatives use the exact
    # matrix-free product. A wrong assembly would only lower Rodas5P's order, which
    # converged-run tests can miss; compare with the dense forward-mode Jacobian
    # directly, away from the initial state. Both are exact: round-off bound.
    from ehdjax._numerics.linalg import LUFactors, dense_factor

    grid = ej.make_grid(n=31, far_field=far_field)
    solid = ej.HalfSpace(E, 0.5) if kind == "elastic" else ej.KelvinVoigt(ej.HalfSpace(E, 0.5), 1e5)
    dyn, _ = build_dynamics(_scene(solid), grid)
    rng = np.random.default_rng(3)
    y = jnp.asarray(rng.uniform(0.0, 0.3, dyn.initial_state().shape))
    if far_field == "zero_pressure" and kind == "viscoelastic":
        y = y.at[-1].set(0.0)
    t, c = 0.4, 0.05

    def f(tt, yy):
        return dyn.implicit_rhs(tt, yy)

    mass = dyn.mass_matrix()
    b = jnp.asarray(rng.standard_normal(y.shape))
    for k in range(2):  # solve, then transpose solve
        got = dyn.factor(mass, f, t, y, c, LUFactors.of)[k](b)
        want = dense_factor(mass, f, t, y, c)[k](b)
        assert float(jnp.max(jnp.abs(got - want))) < 1e-9 * float(jnp.max(jnp.abs(want)))
    x = jnp.asarray(rng.standard_normal(y.shape))
    assert float(jnp.max(jnp.abs(dyn.mass_matvec(x) - mass @ x))) < 1e-12 * float(
        jnp.max(jnp.abs(mass @ x)))
