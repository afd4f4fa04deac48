"""Make the fit tests' data: independent of the fit's discretisation (no inverse crime).

    python tests/data/make_fit_data.py [CASE ...]   # writes tests/data/fit/<case>/

Each case is solved on a grid of 501 nodes (over 4x the fit's default) to
r_max = 20 sqrt(2 R h00) (the fit uses 10, or 4x its core), at rtol = atol = 1e-9, and
sampled at the listed points; the CSVs hold the noise-free gaps to 1e-6 nm, and the tests
add their own seeded noise. Sampling is irregular where the case says so. The truth of each
case is in its ``truth.json``. Takes a few minutes on 2 cores.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent / "fit"
GRID_NS, R_MAX, RTOL = (501, 1001), 40.0, 1e-9

PAPER = {"viscosity": 0.2, "radius": 0.0175, "stiffness": 165.3, "poisson": 0.5}
# Another apparatus: a smaller sphere, a stiffer spring, a more viscous oil.
OTHER = {"viscosity": 1.0, "radius": 0.005, "stiffness": 1000.0, "poisson": 0.5}


def _regular(t_end, dt, r_end_um, dr_um):
    return np.arange(0.0, t_end + 1e-9, dt), np.arange(0.0, r_end_um + 1e-9, dr_um)


CASES = {
    # (a) Kelvin-Voigt, three runs, paper-like (the last stops after 8.3 um of travel).
    "paper_kv": dict(apparatus=PAPER, E=1.08e6, eta_s=1.5e5, runs=[
        dict(V=69.0, h00=2600.0, stop=None, t_end=60.0, sampling=("regular", 4.0, 200.0, 10.0)),
        dict(V=137.0, h00=2500.0, stop=None, t_end=60.0, sampling=("regular", 4.0, 200.0, 10.0)),
        dict(V=355.0, h00=2550.0, stop=23.3803, t_end=40.0, sampling=("regular", 4.0, 200.0, 10.0)),
    ]),
    # (b) tau = 1 ms, far below the 1.5-3 s between frames; motor stops; irregular times
    # and radii; another apparatus.
    "fast_kv_other_apparatus": dict(apparatus=OTHER, E=5e5, eta_s=5e2, runs=[
        dict(V=200.0, h00=2500.0, stop=10.0, t_end=25.0, sampling=("irregular", 2.2, 120.0, 6.0, 11)),
        dict(V=500.0, h00=2500.0, stop=4.0, t_end=15.0, sampling=("irregular", 1.6, 120.0, 6.0, 12)),
    ]),
    # (c) a stiff, purely elastic film (tens of MPa).
    "stiff_elastic": dict(apparatus=PAPER, E=3e7, eta_s=0.0, runs=[
        dict(V=137.0, h00=2500.0, stop=None, t_end=60.0, sampling=("regular", 3.0, 200.0, 8.0)),
    ]),
    # (d) a soft film with negligible viscosity.
    "soft_elastic": dict(apparatus=PAPER, E=1e6, eta_s=0.0, runs=[
        dict(V=200.0, h00=2400.0, stop=None, t_end=50.0, sampling=("regular", 2.5, 200.0, 8.0)),
    ]),
}


def _points(sampling):
    kind = sampling[0]
    if kind == "regular":
        _, dt, r_end, dr = sampling
        return dt, r_end, dr, None
    _, dt, r_end, dr, seed = sampling
    return dt, r_end, dr, seed


def _times_and_radii(run):
    dt, r_end, dr, seed = _points(run["sampling"])
    if seed is None:
        times = np.arange(0.0, run["t_end"] + 1e-9, dt)
        return times, [np.arange(0.0, r_end + 1e-9, dr)] * times.size
    rng = np.random.default_rng(seed)
    # Frames at irregular intervals of 0.5..1.5 dt; radii jittered by +-40 % of dr.
    steps = dt * rng.uniform(0.5, 1.5, size=int(2 * run["t_end"] / dt) + 2)
    times = np.concatenate([[0.0], np.cumsum(steps)])
    times = np.round(times[times <= run["t_end"]], 4)
    base = np.arange(0.0, r_end + 1e-9, dr)
    radii = []
    for _ in times:
        r = base + dr * rng.uniform(-0.4, 0.4, size=base.size)
        r[0] = abs(r[0])
        radii.append(np.round(np.sort(r), 4))
    return times, radii


def _solver():
    """ehdjax in float64 on one thread: (ehdjax, jax.numpy, gap_at_points)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import ehdjax as ej
    from ehdjax._physics.sampling import gap_at_points

    return ej, jnp, gap_at_points


def _film_and_head(ej, name: str, case: dict):
    """The case's film, the experiment file's head (apparatus tables) and its truth."""
    app = case["apparatus"]
    elastic = ej.HalfSpace(case["E"], app["poisson"])
    solid = ej.KelvinVoigt(elastic, case["eta_s"]) if case["eta_s"] > 0 else elastic
    toml = [f"# Made by tests/data/make_fit_data.py (case {name}); truth in truth.json.",
            "[fluid]", f"viscosity_Pa_s = {app['viscosity']}", "[sphere]",
            f"radius_m = {app['radius']}", "[spring]",
            f"stiffness_N_per_m = {app['stiffness']}", "[film]",
            f"poisson_ratio = {app['poisson']}", ""]
    return solid, toml, {"E_Pa": case["E"], "eta_s_Pa_s": case["eta_s"], "h00_nm": {}}


def write_case(folder: Path, name: str, case: dict) -> None:
    """Solve one case at converged resolution and write its experiment, CSVs and truth."""
    ej, jnp, gap_at_points = _solver()
    folder.mkdir(parents=True, exist_ok=True)
    app = case["apparatus"]
    solid, toml, truth = _film_and_head(ej, name, case)
    for k, run in enumerate(case["runs"]):
        times, radii = _times_and_radii(run)
        length = np.sqrt(2 * app["radius"] * run["h00"] * 1e-9)
        r_end = max(float(np.max(r)) for r in radii) * 1e-6
        ti = np.concatenate([np.full(r.size, i) for i, r in enumerate(radii)])
        rr = np.concatenate(radii) * 1e-6
        scene = ej.Scene(ej.Fluid(app["viscosity"]), ej.Sphere(app["radius"]),
                         ej.Drive(app["stiffness"], run["V"] * 1e-9, run["h00"] * 1e-9,
                                  run["stop"]), solid)
        gaps = []
        for n in GRID_NS:
            grid = ej.make_grid(n=n, r_max=R_MAX, r_core=max(1.5, 1.2 * r_end / length))
            sol = ej.simulate(scene, times, grid, ej.SolverOptions(rtol=RTOL, atol=RTOL))
            assert sol.finished, sol.message
            gaps.append(np.asarray(gap_at_points(sol, app["radius"], jnp.asarray(ti),
                                                 jnp.asarray(rr))))
        h = gaps[1] + (gaps[1] - gaps[0]) / 3.0
        run_name = f"run{k}"
        with open(folder / f"{run_name}.csv", "w") as fh:
            fh.write("t_s,r_um,h_nm\n")
            for t, r, hh in zip(times[ti], rr * 1e6, h * 1e9):
                fh.write(f"{t:.6g},{r:.6g},{hh:.6f}\n")
        toml += ["[[run]]", f"velocity_nm_per_s = {run['V']}", f'profiles = "{run_name}.csv"']
        if run["stop"] is not None:
            toml.append(f"motor_stop_s = {run['stop']}")
        toml.append("")
        truth["h00_nm"][run_name] = run["h00"]
        print(f"{name}/{run_name}: {h.size} points, {int(sol.num_steps)} steps, final "
              f"central gap {float(sol.h[-1, 0]) * 1e9:.1f} nm; the extrapolation moved the "
              f"gaps by up to {np.max(np.abs(gaps[1] - gaps[0])) / 3 * 1e9:.4f} nm", flush=True)
    (folder / "experiment.toml").write_text("\n".join(toml))
    (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")


# Force curves. A colloidal probe on an AFM cantilever (10 um sphere, 0.5 N/m lever, an
# oil of 0.1 Pa s, a 200 kPa Kelvin-Voigt film with tau = 2 ms), approach-hold-retract
# programs sampled at 2 kHz (the second run's times jittered); and an SFA run of the
# soft elastic film whose force is recorded beside its profiles.
AFM = {"viscosity": 0.1, "radius": 10e-6, "stiffness": 0.5, "poisson": 0.5}
FORCE_CASES = {
    "afm_force_kv": dict(apparatus=AFM, E=2e5, eta_s=400.0, runs=[
        dict(h00=2000.0, schedule=[[0.09, 20000.0], [0.02, 0.0], [0.05, -20000.0]],
             rate_hz=2000.0, jitter=None, profiles=None),
        dict(h00=2200.0, schedule=[[0.30, 6500.0], [0.05, 0.0], [0.10, -6500.0]],
             rate_hz=1000.0, jitter=7, profiles=None),
    ]),
    # An approach into contact: a 2 MPa elastic film, fitted until the model's gap reaches
    # 20 nm (at t = 0.158 s); from 0.22 s the force is not the model's but a contact that
    # loads at twice the lever's rate k V, which the cut must leave out.
    "gap_cut_force": dict(apparatus=AFM, E=2e6, eta_s=0.0, until_gap_nm=20.0, runs=[
        dict(h00=1500.0, schedule=[[0.25, 10000.0]], rate_hz=2000.0, jitter=3,
             profiles=None, contact=(0.22, 2.0)),
    ]),
    "soft_elastic_force": dict(apparatus=PAPER, E=1e6, eta_s=0.0, runs=[
        dict(h00=2400.0, schedule=[[50.0, 200.0]], rate_hz=10.0, jitter=None,
             profiles=("regular", 2.5, 200.0, 8.0)),
    ]),
}


def write_force_case(folder: Path, name: str, case: dict) -> None:
    """Like ``write_case``, for runs on a schedule with a force curve (and profiles)."""
    ej, jnp, gap_at_points = _solver()
    folder.mkdir(parents=True, exist_ok=True)
    app = case["apparatus"]
    solid, toml, truth = _film_and_head(ej, name, case)
    for k, run in enumerate(case["runs"]):
        total = sum(d for d, _ in run["schedule"])
        f_times = np.arange(1.0 / run["rate_hz"], total + 1e-12, 1.0 / run["rate_hz"])
        if run["jitter"] is not None:  # irregular sampling: +-30 % of the period
            rng = np.random.default_rng(run["jitter"])
            f_times = f_times + rng.uniform(-0.3, 0.3, f_times.size) / run["rate_hz"]
            f_times = np.round(f_times[(f_times > 0) & (f_times <= total)], 7)
        p_times, radii = (np.zeros(0), [])
        if run["profiles"] is not None:
            p_times, radii = _times_and_radii(dict(t_end=total, sampling=run["profiles"]))
        times = np.unique(np.concatenate([f_times, p_times]))
        length = np.sqrt(2 * app["radius"] * run["h00"] * 1e-9)
        travel = np.max(np.cumsum([d * v for d, v in run["schedule"]])) * 1e-9
        rim = np.sqrt(app["radius"] * travel / 2.0)
        r_end = max([float(np.max(r)) for r in radii] + [0.0]) * 1e-6
        sched = ej.Schedule.of([[d, v * 1e-9] for d, v in run["schedule"]])
        scene = ej.Scene(ej.Fluid(app["viscosity"]), ej.Sphere(app["radius"]),
                         ej.Drive(app["stiffness"], initial_gap=run["h00"] * 1e-9,
                                  schedule=sched), solid)
        f_idx = np.searchsorted(times, f_times)
        if radii:
            ti = np.concatenate([np.full(r.size, np.searchsorted(times, t))
                                 for t, r in zip(p_times, radii)])
            rr = np.concatenate(radii) * 1e-6
        forces, gaps, least = [], [], []
        for n in GRID_NS:
            grid = ej.make_grid(n=n, r_max=R_MAX,
                                r_core=max(1.5, 1.2 * r_end / length, 1.2 * rim / length))
            sol = ej.simulate(scene, times, grid, ej.SolverOptions(rtol=RTOL, atol=RTOL))
            assert sol.finished, sol.message
            forces.append(np.asarray(sol.force)[f_idx])
            least.append(np.min(np.asarray(sol.h), axis=1)[f_idx])
            if radii:
                gaps.append(np.asarray(gap_at_points(sol, app["radius"], jnp.asarray(ti),
                                                     jnp.asarray(rr))))
        force = forces[1] + (forces[1] - forces[0]) / 3.0
        run_name = f"run{k}"
        if "until_gap_nm" in case:  # the last force sample above that model gap
            gap = least[1] + (least[1] - least[0]) / 3.0
            below = np.flatnonzero(gap <= case["until_gap_nm"] * 1e-9)
            truth.setdefault("last_sample_above_gap_s", {})[run_name] = float(
                f_times[below[0] - 1])
        if run.get("contact") is not None:  # not the model's force from t_c on
            t_c, factor = run["contact"]
            v = run["schedule"][0][1] * 1e-9
            after = f_times >= t_c
            f_c = np.interp(t_c, f_times, force)
            force = np.where(after, f_c + factor * app["stiffness"] * v * (f_times - t_c),
                             force)
        with open(folder / f"{run_name}.force.csv", "w") as fh:
            fh.write("t_s,F_N\n")
            for t, f in zip(f_times, force):
                fh.write(f"{t:.9g},{f:.9e}\n")
        toml += ["[[run]]", "schedule = [" + ", ".join(
            f"[{d!r}, {v!r}]" for d, v in run["schedule"]) + "]",
                 f'force = "{run_name}.force.csv"']
        if "until_gap_nm" in case:
            toml.append(f"fit_until_gap_nm = {case['until_gap_nm']}")
        if radii:
            h = gaps[1] + (gaps[1] - gaps[0]) / 3.0
            with open(folder / f"{run_name}.csv", "w") as fh:
                fh.write("t_s,r_um,h_nm\n")
                for t, r, hh in zip(times[ti], rr * 1e6, h * 1e9):
                    fh.write(f"{t:.6g},{r:.6g},{hh:.6f}\n")
            toml.append(f'profiles = "{run_name}.csv"')
        toml.append("")
        truth["h00_nm"][run_name] = run["h00"]
        print(f"{name}/{run_name}: {force.size} forces, peak {np.max(force):.4g} N, "
              f"min {np.min(force):.4g} N, {int(sol.num_steps)} steps, least central gap "
              f"{float(np.nanmin(sol.h[:, 0])) * 1e9:.1f} nm, peak strain "
              f"{float(ej.peak_strain(sol)):.3g}; the extrapolation moved the force by up to "
              f"{np.max(np.abs(forces[1] - forces[0])) / 3:.3g} N", flush=True)
    (folder / "experiment.toml").write_text("\n".join(toml))
    (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")


# A dynamic SFA's G*(f, D): a 3 mm sphere in a 0.05 Pa s liquid oscillated at 10, 40 and
# 160 Hz over a 2 MPa Kelvin-Voigt film (tau = 1 ms), 96 gaps from 0.3 to 30 um per
# frequency (crossover D_c ~ 7 um at 40 Hz). Solved on response grids of 801 and 1601
# nodes (the fit's is 401) and extrapolated (second order).
RESPONSE_CASE = dict(apparatus={"viscosity": 0.05, "radius": 3e-3, "stiffness": 100.0,
                                "poisson": 0.5}, E=2e6, eta_s=2000.0,
                     frequencies=(10.0, 40.0, 160.0), gaps_nm=(300.0, 30000.0), n_gaps=96)


def write_response_case(folder: Path, name: str, case: dict) -> None:
    """G*(f, D) at converged resolution, noise-free, as a ``response`` run."""
    ej, _, _ = _solver()
    from ehdjax._numerics.response import default_response_grid

    folder.mkdir(parents=True, exist_ok=True)
    app = case["apparatus"]
    solid, toml, truth = _film_and_head(ej, name, case)
    scene = ej.Scene(ej.Fluid(app["viscosity"]), ej.Sphere(app["radius"]),
                     ej.Drive(app["stiffness"], 1e-9, 1e-6), solid)
    gaps = np.geomspace(*case["gaps_nm"], case["n_gaps"]) * 1e-9
    g = [np.asarray(ej.response(scene, case["frequencies"], gaps,
                                default_response_grid(n)).G) for n in (801, 1601)]
    best = g[1] + (g[1] - g[0]) / 3.0
    with open(folder / "g.csv", "w") as fh:
        fh.write("f_Hz,D_nm,G_real_N_per_m,G_imag_N_per_m\n")
        for i, f in enumerate(case["frequencies"]):
            for d, z in zip(gaps, best[i]):
                fh.write(f"{f:g},{d * 1e9:.9g},{z.real:.9e},{z.imag:.9e}\n")
    toml += ["[[run]]", 'response = "g.csv"', ""]
    (folder / "experiment.toml").write_text("\n".join(toml))
    (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    print(f"{name}: {best.size} points, |G*| {np.min(np.abs(best)):.3g}..{np.max(np.abs(best)):.3g} "
          f"N/m; the extrapolation moved G* by up to "
          f"{np.max(np.abs(g[1] - g[0]) / np.abs(g[1])) / 3:.2e} of |G*|", flush=True)


def main() -> None:
    import sys

    only = set(sys.argv[1:])
    for name, case in CASES.items():
        if not only or name in only:
            write_case(HERE / name, name, case)
    for name, case in FORCE_CASES.items():
        if not only or name in only:
            write_force_case(HERE / name, name, case)
    if not only or "response_kv" in only:
        write_response_case(HERE / "response_kv", "response_kv", RESPONSE_CASE)


if __name__ == "__main__":
    main()
