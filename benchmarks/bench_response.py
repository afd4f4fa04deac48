"""Response benchmark: the G*(D) curve by ``ehdjax.response`` against the time-domain route.

Scene: eta = 0.2 Pa s, R = 1.75 cm, half-space E = 1 GPa, nu = 0.5 (D_c = 0.99 um at
20 Hz). Timed, each warm (median of the repeats after a first, compiling call, reported
apart), interleaved so load from other processes falls on all alike:

- ``spectral``: ``ehdjax.response`` at 3 frequencies (5, 20, 80 Hz) x 50 gaps
  (0.1-10 um, log-spaced) on the default response grid (N = 401), the route the command
  takes (one eigen-decomposition per grid, cached; O(N) per point);
- ``model``: the same 150 points through a jitted ``response_model`` call (what a fit
  evaluates per iteration);
- ``solve``: the same 150 points by one complex LU each (``method="solve"``, vmapped);
- ``time_domain``: the route it replaces, one ``ehdjax.simulate`` of the oscillating
  drive (A = D / 1000 at 20 Hz, D = 1 um, k = 1e6 N/m) from rest to 4 periods at default
  tolerances on the time-domain default grid (N = 241), projected on e^{i omega t} over
  the last period: one (f, D) point. Its steps per period are recorded.

Run from the repository root::

    python benchmarks/bench_response.py          # about a minute on 2 cores

Writes ``benchmarks/results/response.json``.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("PJRT_NPROC", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import ehdjax as ej  # noqa: E402

ETA, RADIUS, E, NU = 0.2, 0.0175, 1e9, 0.5
FREQS = np.array([5.0, 20.0, 80.0])
GAPS = np.geomspace(1e-7, 1e-5, 50)
REPEATS = 7


def scene(drive=None):
    drive = ej.Drive(165.3, 1e-7, 1e-6) if drive is None else drive
    return ej.Scene(ej.Fluid(ETA), ej.Sphere(RADIUS), drive, ej.HalfSpace(E, NU))


def main():
    grid = ej.make_grid(401, r_max=200.0, core_fraction=0.5)
    sc = scene()
    ff, dd = np.meshgrid(FREQS, GAPS, indexing="ij")
    model = ej.response_model(sc, dd.ravel(), grid)
    model_fn = jax.jit(lambda m, s, f: m(s, f))
    f_flat = jax.numpy.asarray(ff.ravel())

    def spectral():
        return np.asarray(ej.response(sc, FREQS, GAPS, grid=grid).G)

    def via_model():
        return np.asarray(model_fn(model, sc, f_flat))

    def solve():
        return np.asarray(ej.response(sc, FREQS, GAPS, grid=grid, method="solve").G)

    f0, d0, periods, n = 20.0, 1e-6, 4, 64
    a = 1e-3 * d0
    om = 2 * np.pi * f0
    osc = scene(ej.Drive(1e6, om * a, d0, motor_stop=0.0, oscillation_amplitude=a,
                         oscillation_frequency=f0))
    ts = (periods - 1) / f0 + np.arange(n + 1) / (n * f0)
    tgrid = ej.make_grid(241)
    stats = {}

    def time_domain():
        sol = ej.simulate(osc, ts, grid=tgrid)
        phase = np.exp(-1j * om * ts[:-1])
        f_hat = 2 * np.mean(np.asarray(sol.force)[:-1] * phase)
        x_hat = 2 * np.mean((np.asarray(sol.x0)[:-1] - d0) * phase)
        stats["steps"] = int(sol.num_steps)
        return f_hat / -x_hat

    routes = {"spectral": spectral, "model": via_model, "solve": solve,
              "time_domain": time_domain}
    first, times = {}, {k: [] for k in routes}
    for name, fn in routes.items():
        t = time.perf_counter()
        fn()
        first[name] = time.perf_counter() - t
    for _ in range(REPEATS):
        for name, fn in routes.items():
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    g_spec, g_solve = spectral(), solve()
    g_time = time_domain()
    g_lin = complex(ej.response(osc, [f0], [d0], grid=tgrid).G[0, 0])
    # steps per period in the periodic regime: 8 periods minus 4
    sol8 = ej.simulate(osc, 7 / f0 + np.arange(n + 1) / (n * f0), grid=tgrid)
    result = {
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.node()}",
        "date": time.strftime("%Y-%m-%d"),
        "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                 text=True).stdout.strip(),
        "points": int(FREQS.size * GAPS.size),
        "grid_n_response": grid.n,
        "grid_n_time_domain": tgrid.n,
        "median_s": {k: float(np.median(v)) for k, v in times.items()},
        "first_call_s": first,
        "repeats": REPEATS,
        "spectral_vs_solve_max_rel": float(np.max(np.abs(g_spec - g_solve) / np.abs(g_solve))),
        "time_domain_vs_linear_rel": abs(g_time - g_lin) / abs(g_lin),
        "time_domain_steps_4_periods": stats["steps"],
        "time_domain_steps_8_periods": int(sol8.num_steps),
        "steps_per_period_periodic": (int(sol8.num_steps) - stats["steps"]) / 4,
    }
    print(json.dumps(result, indent=2))
    out = Path(__file__).parent / "results" / "response.json"
    out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
