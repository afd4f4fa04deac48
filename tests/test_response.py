"""The dynamic response G*(omega, D) (ehdjax.response) and the oscillating drive.

Scene: eta = 0.2 Pa s, R = 1.75 cm, a half-space of E = 1 GPa, nu = 0.5 at 20 Hz, so that
D_c = 8 R (eta omega / E*)^(2/3) = 0.99 um (E* = E / (1 - nu^2)) lies inside the range of
gaps; small grids. The slow-approach tests share one grid (GRID: one compilation per
film type).
"""

import argparse
import csv
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, optimize, special

import ehdjax as ej
from ehdjax._numerics import linearised as L
from ehdjax._numerics import response as R
from ehdjax._commands import response as response_cli
from ehdjax._physics.layer import layer_transfer

ETA, RADIUS, F_HZ, E, NU = 0.2, 0.0175, 20.0, 1e9, 0.5
OMEGA = 2 * np.pi * F_HZ
E_STAR = E / (1 - NU**2)
D_C = 8 * RADIUS * (ETA * OMEGA / E_STAR) ** (2 / 3)
FAR = ej.make_grid(161, r_max=20.0)  # the asymptote's grid (r_max = 10 leaves 1e-3)
GRID = ej.make_grid(81)  # the slow-approach tests' grid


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
        # 1e-8: the spectral sum inherits the eigenvector conditioning of A V = M V
        # diag(mu): 3-4.4e-11 measured across BLAS kernels; a wrong pole or weight is O(1).
        np.testing.assert_allclose(fast, slow, rtol=1e-8)


def test_G_does_not_depend_on_the_spring():
    grid = ej.make_grid(121)
    g = g_at(ej.HalfSpace(E, NU), [D_C], grid)[0, 0]
    for k in (1.0, 1e3, 1e7):
        coupled, x_hat = R.spring_coupled_response(scene(ej.HalfSpace(E, NU), k), F_HZ, D_C,
                                                   grid)
        # 1e-8: g is the spectral route's, which matches direct solves to 3-4e-11 (BLAS-
        # dependent); a spring leaking into G is O(1) at k = 1 N/m.
        assert abs(complex(coupled) - g) < 1e-8 * abs(g)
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
    # With E* = E / (2 (1 - nu^2)) instead (the two-identical-walls modulus), D_c is
    # 2^(2/3) times larger and the same crossover sits at 0.1684 of it.
    assert abs(x / 2 ** (2 / 3) - 0.1684) < 0.002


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


# --------------------------------------------------------------------------- approach


def approach_G(solid, gaps, velocity, freqs=(F_HZ,)):
    return np.asarray(ej.response(scene(solid), list(freqs), gaps, grid=GRID,
                                  approach_velocity=velocity).G)


def drainage_stiffness(velocity, d):
    """-dF/dD of the rigid drainage force F = 6 pi eta R^2 V / D, N/m."""
    return 6 * np.pi * ETA * RADIUS**2 * velocity / d**2


def test_approach_reduces_to_the_held_state_as_V_vanishes():
    gaps = np.array([0.3, 3.0]) * D_C
    for solid in (ej.HalfSpace(E, NU), ej.KelvinVoigt(ej.HalfSpace(E, NU), 3e6)):
        held = g_at(solid, gaps, GRID, method="solve")
        # 1e-11: at V = 0 the two routes differ by round-off (1.4e-14 measured); a wrong
        # V-independent term is O(1).
        np.testing.assert_allclose(approach_G(solid, gaps, 0.0), held, rtol=1e-11)
        tiny = 1e-12 * OMEGA * gaps[0]  # V / (omega D) = 1e-12
        np.testing.assert_allclose(approach_G(solid, gaps, tiny), held, rtol=1e-11)


def test_rigid_wall_gains_the_drainage_stiffness_exactly():
    """A rigid wall keeps h0 but not p0 = 3 eta R V / h^2: F = 6 pi eta R^2 (-dx0/dt) / x0
    linearised about x0 = D - V t adds the real 6 pi eta R^2 V / D^2 to G*. On the grid
    it is exactly -dF0/dD, the gap derivative of the base state's force (fixed grid)."""
    gaps = np.array([0.3, 3.0]) * D_C
    velocity = 1e-3 * OMEGA * D_C
    held = g_at(ej.Rigid(), gaps, GRID, method="solve")[0]
    dg = approach_G(ej.Rigid(), gaps, velocity)[0] - held
    dg2 = approach_G(ej.Rigid(), gaps, 2 * velocity)[0] - held
    # 1e-8: dg is a difference of two G* 300-3000x its size, so round-off leaves ~4e-11
    # |dg| (measured); a real imaginary drainage term, or one nonlinear in V, is O(|dg|).
    assert np.all(np.abs(dg.imag) < 1e-8 * np.abs(dg)), dg
    np.testing.assert_allclose(dg2, 2 * dg, rtol=1e-8)  # p0 is linear in V
    # 0.99914 here: the grid's accuracy (the rigid limit's, on make_grid(81))
    np.testing.assert_allclose(dg.real / drainage_stiffness(velocity, gaps), 1.0, atol=2e-3)
    sc = scene(ej.Rigid())
    a = jnp.asarray(R.force_weights(GRID))

    def base_force(d):
        _, p0, _ = L.base_state(sc, GRID, d, velocity)
        s = L._base_scales(sc, d)
        return jnp.dot(a, p0) * s.force

    for d, dgi in zip(gaps, dg):
        _, slope = jax.jvp(base_force, (jnp.asarray(d),), (jnp.asarray(1.0),))
        assert abs(dgi.real + float(slope)) < 1e-10 * abs(dgi), (dgi, slope)


def far_field_coefficient(omega_tau):
    """(dG*_V / (6 pi eta R^2 V / D^2) - 1) / (i (D_c/D)^(3/2)) at first order in the
    compliance, for the film's transfer K = 1 / (1 + i omega tau) (docs/response.md):
    -(2 K + omega K') 45 pi^2 / 2048 - (1 + K) 585 pi^2 / 32768."""
    k = 1 / (1 + 1j * omega_tau)
    omega_dk = -1j * omega_tau / (1 + 1j * omega_tau) ** 2
    return -(2 * k + omega_dk) * 45 * np.pi**2 / 2048 - (1 + k) * 585 * np.pi**2 / 32768


def test_soft_film_correction_is_first_order_in_V_with_its_far_field_coefficient():
    """The base pressure, the film's dimple and the drift all scale as V, so
    G*(V) - G*(0) is odd in V at first order. At D >> D_c, to first order in the
    compliance, it is (6 pi eta R^2 V / D^2) (1 + i coefficient (D_c/D)^(3/2)): for an
    elastic film -1305 pi^2 / 16384 = -0.786, the approach cuts G'' (the dimple widens
    the gap, and it opens as the film gives); for a Kelvin-Voigt film the film's lag
    (omega K') enters through the drift. Checked at 30 D_c against the rigid wall's
    change on the same grid (which removes the grid's error). At 0.3 D_c the real part
    has changed sign: there the approach lowers G'."""
    gaps = np.array([0.3, 30.0]) * D_C
    velocity = 1e-3 * OMEGA * gaps[0]  # V / (omega D) = 1e-3 at 0.3 D_c
    rigid = approach_G(ej.Rigid(), gaps, velocity)[0] - g_at(ej.Rigid(), gaps, GRID,
                                                             method="solve")[0]
    for omega_tau in (0.0, 1.0):
        solid = (ej.HalfSpace(E, NU) if omega_tau == 0 else
                 ej.KelvinVoigt(ej.HalfSpace(E, NU), omega_tau * E / OMEGA))
        held = g_at(solid, gaps, GRID, method="solve")[0]
        up, down, half = (approach_G(solid, gaps, v)[0] - held
                          for v in (velocity, -velocity, velocity / 2))
        odd, even = (up - down) / 2, (up + down) / 2
        assert np.all(np.abs(even) < 1e-2 * np.abs(odd)), (even, odd)
        assert np.all(np.abs(up - 2 * half) < 1e-2 * np.abs(up)), (up, half)
        coefficient = (odd[1] / rigid[1] - 1) / (1j * 30.0**-1.5)
        expected = far_field_coefficient(omega_tau)  # -0.7861; -0.3727 + 0.3050 i
        assert abs(coefficient - expected) < 1e-2 * abs(expected), (omega_tau, coefficient)
    held = g_at(ej.HalfSpace(E, NU), gaps[:1], GRID, method="solve")[0]
    corr = (approach_G(ej.HalfSpace(E, NU), gaps[:1], velocity)[0] - held) / (
        drainage_stiffness(velocity, gaps[:1]))
    assert corr[0].real < -0.3 and abs(corr[0].imag) < 0.3, corr  # -0.476 + 0.150 i


def test_approach_matches_the_time_domain_with_the_drift_of_its_base():
    """The motor approaches at V (V / (omega D) = 0.005) from 1.35 D to D = 0.3 D_c,
    with and without an oscillation A = D/1000 (k = 1e8 N/m: the sphere's amplitude is
    constant to 1e-3); the difference over the last two periods is fitted with slowly
    varying amplitudes (quadratic in t, with the mean and 2 omega parts of the
    nonlinearity). The response on the same physical grid matches to 3 % of the
    approach's correction (0.3 % measured at rtol 1e-9, 0.5 % at 1e-8, 3 % at 1e-7; the
    rest is second order in V); the frozen base without its drift misses by 65 %."""
    d = 0.3 * D_C
    velocity = 0.005 * OMEGA * d
    h00, amplitude, k = 1.35 * d, 1e-3 * d, 1e8
    period, n = 1 / F_HZ, 64
    t_end = (h00 - d) / velocity
    ts = t_end - 2 * period + period * np.arange(2 * n) / n
    d_mid = h00 - velocity * ts.mean()  # the window's mean gap (F/k is 1e-5 of it)
    f = np.sqrt(d_mid / h00)  # the same physical nodes as GRID at d_mid
    grid = ej.RadialGrid(n=GRID.n, r_max=GRID.r_max * f, r_core=GRID.r_core * f,
                         n_core=GRID.n_core)
    runs = []
    for a in (amplitude, 0.0):
        drive = ej.Drive(k, velocity, h00, oscillation_amplitude=a,
                         oscillation_frequency=F_HZ)
        sol = ej.simulate(ej.Scene(ej.Fluid(ETA), ej.Sphere(RADIUS), drive,
                                   ej.HalfSpace(E, NU)), ts, grid=grid,
                          options=ej.SolverOptions(rtol=1e-9, atol=1e-9))
        assert sol.finished
        runs.append((np.asarray(sol.force), np.asarray(sol.x0)))
    tau = (ts - ts.mean()) / period
    basis = np.stack([tau**k * fn for k in range(3) for fn in (
        np.cos(OMEGA * ts), -np.sin(OMEGA * ts), np.ones_like(ts),
        np.cos(2 * OMEGA * ts), np.sin(2 * OMEGA * ts))], axis=1)

    def amplitude_at_mid(y):
        c = np.linalg.lstsq(basis, y, rcond=None)[0]
        return c[0] + 1j * c[1]

    g_time = (amplitude_at_mid(runs[0][0] - runs[1][0])
              / -amplitude_at_mid(runs[0][1] - runs[1][1]))
    d_m = np.polyval(np.polyfit(ts - ts.mean(), runs[1][1], 2), 0.0)
    held = g_at(ej.HalfSpace(E, NU), [d_m], GRID, method="solve")[0, 0]
    model = approach_G(ej.HalfSpace(E, NU), [d_m], velocity)[0, 0]
    frozen = complex(L._approach_points(scene(ej.HalfSpace(E, NU)), jnp.asarray([OMEGA]),
                                        jnp.asarray([0]), jnp.asarray([d_m]), velocity,
                                        GRID, drift=False)[0])
    correction = model - held
    assert abs(g_time - model) < 0.03 * abs(correction), (g_time, model, held)
    assert abs(g_time - frozen) > 0.3 * abs(correction), (g_time, frozen, held)


def test_approach_model_is_jittable_and_differentiable_in_V_and_E():
    gaps = np.array([0.3, 3.0, 0.3]) * D_C
    freqs = jnp.array([F_HZ, F_HZ, 2 * F_HZ])
    v0 = 1e-3 * OMEGA * D_C
    model = ej.response_model(scene(ej.HalfSpace(E, NU)), gaps, GRID, approach_velocity=v0)

    @jax.jit
    def g_of(log_e, v):
        return model(scene(ej.HalfSpace(jnp.exp(log_e), NU)), freqs, approach_velocity=v)

    def jvp(x, t):  # one compiled program for the values and the derivatives
        return jax.jvp(g_of, tuple(map(jnp.asarray, x)), tuple(map(jnp.asarray, t)))

    x = (float(np.log(E)), v0)
    value, _ = jvp(x, (0.0, 0.0))
    np.testing.assert_allclose(np.asarray(value)[:2],
                               approach_G(ej.HalfSpace(E, NU), gaps[:2], v0)[0], rtol=1e-12)
    for tangent, h in (((1.0, 0.0), 1e-6), ((0.0, 1.0), 1e-3 * v0)):
        _, derivative = jvp(x, tangent)
        plus, _ = jvp([v + h * t for v, t in zip(x, tangent)], (0.0, 0.0))
        minus, _ = jvp([v - h * t for v, t in zip(x, tangent)], (0.0, 0.0))
        fd = np.asarray(plus - minus) / (2 * h)
        np.testing.assert_allclose(np.asarray(derivative), fd, rtol=1e-6)
    held_model = ej.response_model(scene(ej.HalfSpace(E, NU)), gaps, GRID)
    with pytest.raises(ValueError, match="approach_velocity"):
        held_model(scene(ej.HalfSpace(E, NU)), freqs, approach_velocity=v0)


def _command(tmp_path, *extra):
    return [sys.executable, "-m", "ehdjax.cli", "response",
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

    approach = tmp_path / "approach"
    done = subprocess.run(_command(tmp_path, *args[:-4], "--out", str(approach),
                                   "--grid-n", "81", "--no-plots",
                                   "--approach-velocity-nm-per-s", "1000"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "approaching at 1000 nm/s" in done.stdout
    assert sorted(p.name for p in approach.iterdir()) == ["response.csv"]
    with open(approach / "response.csv") as fh:
        moving = list(csv.DictReader(fh))
    assert list(moving[0]) == list(rows[0]) and len(moving) == len(rows)
    change = {float(r["D_nm"]): tuple(float(m[c]) / float(r[c]) - 1 for c in
                                      ("G_real_N_per_m", "G_imag_N_per_m"))
              for r, m in zip(rows[:3], moving[:3])}  # 20 Hz: 0.3, 1 and 3 D_c
    assert change[300.0][0] < 0 < change[3000.0][0] and change[3000.0][1] < 0, change
    # of the order of V / (omega D) = 3e-3 of the rigid G'' (8 % of G' at 3 D_c)
    assert all(abs(dg1) < 0.1 and abs(dg2) < 0.01 for dg1, dg2 in change.values()), change
    parser = argparse.ArgumentParser(prog="ehdjax")
    response_cli.add_parser(parser.add_subparsers(dest="command"))
    for bad in ("nan", "fast"):
        with pytest.raises(SystemExit) as stop:
            parser.parse_args(["response", "exp.toml", *args[:-2],
                               "--approach-velocity-nm-per-s", bad])
        assert stop.value.code == 2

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


def test_fine_grids_solve_directly():
    # Above SPECTRAL_MAX_NODES the eigenbasis loses accuracy (4.6e-4 relative on 1601
    # nodes, docs/response.md): response_model factors nothing there and solves each
    # point, exactly what method="solve" gives.
    from ehdjax._numerics.response import SPECTRAL_MAX_NODES, default_response_grid

    contact = ej.Contact(ej.Fluid(0.05), ej.Sphere(3e-3),
                         ej.KelvinVoigt(ej.HalfSpace(2e6, 0.5), 2000.0))
    grid = default_response_grid(SPECTRAL_MAX_NODES + 1)
    gaps = np.array([2e-7, 5e-6])
    model = ej.response_model(contact, gaps, grid)
    assert model.direct and model.spectra is None
    direct = np.asarray(ej.response(contact, [40.0], gaps, grid, method="solve").G)[0]
    # the same LU solves, compiled apart: round-off (1e-15 of |G*|) is all that differs
    np.testing.assert_allclose(np.asarray(model(contact, np.array([40.0, 40.0]))), direct,
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(ej.response(contact, [40.0], gaps, grid).G)[0],
                               direct, rtol=1e-12)
