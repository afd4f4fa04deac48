"""What the half-space assumption does to a fitted E on a 330 um film (issue: bonded layer).

    python benchmarks/layer_fit_bias.py

Synthetic data from the bonded-layer model (T = 330 um, E = 1.08 MPa, nu = 0.5, elastic;
runs at 137 and 355 nm/s, 40 s, every 2 s, r = 0..200 um every 5 um, 1 nm noise), fitted
twice with ``fitting.fit``: once as a half-space (no ``thickness_um``), once as the layer.
Prints and writes ``benchmarks/results/layer_fit_bias.json``.
"""

from __future__ import annotations

import datetime
import json
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._commands.environment

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import ehdjax as ej  # noqa: E402
import fitting  # noqa: E402
from ehdjax._experiment.columns import write_profiles_csv  # noqa: E402
from ehdjax._experiment.layout import experiment_grid as grid_for  # noqa: E402
from ehdjax._experiment.layout import run_sampling as sampling_for  # noqa: E402
from ehdjax._experiment.scenes import scene_for  # noqa: E402
from ehdjax._physics.sampling import gap_at_points  # noqa: E402

TRUE_E, THICKNESS_UM, GRID_N = 1.08e6, 330.0, 121
RUNS = [(137.0, 2500.0), (355.0, 2550.0)]


def write_experiment(folder: Path, thickness: bool):
    toml = ["[fluid]", "viscosity_Pa_s = 0.2", "[sphere]", "radius_m = 0.0175",
            "[spring]", "stiffness_N_per_m = 165.3", "[film]", "poisson_ratio = 0.5"]
    if thickness:
        toml.append(f"thickness_um = {THICKNESS_UM}")
    for v, h00 in RUNS:
        toml += ["[[run]]", f"velocity_nm_per_s = {v}", f'profiles = "v{int(v)}.csv"',
                 f"initial_gap_nm = {h00}"]
    path = folder / ("layer.toml" if thickness else "halfspace.toml")
    path.write_text("\n".join(toml) + "\n")
    return path


def main() -> int:
    rng = np.random.default_rng(11)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        times = np.arange(0.0, 40.0 + 1e-9, 2.0)
        radii = np.arange(0.0, 200e-6 + 1e-12, 5e-6)
        tt, rr = np.meshgrid(times, radii, indexing="ij")
        for v, h00 in RUNS:  # placeholders so the experiment loads
            write_profiles_csv(folder / f"v{int(v)}.csv", tt.ravel(), rr.ravel(),
                               h00 * 1e-9 + rr.ravel() ** 2 / 0.035)
        layer_exp = fitting.load_experiment(write_experiment(folder, True))
        grid = grid_for(layer_exp, n=GRID_N)
        for run in layer_exp.runs:
            s = sampling_for(run, 1.0)
            sol = ej.simulate(scene_for(layer_exp, run, TRUE_E), s.times, grid,
                              ej.SolverOptions(rtol=1e-9, atol=1e-9))
            assert sol.finished, sol.message
            h = np.asarray(gap_at_points(sol, 0.0175, s.time_index, s.r_m))
            h = h + 1e-9 * rng.standard_normal(h.size)
            write_profiles_csv(folder / f"{run.name}.csv", s.times[s.time_index], s.r_m, h,
                               overwrite=True)
        settings = fitting.FitSettings(grid_n=GRID_N, model="elastic")
        out = {}
        for label, thickness in (("half-space", False), ("layer", True)):
            exp = fitting.load_experiment(write_experiment(folder, thickness))
            res = fitting.fit(exp, settings, progress=lambda s: print("  " + s, file=sys.stderr))
            out[label] = dict(E_Pa=res.young_modulus_Pa, E_Pa_stderr=res.young_modulus_stderr_Pa,
                              E_bias_percent=100 * (res.young_modulus_Pa / TRUE_E - 1),
                              noise_nm=res.noise_nm, chi2_per_dof=res.chi2_per_dof,
                              converged=res.converged, wall_time_s=res.wall_time_s)
            print(f"{label:10s}: E = {res.young_modulus_Pa:.5g} +- {res.young_modulus_stderr_Pa:.2g} Pa "
                  f"({out[label]['E_bias_percent']:+.2f} %), residual rms {res.noise_nm:.3g} nm "
                  f"(true noise 1 nm), {res.wall_time_s:.0f} s", flush=True)
    out.update(date=datetime.date.today().isoformat(), truth_E_Pa=TRUE_E,
               thickness_um=THICKNESS_UM, grid_n=GRID_N)
    path = Path(__file__).parent / "results" / "layer_fit_bias.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
