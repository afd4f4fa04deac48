"""Regenerate the bundled synthetic experiment (``python -m fitting.example.regenerate``).

Truth (documented in README.md beside this file): the paper's thick-film scene, a
Kelvin-Voigt half-space with E = 1.08 MPa, nu = 0.5, eta_s = 1.5e5 Pa s; eta = 0.2 Pa s,
R = 1.75 cm, k = 165.3 N/m; three runs at 69, 137 and 355 nm/s (the last stops after
8.3 um of motor travel); Gaussian noise of 1 nm (seed 2026) on every gap. Made with the
forward solver at converged resolution, independent of the fit's discretisation: 501 and
1001 nodes to r_max = 40 sqrt(2 R h00), rtol = atol = 1e-9, the gaps extrapolated from the
two (second order), so fitting it is no inverse crime.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

TRUTH = {"E_Pa": 1.08e6, "eta_s_Pa_s": 1.5e5, "nu": 0.5}
RUNS = [  # velocity nm/s, h00 nm, duration s, motor stop s
    (69.0, 2600.0, 60.0, None),
    (137.0, 2500.0, 60.0, None),
    (355.0, 2550.0, 40.0, 8.3e3 / 355.0),
]
NOISE_NM = 1.0
TIME_STEP_S = 2.0
R_STEP_UM = 5.0
R_MAX_UM = 200.0


def main(folder: Path = Path(__file__).parent) -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._commands.environment
    import jax

    jax.config.update("jax_enable_x64", True)
    import ehdjax as ej
    from ehdjax.internal import gap_at_points

    rng = np.random.default_rng(2026)
    solid = ej.KelvinVoigt(ej.HalfSpace(TRUTH["E_Pa"], TRUTH["nu"]), TRUTH["eta_s_Pa_s"])
    toml = ["# Synthetic experiment made by regenerate.py (truth in README.md).",
            "[fluid]", "viscosity_Pa_s = 0.2", "", "[sphere]", "radius_m = 0.0175", "",
            "[spring]", "stiffness_N_per_m = 165.3", "", "[film]", "poisson_ratio = 0.5", ""]
    for v, h00, duration, stop in RUNS:
        times = np.arange(0.0, duration + 1e-9, TIME_STEP_S)
        radii = np.arange(0.0, R_MAX_UM + 1e-9, R_STEP_UM) * 1e-6
        scene = ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175),
                         ej.Drive(165.3, v * 1e-9, h00 * 1e-9, stop), solid)
        core = max(1.5, 1.2 * R_MAX_UM * 1e-6 / np.sqrt(2 * 0.0175 * h00 * 1e-9))
        tt, rr = np.meshgrid(np.arange(times.size), radii, indexing="ij")
        gaps = []
        for n in (501, 1001):
            grid = ej.make_grid(n=n, r_max=40.0, r_core=core)
            sol = ej.simulate(scene, times, grid, ej.SolverOptions(rtol=1e-9, atol=1e-9))
            assert sol.finished, sol.message
            gaps.append(np.asarray(gap_at_points(sol, 0.0175, tt.ravel(), rr.ravel())))
        h = gaps[1] + (gaps[1] - gaps[0]) / 3.0
        h_noisy = h * 1e9 + NOISE_NM * rng.standard_normal(h.size)
        name = f"v{int(v)}"
        with open(folder / f"{name}.csv", "w") as fh:
            fh.write("t_s,r_um,h_nm\n")
            for t, r, hh in zip(times[tt.ravel()], rr.ravel() * 1e6, h_noisy):
                fh.write(f"{t:.6g},{r:.6g},{hh:.4f}\n")
        toml += ["[[run]]", f"velocity_nm_per_s = {v}", f'profiles = "{name}.csv"']
        if stop is not None:
            toml.append(f"motor_stop_s = {stop:.6g}")
        toml.append("")
        print(f"{name}: {h.size} points, final central gap {h[tt.ravel() == times.size - 1][0] * 1e9:.1f} nm")
    (folder / "experiment.toml").write_text("\n".join(toml))


if __name__ == "__main__":
    main()
