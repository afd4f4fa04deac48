"""``ehdjax simulate --no-plots`` rewritten as a plain numpy/scipy script (elastic half-space).

    python benchmarks/simulate_scipy.py EXPERIMENT.toml --young-modulus-Pa 1.08e6 --out DIR

The comparison ``benchmarks/bench_commands.py`` times against the command. It does the
same solves as the command: the same experiment reader and grid (``ehdjax._experiment.load``,
``ehdjax._experiment.layout``: numpy only), the same discretisation (``baseline_scipy``: ehdjax's
influence matrix and finite volumes, re-implemented dynamics and analytic Jacobian),
integrated by scipy's BDF with the motor stop as a restart, and writes the same files:
``DIR/<stem>.csv`` (t_s, r_um, h_nm at every measured point) and ``DIR/<stem>.force.csv``
(t_s, F_N, x0_nm, h_center_nm). It never imports JAX.

Accuracy: by default rtol 1e-6, atol 1e-9, which reaches the same time-integration error
as ehdjax's default options (rtol = atol = 1e-6) on the paper scene: 0.0008 nm both
(``benchmarks/bench_forward.py``); both then carry the grid's own error (0.07 nm at
N = 241). ``bench_commands.py`` reports the largest difference between the two outputs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see ehdjax._commands.environment

import numpy as np  # noqa: E402

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, _HERE)
sys.path.insert(0, os.path.dirname(_HERE))

from baseline_scipy import HalfSpaceProblem, solve_segments  # noqa: E402
from ehdjax._experiment.load import load_experiment  # noqa: E402
from ehdjax._experiment.layout import experiment_grid, run_sampling  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment")
    ap.add_argument("--young-modulus-Pa", type=float, required=True, dest="E")
    ap.add_argument("--out", required=True)
    ap.add_argument("--grid-n", type=int, default=241)
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--atol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    exp = load_experiment(args.experiment)
    if exp.thickness_m is not None:
        raise SystemExit("simulate_scipy: half-space films only")
    grid = experiment_grid(exp, n=args.grid_n)
    os.makedirs(args.out, exist_ok=True)
    for run in exp.runs:
        prob = HalfSpaceProblem.build(
            grid, exp.viscosity_Pa_s, exp.radius_m, exp.stiffness_N_per_m,
            run.velocity_m_per_s, run.initial_gap_m, args.E, exp.poisson_ratio,
            run.motor_stop_s)
        sampling = run_sampling(run, prob.radius)
        states = solve_segments(prob, sampling.times, args.rtol, args.atol)
        t_hat = sampling.times / prob.time
        w = np.empty((len(states), grid.n))
        x0 = np.empty(len(states))
        force = np.empty(len(states))
        for i, (t, p) in enumerate(zip(t_hat, states)):
            w[i], x0[i] = prob.deflection_and_x0(t, p)
            force[i] = float(prob.a @ p) * prob.pressure * prob.radius**2
        r_nodes = grid.r * prob.radius
        # the gap at each measured point: parabola exact, w linear between nodes
        j = np.clip(np.searchsorted(r_nodes, sampling.r_m, side="right") - 1, 0, grid.n - 2)
        lam = (sampling.r_m - r_nodes[j]) / (r_nodes[j + 1] - r_nodes[j])
        k = sampling.time_index
        h = (x0[k] + sampling.r_m**2 / (2.0 * exp.radius_m)
             + (1.0 - lam) * w[k, j] + lam * w[k, j + 1])
        rows = np.column_stack([sampling.times[k], sampling.r_m * 1e6, h * 1e9])
        with open(os.path.join(args.out, f"{run.name}.csv"), "w") as fh:
            fh.write("t_s,r_um,h_nm\n")
            np.savetxt(fh, rows, delimiter=",", fmt="%.10g")
        h_center = x0 + w[:, 0]
        frows = np.column_stack([sampling.times, force, x0 * 1e9, h_center * 1e9])
        with open(os.path.join(args.out, f"{run.name}.force.csv"), "w") as fh:
            fh.write("t_s,F_N,x0_nm,h_center_nm\n")
            np.savetxt(fh, frows, delimiter=",", fmt="%.10g")
    print(f"wrote {2 * len(exp.runs)} files to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
