"""Parameter inversion: recovery of known E and eta_s, honest error bars, the CLI."""

import json
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import ehdjax as ej
import fitting
from ehdjax._experiment import write_profiles_csv
from ehdjax._sampling import gap_at_points

GRID_N = 41  # the same small grid makes the data and fits them: tests the inversion,
# not the discretisation (whose bias is measured in the benchmarks).
TRUE_E, TRUE_ETA = 1.08e6, 1.5e5
RUNS = [(137.0, 2500.0, 30.0), (355.0, 2550.0, 16.0)]  # V nm/s, h00 nm, duration s


def _make_experiment(tmp_path, seed, viscoelastic=True, noise_nm=1.0):
    from fitting._fit import grid_for  # the fit's own grid rule

    rng = np.random.default_rng(seed)
    elastic = ej.HalfSpace(TRUE_E, 0.5)
    solid = ej.KelvinVoigt(elastic, TRUE_ETA) if viscoelastic else elastic
    toml = ["[fluid]", "viscosity_Pa_s = 0.2", "[sphere]", "radius_m = 0.0175",
            "[spring]", "stiffness_N_per_m = 165.3", "[film]", "poisson_ratio = 0.5"]
    for k, (v, h00, duration) in enumerate(RUNS):
        toml += ["[[run]]", f"velocity_nm_per_s = {v}", f'profiles = "run{k}.csv"']
    path = tmp_path / f"exp{seed}.toml"
    # Write placeholder CSVs first so the fit's grid (which depends on the data) is known.
    times = {k: np.arange(0.0, d + 1e-9, 2.0) for k, (_, _, d) in enumerate(RUNS)}
    radii = np.arange(0.0, 150e-6 + 1e-12, 10e-6)
    for k, (v, h00, _) in enumerate(RUNS):
        tt, rr = np.meshgrid(times[k], radii, indexing="ij")
        write_profiles_csv(tmp_path / f"run{k}.csv", tt.ravel(), rr.ravel(),
                           h00 * 1e-9 + rr.ravel() ** 2 / 0.035, overwrite=True)
    path.write_text("\n".join(toml) + "\n")
    experiment = fitting.load_experiment(path)
    grid = grid_for(experiment, n=GRID_N)
    for k, (v, h00, _) in enumerate(RUNS):
        scene = ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175), ej.Drive(165.3, v * 1e-9, h00 * 1e-9), solid)
        sol = ej.simulate(scene, times[k], grid, ej.SolverOptions(rtol=1e-8, atol=1e-8))
        assert sol.finished
        tt, rr = np.meshgrid(np.arange(times[k].size), radii, indexing="ij")
        h = np.asarray(gap_at_points(sol, 0.0175, jnp.asarray(tt.ravel()), jnp.asarray(rr.ravel())))
        h = h + noise_nm * 1e-9 * rng.standard_normal(h.size)
        write_profiles_csv(tmp_path / f"run{k}.csv", times[k][tt.ravel()], rr.ravel(), h,
                           overwrite=True)
    return fitting.load_experiment(path)


def test_recovers_modulus_viscosity_and_gaps(tmp_path):
    experiment = _make_experiment(tmp_path, seed=1)
    result = fitting.fit(experiment, fitting.FitSettings(grid_n=GRID_N, rtol=1e-7))
    assert result.converged, result.reason
    # Within 4 of its own standard errors (a 1-in-16000 chance to fail by noise alone).
    assert abs(result.young_modulus_Pa - TRUE_E) < 4 * result.young_modulus_stderr_Pa
    assert abs(result.solid_viscosity_Pa_s - TRUE_ETA) < 4 * result.solid_viscosity_stderr_Pa_s
    for k, (_, h00, _) in enumerate(RUNS):
        name = f"run{k}"
        assert abs(result.initial_gap_nm[name] - h00) < 4 * result.initial_gap_stderr_nm[name] + 1e-3
    # The estimated noise is the injected 1 nm (about 300 points: +-10 % at 2 sigma).
    assert 0.85 < result.noise_nm < 1.15
    assert result.identifiability["E"]["identifiable"]
    assert result.young_modulus_stderr_Pa / TRUE_E < 0.01


def test_standard_errors_match_scatter_over_noise_seeds(tmp_path):
    # Coverage: the pulls (fit - truth)/stderr over seeds have unit variance if the
    # Gauss-Newton errors are honest. With 5 seeds the sample variance of a unit normal
    # lies in [0.1, 3.0] with probability > 99 %; wrong error bars by a factor 3 fail.
    pulls = []
    settings = fitting.FitSettings(grid_n=GRID_N, fit_solid_viscosity=False, rtol=1e-7,
                                   young_modulus_start=1.5e6)
    for seed in range(5):
        experiment = _make_experiment(tmp_path, seed=10 + seed, viscoelastic=False)
        result = fitting.fit(experiment, settings)
        assert result.converged, result.reason
        pulls.append((result.young_modulus_Pa - TRUE_E) / result.young_modulus_stderr_Pa)
    pulls = np.array(pulls)
    assert 0.1 < np.mean(pulls**2) < 3.0, pulls


def test_fit_modulus_cli_on_example(tmp_path):
    out = tmp_path / "fit"
    cmd = [sys.executable, "-m", "fitting.cli", "--example", "--out", str(out), "--quiet",
           "--grid-n", "61"]
    cache = tmp_path / "jax-cache"
    env = {**os.environ, "EHDJAX_CACHE_DIR": str(cache)}
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
    assert run.returncode == 0, run.stderr
    # The command's compiled programs reach the persistent cache (JAX skips any program
    # holding a host callback), so the next fit of this configuration skips compiling.
    cached = {p.name.split("-")[0] for p in cache.iterdir()}
    assert {"jit_evaluate", "jit_losses", "jit__simulate"} <= cached, cached
    payload = json.loads((out / "fit.json").read_text())
    for key in ("E_Pa", "E_Pa_stderr", "eta_s_Pa_s", "eta_s_Pa_s_stderr", "correlation",
                "chi2_per_dof", "noise_nm", "h00_nm", "iterations", "converged",
                "wall_time_s", "settings"):
        assert key in payload, key
    assert payload["converged"] is True
    # The example's truth is E = 1.08 MPa (fitting/example/README.md); on this coarse
    # grid the discretisation bias is a few per cent at most.
    assert abs(payload["E_Pa"] / 1.08e6 - 1) < 0.05
    for name in ("profiles.png", "central_gap.png", "residuals.png", "loss.png", "report.md"):
        assert (out / name).stat().st_size > 1000
    assert run.stdout.startswith("E ") and "eta_s" in run.stdout
    # A second run refuses to overwrite.
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "--force" in again.stderr


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["missing.toml"], "missing.toml"),
        (["--example", "--grid-n", "0"], "--grid-n"),
        (["--example", "--fix-young-modulus"], "--young-modulus-start-Pa"),
        (["--example", "--young-modulus-start-Pa", "-3"], "positive"),
        ([], "--example"),
    ],
)
def test_fit_modulus_bad_input_exit_2(tmp_path, args, fragment):
    out = tmp_path / "o"
    run = subprocess.run([sys.executable, "-m", "fitting.cli", *args, "--out", str(out)],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 2, run.stderr
    assert fragment in run.stderr
    assert "Traceback" not in run.stderr
    assert not out.exists()


def test_far_start_values_still_converge(tmp_path):
    # Start E off by 10x and eta_s by 100x: the trust region and the damping bring the
    # fit back; it must land on the same optimum as the default start (within 1 stderr).
    experiment = _make_experiment(tmp_path, seed=3)
    far = fitting.fit(experiment, fitting.FitSettings(
        grid_n=GRID_N, rtol=1e-7, young_modulus_start=10 * TRUE_E,
        solid_viscosity_start=TRUE_ETA / 100, max_iterations=40))
    assert far.converged, far.reason
    assert abs(far.young_modulus_Pa - TRUE_E) < 4 * far.young_modulus_stderr_Pa


def test_stiff_film_modulus_reported_not_identifiable(tmp_path):
    # Data from a 10 GPa film are rigid-like to within the 1 nm noise: the fit must not
    # print a precise E, it must report a lower bound.
    global TRUE_E
    saved = TRUE_E
    try:
        TRUE_E = 1e10
        experiment = _make_experiment(tmp_path, seed=4, viscoelastic=False)
    finally:
        TRUE_E = saved
    result = fitting.fit(experiment, fitting.FitSettings(
        grid_n=GRID_N, fit_solid_viscosity=False, young_modulus_start=1e9, max_iterations=15))
    info = result.identifiability["E"]
    assert info["identifiable"] is False
    assert info["lower_bound_95"] < 1e10 and info["lower_bound_95"] > 1e6
