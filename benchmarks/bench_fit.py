"""Fit benchmark: E and eta_s (and three h00) from three runs, about 19,000 points.

    python benchmarks/bench_fit.py [--grid-n 201] [--noise-nm 1.0] [--unroll-stages]

The comparison point (from the issue): an independent scipy ``least_squares`` fit with
finite-difference Jacobians on a numpy solver took about 70 s at N = 201 on this 2-core
machine and reached E to about 0.02 % and eta_s to about 0.5 % (standard errors).

Synthetic data: the paper's thick-film scene as a Kelvin-Voigt half-space (E = 1.08 MPa,
eta_s = 1.5e5 Pa s), runs at 69, 137 and 355 nm/s over 60 s, every 1 s, r = 0..200 um
every 2 um, 1 nm Gaussian noise, made on the same grid the fit uses (so the benchmark
measures the inversion, not the discretisation). Prints and writes
``benchmarks/results/fit.json`` with the time split (start scan, compile with the first
evaluation, iterations, the median of one residual+Jacobian evaluation of all runs, one
forward solve) and the recovered values.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._config

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import ehdjax as ej  # noqa: E402
import fitting  # noqa: E402
from ehdjax._experiment import write_profiles_csv  # noqa: E402
from ehdjax._sampling import gap_at_points  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_forward import machine_info  # noqa: E402

TRUE_E, TRUE_ETA = 1.08e6, 1.5e5
RUNS = [(69.0, 2600.0), (137.0, 2500.0), (355.0, 2550.0)]  # nm/s, nm


def make_data(folder: Path, grid_n: int, noise_nm: float, seed: int = 7):
    rng = np.random.default_rng(seed)
    times = np.arange(0.0, 60.0 + 1e-9, 1.0)
    radii = np.arange(0.0, 200e-6 + 1e-12, 2e-6)
    toml = ["[fluid]", "viscosity_Pa_s = 0.2", "[sphere]", "radius_m = 0.0175",
            "[spring]", "stiffness_N_per_m = 165.3", "[film]", "poisson_ratio = 0.5"]
    for v, h00 in RUNS:
        name = f"v{int(v)}"
        tt, rr = np.meshgrid(times, radii, indexing="ij")
        write_profiles_csv(folder / f"{name}.csv", tt.ravel(), rr.ravel(),
                           h00 * 1e-9 + rr.ravel() ** 2 / 0.035)
        toml += ["[[run]]", f"velocity_nm_per_s = {v}", f'profiles = "{name}.csv"']
    (folder / "experiment.toml").write_text("\n".join(toml) + "\n")
    experiment = fitting.load_experiment(folder / "experiment.toml")
    from ehdjax._runs import grid_for

    grid = grid_for(experiment, n=grid_n)
    solid = ej.KelvinVoigt(ej.HalfSpace(TRUE_E, 0.5), TRUE_ETA)
    n_points = 0
    for v, h00 in RUNS:
        scene = ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175),
                         ej.Drive(165.3, v * 1e-9, h00 * 1e-9), solid)
        sol = ej.simulate(scene, times, grid, ej.SolverOptions(rtol=1e-9, atol=1e-9))
        assert sol.finished, sol.message
        tt, rr = np.meshgrid(np.arange(times.size), radii, indexing="ij")
        h = np.asarray(gap_at_points(sol, 0.0175, tt.ravel(), rr.ravel()))
        h = h + noise_nm * 1e-9 * rng.standard_normal(h.size)
        write_profiles_csv(folder / f"v{int(v)}.csv", times[tt.ravel()], rr.ravel(), h,
                           overwrite=True)
        n_points += h.size
    return fitting.load_experiment(folder / "experiment.toml"), n_points


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid-n", type=int, default=201)
    ap.add_argument("--noise-nm", type=float, default=1.0)
    ap.add_argument("--unroll-stages", action="store_true",
                    help="FitSettings(unroll_stages=True): the solver's stages unrolled "
                         "(writes fit_unrolled.json)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        experiment, n_points = make_data(Path(tmp), args.grid_n, args.noise_nm)
        print(f"data: {n_points} points in {time.perf_counter() - t0:.1f} s", flush=True)
        settings = fitting.FitSettings(grid_n=args.grid_n, unroll_stages=args.unroll_stages)
        result = fitting.fit(experiment, settings,
                             progress=lambda s: print("  " + s, file=sys.stderr, flush=True))
        # Steady-state cost of one forward solve and one residual+Jacobian evaluation.
        from ehdjax._runs import grid_for, sampling_for, scene_for, solid_for

        run = experiment.runs[1]
        grid = grid_for(experiment, n=args.grid_n)
        scene = scene_for(experiment, run, solid_for(experiment, TRUE_E, TRUE_ETA))
        times = sampling_for(run, 1.0).times
        ej.simulate(scene, times, grid).h.block_until_ready()
        forward = []
        for _ in range(5):
            t1 = time.perf_counter()
            ej.simulate(scene, times, grid).h.block_until_ready()
            forward.append(time.perf_counter() - t1)
    e_rel = result.young_modulus_stderr_Pa / result.young_modulus_Pa
    eta_rel = result.solid_viscosity_stderr_Pa_s / result.solid_viscosity_Pa_s
    out = dict(
        machine=machine_info(), grid_n=args.grid_n, n_points=n_points,
        unroll_stages=args.unroll_stages,
        E_Pa=result.young_modulus_Pa, E_rel_stderr=e_rel,
        E_error_in_stderr=(result.young_modulus_Pa - TRUE_E) / result.young_modulus_stderr_Pa,
        eta_s_Pa_s=result.solid_viscosity_Pa_s, eta_s_rel_stderr=eta_rel,
        eta_s_error_in_stderr=(result.solid_viscosity_Pa_s - TRUE_ETA)
        / result.solid_viscosity_stderr_Pa_s,
        h00_nm=result.initial_gap_nm, noise_nm=result.noise_nm,
        iterations=result.iterations, converged=result.converged, reason=result.reason,
        wall_time_s=result.wall_time_s, timing_s=result.timing_s,
        one_forward_solve_s_median=statistics.median(forward),
        reference_scipy_least_squares_s=70.0,
    )
    path = Path(__file__).parent / "results" / (
        "fit_unrolled.json" if args.unroll_stages else "fit.json")
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    print(f"\nfit: {result.wall_time_s:.1f} s wall (compile included) for {n_points} points; "
          f"E = {result.young_modulus_Pa:.6g} Pa +- {100 * e_rel:.3f} %, eta_s = "
          f"{result.solid_viscosity_Pa_s:.6g} Pa s +- {100 * eta_rel:.2f} %; target <= 23 s "
          f"(a third of the 70 s scipy fit)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
