"""Drive programs: schedules of constant-velocity segments (approach, hold, retract)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ehdjax as ej
from ehdjax._numerics.integrate import _simulate
from test_solver import GRID, _volume_balance_error

K, H00, V = 165.3, 2.5e-6, 137e-9
PROGRAM = [[20.0, V], [5.0, 0.0], [20.0, -V]]  # approach, hold, retract (s, m/s)


def _scene(solid, **drive):
    return ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175), ej.Drive(K, initial_gap=H00, **drive),
                    solid)


def test_one_segment_is_the_approach_and_two_are_the_motor_stop():
    # The same equations by two routes (min(t, t_stop) against a sum of segments), the
    # same step ends: equal to round-off, with the same steps.
    ts = np.linspace(0.5, 40.0, 12)
    film = ej.HalfSpace(1.08e6, 0.5)
    for legacy, program in ((dict(velocity=V), [[40.0, V]]),
                            (dict(velocity=V, motor_stop=15.0), [[15.0, V], [25.0, 0.0]])):
        a = ej.simulate(_scene(film, **legacy), ts, GRID)
        b = ej.simulate(_scene(film, schedule=program), ts, GRID)
        assert a.finished and b.finished
        assert int(a.num_steps) == int(b.num_steps)
        assert np.max(np.abs(np.asarray(a.h) - np.asarray(b.h))) < 1e-15  # m


def _rigid_reference(program, ts):
    """Reynolds' rigid sphere on the spring, solved by scipy segment by segment:
    dx0/dt = -k (x0 - h00 + d(t)) x0 / (6 pi eta R^2)."""
    drag = 6 * np.pi * 0.2 * 0.0175**2
    ends = np.cumsum([d for d, _ in program])
    starts = ends - [d for d, _ in program]

    def travel(t):
        return sum(v * np.clip(t - s, 0.0, d) for s, (d, v) in zip(starts, program))

    x, out = H00, []
    for a, b in zip(np.r_[0.0, ends[:-1]], ends):
        inside = ts[(ts > a) & (ts <= b)]
        sol = solve_ivp(lambda t, y: -K * (y - H00 + travel(t)) * y / drag, (a, b), [x],
                        t_eval=inside, rtol=1e-11, atol=1e-20, method="LSODA",
                        dense_output=True)
        out.extend(sol.y[0])
        x = float(sol.sol(b)[0])
    x0 = np.asarray(out)
    return x0, K * (x0 - H00 + np.asarray([travel(t) for t in ts]))


@pytest.mark.parametrize("program", [PROGRAM, [[8.0, 3 * V], [4.0, 0.0], [10.0, -V],
                                                [6.0, 2 * V]]])
def test_rigid_sphere_follows_reynolds_on_any_schedule(program):
    # An independent ODE solve of F = 6 pi eta R^2 (-dx0/dt) / x0 with the spring law;
    # both at tight tolerance, so they agree to ~1e-7 of the force's range.
    ts = np.linspace(0.25, sum(d for d, _ in program), 60)
    sol = ej.simulate(_scene(ej.Rigid(), schedule=program), ts, GRID,
                      ej.SolverOptions(rtol=1e-10, atol=1e-10))
    assert sol.finished, sol.message
    x0, force = _rigid_reference(program, ts)
    scale = np.max(np.abs(force))
    assert np.max(np.abs(np.asarray(sol.force) - force)) < 1e-6 * scale
    assert np.max(np.abs(np.asarray(sol.x0) - x0)) < 1e-6 * H00


@pytest.mark.parametrize("program", [PROGRAM, [[8.0, 3 * V], [4.0, 0.0], [10.0, -V],
                                                [6.0, 2 * V]]])
def test_the_reports_rigid_curve_is_reynolds(program):
    # fitting's plots draw Reynolds' rigid sphere with their own integrator (exact steps
    # of the Bernoulli equation for 1/x0, second order): against the scipy solve above
    # at rtol 1e-11, within 1e-6 of h00 (a plot needs 1e-3; steps of 1/4000 of the run
    # gave 1.4e-7 on the first program).
    from types import SimpleNamespace

    from fitting._output.plots import rigid_central_gap

    ts = np.linspace(0.25, sum(d for d, _ in program), 60)
    experiment = SimpleNamespace(viscosity_Pa_s=0.2, radius_m=0.0175, stiffness_N_per_m=K)
    run = SimpleNamespace(segments=(np.asarray([d for d, _ in program]),
                                    np.asarray([v for _, v in program])))
    x0, _ = _rigid_reference(program, ts)
    assert np.max(np.abs(rigid_central_gap(experiment, run, H00, ts) - x0)) < 1e-6 * H00


@pytest.fixture(scope="module")
def thick_film_run():
    # Each velocity step starts a transient of milliseconds (the pressure adjusts), as
    # the start from rest does: saves spaced geometrically after each, then every 0.05 s,
    # keep the trapezoid rule of the volume balance at ~1e-6 (test_solver's spacing).
    after = np.logspace(-5, -1, 80, endpoint=False)
    ts = np.unique(np.r_[0.0, after, 20 + after, 25 + after, np.linspace(0.1, 45.0, 899),
                         [20 - 1e-4, 25 - 1e-4]])
    scene = _scene(ej.HalfSpace(1.08e6, 0.5), schedule=PROGRAM)
    return scene, ts, ej.simulate(scene, ts, GRID, ej.SolverOptions(rtol=1e-9, atol=1e-9))


def test_approach_hold_retract_conserves_fluid_volume(thick_film_run):
    # Fluid volume inside r_max changes by the time integral of the boundary flux, across
    # every segment end (trapezoid on the saves: 1e-5, as for the plain approach).
    scene, _, sol = thick_film_run
    assert _volume_balance_error(scene, sol) < 1e-5


def test_gap_and_force_are_continuous_across_segment_ends(thick_film_run):
    # The velocity steps at 20 s and 25 s; the gap and force do not (the spring and the
    # fluid are not inertial): over 2e-4 s they change by the rate times 2e-4, i.e. by
    # well under 1e-3 of their change over a segment.
    _, ts, sol = thick_film_run
    h, f = np.asarray(sol.h[:, 0]), np.asarray(sol.force)
    for end in (20.0, 25.0):
        a, b = np.searchsorted(ts, end - 1e-4), np.searchsorted(ts, end + 1e-4)
        assert abs(h[b] - h[a]) < 1e-3 * (np.max(h) - np.min(h))
        assert abs(f[b] - f[a]) < 1e-3 * np.max(np.abs(f))


def test_retraction_reverses_the_force(thick_film_run):
    # Approaching, the drainage force repels (F > 0); a few seconds into the retraction
    # the fluid pulls the sphere back (F < 0, the fluid in tension), and the most
    # negative pressure is reported below zero.
    _, ts, sol = thick_film_run
    f = np.asarray(sol.force)
    assert np.all(f[(ts > 1.0) & (ts <= 25.0)] > 0)
    assert np.all(f[ts > 30.0] < 0)
    from ehdjax._commands.simulate import min_pressure

    assert min_pressure(sol) < 0 and min_pressure(sol) == pytest.approx(
        float(np.min(np.asarray(sol.p))))


def test_schedule_grid_convergence():
    # Second-order spatial convergence of the central gap through the whole program:
    # each halving of the spacing cuts the change between successive grids by about 4.
    ts = np.linspace(1.0, 45.0, 23)
    scene = _scene(ej.HalfSpace(1.08e6, 0.5), schedule=PROGRAM)
    h = [np.asarray(ej.simulate(scene, ts, ej.make_grid(n=n),
                                ej.SolverOptions(rtol=1e-9, atol=1e-9)).h[:, 0])
         for n in (31, 61, 121)]
    d1, d2 = np.max(np.abs(h[0] - h[1])), np.max(np.abs(h[1] - h[2]))
    assert 2.8 < d1 / d2 < 6.0, (d1, d2)


def test_new_schedule_values_reuse_the_program_and_have_gradients():
    # Durations and velocities are traced: another program of the same length does not
    # recompile, and d(final force)/d(velocities) matches central differences.
    film = ej.HalfSpace(1.08e6, 0.5)
    ts = jnp.linspace(1.0, 30.0, 4)
    before = _simulate._cache_size()

    def final_force(velocities):
        scene = _scene(film, schedule=ej.Schedule(jnp.asarray([10.0, 5.0, 15.0]), velocities))
        return ej.simulate(scene, ts, GRID, ej.SolverOptions(rtol=1e-10, atol=1e-10)).force[-1]

    v0 = jnp.asarray([2 * V, 0.0, -V])
    grad = np.asarray(jax.grad(final_force)(v0))
    final_force(jnp.asarray([V, 0.0, -2 * V]))
    assert _simulate._cache_size() - before <= 2  # the primal and the derivative program
    for k in (0, 2):
        dv = jnp.zeros(3).at[k].set(1e-3 * V)
        fd = (final_force(v0 + dv) - final_force(v0 - dv)) / (2e-3 * V)
        assert float(grad[k]) == pytest.approx(float(fd), rel=1e-4)


@pytest.mark.parametrize("kwargs, message", [
    (dict(schedule=[[0.0, V]]), "Schedule.durations"),
    (dict(schedule=[[5.0, 0.0]]), "every segment of the schedule holds"),
    (dict(schedule=[5.0, V]), "pairs"),
    (dict(schedule=[[5.0, V]], velocity=V), "not both"),
])
def test_bad_schedules_are_refused(kwargs, message):
    with pytest.raises(ej.SceneError, match=message):
        ej.Drive(K, initial_gap=H00, **kwargs)


AFM_CASE = Path(__file__).parent / "data" / "fit" / "afm_force_kv"


def _fit_command(tmp_path, run_table: str, files=None):
    """``fit-modulus`` on an experiment with one [[run]] table (TOML text)."""
    for name, text in (files or {}).items():
        (tmp_path / name).write_text(text)
    toml = (AFM_CASE / "experiment.toml").read_text().split("[[run]]")[0] + run_table
    (tmp_path / "exp.toml").write_text(toml)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "fitting.cli", str(tmp_path / "exp.toml"),
                           "--out", str(out), "--quiet"], capture_output=True, text=True,
                          timeout=300)
    return proc, out


FORCE_CSV = "t_s,F_N\n0.01,1e-10\n0.02,2e-10\n0.03,3e-10\n"


@pytest.mark.parametrize("run_table, files, message", [
    ('[[run]]\nschedule = [0.1, 20000.0]\nforce = "f.csv"\n', {"f.csv": FORCE_CSV},
     "[[run]] #1: schedule[0] must be a pair [duration_s, velocity_nm_per_s]"),
    ('[[run]]\nschedule = [[0.0, 20000.0]]\nforce = "f.csv"\n', {"f.csv": FORCE_CSV},
     "[[run]] #1: schedule[0]: duration_s must be positive, got 0.0"),
    ('[[run]]\nschedule = [[-1, 20000.0]]\nforce = "f.csv"\n', {"f.csv": FORCE_CSV},
     "schedule[0]: duration_s must be positive, got -1"),
    ('[[run]]\nschedule = [[0.1, 20000.0]]\nvelocity_nm_per_s = 5\nforce = "f.csv"\n',
     {"f.csv": FORCE_CSV}, "schedule replaces velocity_nm_per_s"),
    ('[[run]]\nschedule = [[0.1, 20000.0]]\nforce = "f.csv"\n',
     {"f.csv": "t_s,force_N\n0.01,1e-10\n"}, "f.csv: line 1: header is missing column(s) F_N"),
    ('[[run]]\nschedule = [[0.1, 20000.0]]\ninitial_gap_nm = 2000\n', {},
     "[[run]] #1: has neither profiles nor force to fit"),
    ('[[run]]\nschedule = [[0.1, 20000.0]]\ninitial_gap_nm = 2000\nfit_until_gap_nm = 20\n',
     {}, "[[run]] #1: fit_until_gap_nm cuts a force curve, and this run has none"),
    ('[[run]]\nschedule = [[0.1, 20000.0]]\nforce = "f.csv"\nfit_until_gap_nm = 0.5\n',
     {"f.csv": FORCE_CSV}, "fit_until_gap_nm = 0.5 is below the model's minimum-gap floor"),
])
def test_bad_schedule_or_force_input_is_one_line_exit_2_nothing_written(
        tmp_path, run_table, files, message):
    proc, out = _fit_command(tmp_path, run_table, files)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and proc.stderr.startswith("fit-modulus: error:")
    assert len(proc.stderr.strip().splitlines()) == 1 and ".py" not in proc.stderr
    assert not out.exists()
