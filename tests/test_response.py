"""The dynamic response G*(omega, D) (ehdjax.response) and the oscillating drive.

Scene: eta = 0.2 Pa s, R = 1.75 cm, a half-space of E = 1 GPa, nu = 0.5 at 20 Hz, so that
D_c = 8 R (eta omega / E*)^(2/3) = 0.99 um lies inside the range of gaps; small grids.
"""

import csv
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, optimize, special

import ehdjax as ej
from ehdjax import _response as R
from ehdjax._layer import layer_transfer

ETA, RADIUS, F_HZ, E, NU = 0.2, 0.0175, 20.0, 1e9, 0.5
OMEGA = 2 * np.pi * F_HZ
E_STAR = E / (1 - NU**2)
D_C = 8 * RADIUS * (ETA * OMEGA / E_STAR) ** (2 / 3)
FAR = ej.make_grid(161, r_max=20.0)  # the asymptote's grid (r_max = 10 leaves 1e-3)


def scene(solid, stiffness=165.3):
    return ej.Scene(ej.Fluid(ETA), ej.Sphere(RADIUS), ej.Drive(stiffness, 1e-7, 1e-6), solid)


def g_at(solid, gaps, grid, freqs=(F_HZ,), **kw):
    return np.asarray(ej.response(scene(solid), list(freqs), gaps, grid=grid, **kw).G)


def first_order_G_real(d):
    """G' = (27 pi^3 / (8 sqrt 2)) eta^2 omega^2 R^(7/2) / (E* D^(5/2)) (docs/response.md)."""
    return (27 * np.pi**3 / (8 * np.sqrt(2)) * ETA**2 * OMEGA**2 * RADIUS**3.5
            / (E_STAR * d**2.5))


def test_rigid_limit_converges_at_second_order():
    gaps = np.array([3e-7, 3e-6])
    errors = []
    for n in (61, 121, 241):
        res = ej.response(scene(ej.Rigid()), [F_HZ], gaps, grid=ej.make_grid(n))
        g = np.asarray(res.G)[0]
        rigid = np.asarray(res.rigid)[0]
        assert np.all(np.abs(g.real) <= 1e-12 * np.abs(g.imag))  # G' = 0
        np.testing.assert_allclose(rigid, 6 * np.pi * ETA * RADIUS**2 * OMEGA / gaps)
        err = g.imag / rigid - 1
        assert abs(err[0] - err[1]) < 1e-13  # the same in every gap's own units
        errors.append(err[0])
    # The matched far field carries the outer force to leading order, pi r_max^2 p_N
    # instead of pi c / (1 + r_max^2): a fixed -1/(1 + r_max^2)^2; the rest is the grid's.
    grid_error = np.array(errors) + 1.0 / (1.0 + 10.0**2) ** 2
    order = np.log2(grid_error[:-1] / grid_error[1:])
    assert np.all((order > 1.8) & (order < 2.2)), order
    assert abs(errors[-1]) < 5e-4


def test_spectral_route_equals_direct_solves():
    grid = ej.make_grid(121)
    gaps = np.array([0.1, 1.0, 10.0]) * D_C
    for solid in (ej.HalfSpace(E, NU), ej.KelvinVoigt(ej.HalfSpace(E, NU), 3e6)):
        fast = g_at(solid, gaps, grid, freqs=(5.0, F_HZ))
        slow = g_at(solid, gaps, grid, freqs=(5.0, F_HZ), method="solve")
        np.testing.assert_allclose(fast, slow, rtol=1e-9)


def test_G_does_not_depend_on_the_spring():
    grid = ej.make_grid(121)
    g = g_at(ej.HalfSpace(E, NU), [D_C], grid)[0, 0]
    for k in (1.0, 1e3, 1e7):
        coupled, x_hat = R.spring_coupled_response(scene(ej.HalfSpace(E, NU), k), F_HZ, D_C,
                                                   grid)
        assert abs(complex(coupled) - g) < 1e-10 * abs(g)
        assert abs(complex(x_hat) - (-1 / (1 + g / k))) < 1e-10  # x0_hat / A


def test_time_domain_oscillation_matches_linear_response():
    """Motor travel A sin(omega t), A = D/1000, about a held gap on a soft half-space,
    4 periods from rest at default tolerances; F and x0 projected on e^{i omega t} over
    the last period. D = 0.3 D_c and 3 D_c."""
    grid = ej.make_grid(121)
    period, n = 1 / F_HZ, 64
    for d in (0.3e-6, 3e-6):
        a = 1e-3 * d
        # k large: the spring's relaxation time 6 pi eta R^2 / (k D) << the period.
        drive = ej.Drive(1e6, OMEGA * a, d, motor_stop=0.0, oscillation_amplitude=a,
                         oscillation_frequency=F_HZ)
        sc = ej.Scene(ej.Fluid(ETA), ej.Sphere(RADIUS), drive, ej.HalfSpace(E, NU))
        ts = 3 * period + period * np.arange(n + 1) / n
        sol = ej.simulate(sc, ts, grid=grid)
        assert sol.finished
        phase = np.exp(-1j * OMEGA * ts[:-1])
        f_hat = 2 * np.mean(np.asarray(sol.force)[:-1] * phase)
        x_hat = 2 * np.mean((np.asarray(sol.x0)[:-1] - d) * phase)
        g_time = f_hat / -x_hat
        g_lin = complex(ej.response(sc, [F_HZ], [d], grid=grid).G[0, 0])
        assert abs(g_time - g_lin) < 5e-3 * abs(g_lin), (d, g_time, g_lin)


def test_far_field_follows_the_first_order_asymptote():
    ratios = np.array([3.0, 10.0, 100.0])
    res = ej.response(scene(ej.HalfSpace(E, NU)), [F_HZ], ratios * D_C, grid=FAR)
    g = np.asarray(res.G)[0]
    dev = g.real / first_order_G_real(ratios * D_C) - 1
    assert abs(dev[-1]) < 1e-3  # the grid's accuracy (N = 161, r_max = 20): 6.5e-4
    # The next odd order is (D_c/D)^3 relative: the approach to the asymptote.
    slope = np.log((dev[0] - dev[-1]) / (dev[1] - dev[-1])) / np.log(ratios[1] / ratios[0])
    assert 2.7 < slope < 3.3, slope
    assert abs(g.imag[-1] / np.asarray(res.rigid)[0, -1] - 1) < 1e-3  # 6.8e-4 here


def test_crossover_location_in_units_of_D_c():
    def excess(log_x):
        g = g_at(ej.HalfSpace(E, NU), [np.exp(log_x) * D_C], FAR)[0, 0]
        return g.real - g.imag

    x = np.exp(optimize.brentq(excess, np.log(0.05), np.log(2.0), xtol=1e-6))
    assert abs(x - 0.2674) < 0.003, x  # docs/response.md: 0.2674 converged


def test_bonded_layer_asymptote_follows_its_compliance():
    """At D = 100 D_c, G' / G'_half-space = Int x^2 K1(x)^2 C(x T/L) dx / (3 pi^2 / 32)."""
    d = 100 * D_C
    length = np.sqrt(2 * RADIUS * d)
    g_half = g_at(ej.HalfSpace(E, NU), [d], FAR)[0, 0]
    for t in (0.3, 1.0):
        g_layer = g_at(ej.BondedLayer(E, NU, t * length), [d], FAR)[0, 0]
        expected = integrate.quad(
            lambda x: x**2 * special.k1(x) ** 2 * float(layer_transfer(x * t, NU)), 0, 60,
            limit=200)[0] / (3 * np.pi**2 / 32)
        assert abs(g_layer.real / g_half.real / expected - 1) < 2e-3, t


def test_kelvin_voigt_stiffens_as_its_complex_modulus():
    """omega tau = 30: the film's first-order response is the elastic one times
    E / (E + i omega eta_s)."""
    d = 100 * D_C
    wt = 30.0
    g_rigid = g_at(ej.Rigid(), [d], FAR)[0, 0]
    g_el = g_at(ej.HalfSpace(E, NU), [d], FAR)[0, 0]
    g_kv = g_at(ej.KelvinVoigt(ej.HalfSpace(E, NU), wt * E / OMEGA), [d], FAR)[0, 0]
    expected = 1 / (1 + 1j * wt)
    assert abs((g_kv - g_rigid) / (g_el - g_rigid) - expected) < 1e-3 * abs(expected)


def test_response_model_is_jittable_and_forward_differentiable():
    gaps = np.array([0.3, 1.0, 3.0]) * D_C
    freqs = jnp.array([F_HZ, 2 * F_HZ, F_HZ])
    grid = ej.make_grid(81)
    model = ej.response_model(scene(ej.KelvinVoigt(ej.HalfSpace(E, NU), 1e6)), gaps, grid)

    @jax.jit
    def g_of(log_e, log_eta_s):
        solid = ej.KelvinVoigt(ej.HalfSpace(jnp.exp(log_e), NU), jnp.exp(log_eta_s))
        return model(scene(solid), freqs)

    x = (jnp.log(E), jnp.log(1e6))
    direct = ej.response(scene(ej.KelvinVoigt(ej.HalfSpace(E, NU), 1e6)), [F_HZ], gaps[[0, 2]],
                         grid=grid)
    np.testing.assert_allclose(np.asarray(g_of(*x))[[0, 2]], np.asarray(direct.G)[0],
                               rtol=1e-12)
    for i in range(2):
        tangent = [0.0, 0.0]
        tangent[i] = 1.0
        _, jvp = jax.jvp(g_of, x, tuple(jnp.asarray(t) for t in tangent))
        h = 1e-6
        plus = [v + h * t for v, t in zip(x, tangent)]
        minus = [v - h * t for v, t in zip(x, tangent)]
        fd = (g_of(*plus) - g_of(*minus)) / (2 * h)
        np.testing.assert_allclose(np.asarray(jvp), np.asarray(fd), rtol=1e-6, atol=1e-9)


def _command(tmp_path, *extra):
    return [sys.executable, "-m", "ehdjax._response_cli", "response",
            str(tmp_path / "exp.toml"), *extra]


def test_command_writes_the_table_and_refuses_bad_input(tmp_path):
    (tmp_path / "exp.toml").write_text(
        "[fluid]\nviscosity_Pa_s = 0.2\n[sphere]\nradius_m = 0.0175\n"
        "[film]\npoisson_ratio = 0.5\n")  # no [spring], no [[run]]
    out = tmp_path / "out"
    args = ["--young-modulus-Pa", "1e9", "--frequency-Hz", "20,200",
            "--gaps-nm", "300,1000,3000", "--out", str(out), "--grid-n", "81"]
    done = subprocess.run(_command(tmp_path, *args), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["response.csv", "response.png"]
    with open(out / "response.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["f_Hz", "D_nm", "G_real_N_per_m", "G_imag_N_per_m"]
    assert [(float(r["f_Hz"]), float(r["D_nm"])) for r in rows] == [
        (f, d) for f in (20.0, 200.0) for d in (300.0, 1000.0, 3000.0)]
    assert all(float(r["G_imag_N_per_m"]) > 0 and float(r["G_real_N_per_m"]) > 0
               for r in rows)

    again = subprocess.run(_command(tmp_path, *args), capture_output=True, text=True,
                           timeout=300)  # the folder exists: refused
    assert again.returncode == 2 and "--force" in again.stderr
    bad = subprocess.run(_command(tmp_path, *args[:4], "--gaps-nm", "300,-5",
                                  "--out", str(tmp_path / "o2")),
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "gaps" in bad.stderr
    (tmp_path / "exp.toml").write_text("[fluid]\nviscosity_Pa_s = 0.2\n[sphere]\n"
                                       "radius_m = 0.0175\n")
    no_film = subprocess.run(_command(tmp_path, *args, "--force"),
                             capture_output=True, text=True, timeout=300)
    assert no_film.returncode == 2
    assert "[film]" in no_film.stderr and "Traceback" not in no_film.stderr
    assert len(no_film.stderr.strip().splitlines()) == 1
    assert (out / "response.csv").exists()  # a refused run leaves the results
