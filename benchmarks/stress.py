"""Stress matrix: the forward solver on extreme scenes around the paper's thick film.

    python benchmarks/stress.py [--grid-n 121]      # writes benchmarks/STRESS.md

One parameter pushed at a time (and a few corners). For every case: status, steps,
steady-state wall time, the discrete fluid-volume balance along the run (relative
mismatch between the volume change inside r_max and the time integral of the boundary
flux, trapezoid on the saves), the peak strain p/E, and where a limit exists the error
against it (rigid Reynolds for stiff films, the elastic film for tiny eta_s/E).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._config

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import ehdjax as ej  # noqa: E402
from ehdjax import _lubrication as lub  # noqa: E402
from ehdjax._integrate import build_dynamics  # noqa: E402

E0, NU0, V0, H0, K0 = 1.08e6, 0.5, 137e-9, 2.5e-6, 165.3


def scene(E=E0, nu=NU0, V=V0, h00=H0, k=K0, tau=None, stop=None, rigid=False, T=None):
    if rigid:
        solid = ej.Rigid()
    else:
        solid = ej.HalfSpace(E, nu) if T is None else ej.BondedLayer(E, nu, T)
        if tau is not None:
            solid = ej.KelvinVoigt(solid, tau * E)
    return ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175), ej.Drive(k, V, h00, stop), solid)


def cases():
    """(name, scene, t_end_s, limit) with limit = (label, scene) or None."""
    out = []
    travel = 8e-6  # the paper's maximum motor travel
    for E in (1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9):
        lim = ("rigid Reynolds", scene(rigid=True)) if E >= 1e8 else None
        out.append((f"E = {E:.0e} Pa", scene(E=E), 60.0, lim))
    for nu in (0.0, 0.25):
        out.append((f"nu = {nu}", scene(nu=nu), 60.0, None))
    for V in (1e-9, 1e-8, 1e-6, 1e-5):
        out.append((f"V = {V * 1e9:.0f} nm/s", scene(V=V, stop=travel / V), 1.5 * travel / V, None))
    # Quasi-static: at 1 nm/s a film with tau = 1 s relaxes a thousand times faster than
    # the gap changes, so it must follow the elastic film.
    out.append(("V = 1 nm/s, eta_s/E = 1 s", scene(V=1e-9, tau=1.0, stop=travel / 1e-9),
                1.5 * travel / 1e-9, ("elastic film (quasi-static)", scene(V=1e-9, stop=travel / 1e-9))))
    for h00 in (50e-9, 1e-6, 20e-6):
        out.append((f"h00 = {h00 * 1e9:.0f} nm", scene(h00=h00, stop=max(travel, 2 * h00) / V0),
                    1.2 * max(travel, 2 * h00) / V0, None))
    for k in (1.0, 1e6):
        out.append((f"k = {k:.0e} N/m", scene(k=k), 60.0, None))
    for tau in (1e-6, 1e-2, 1.0, 100.0):
        lim = ("elastic film", scene()) if tau <= 1e-2 else None
        out.append((f"eta_s/E = {tau:g} s", scene(tau=tau), 60.0, lim))
    for T in (1e-6, 10.9e-6, 330e-6, 10e-3):
        lim = ("half-space", scene()) if T >= 10e-3 else None
        out.append((f"bonded layer T = {T * 1e6:g} um", scene(T=T), 60.0, lim))
    out.append(("motor stop at 8 um, relax to 1000 s", scene(stop=travel / V0), 1000.0, None))
    out.append(("KV, motor stop, relax to 1000 s", scene(tau=1.0, stop=travel / V0), 1000.0, None))
    out.append(("rigid, to contact", scene(rigid=True), 60.0, None))
    out.append(("stiff film 1 GPa, to contact", scene(E=1e9), 60.0, None))
    out.append(("corner: soft, fast, small gap", scene(E=1e4, V=1e-5, h00=100e-9, stop=0.8),
                1.0, None))
    out.append(("corner: stiff, slow, soft spring", scene(E=1e9, V=1e-8, k=1.0, stop=800.0),
                1000.0, None))
    return out


def volume_mismatch(sc, sol, grid):
    """Relative mismatch of the discrete volume balance along the saved run."""
    if isinstance(sc.solid, ej.Rigid):
        return float("nan")
    _, scales = build_dynamics(sc, grid)
    valid = np.asarray(sol.valid)
    h = np.asarray(sol.h)[valid] / float(scales.gap)
    p = np.asarray(sol.p)[valid] / float(scales.pressure)
    t = np.asarray(sol.ts)[valid] / float(scales.time)
    m = grid.n_free
    vol = h[:, :m] @ grid.cell_area[:m]
    flux = np.array([float(lub.boundary_flux(grid, jnp.asarray(a), jnp.asarray(b)))
                     for a, b in zip(h, p)])
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (flux[1:] + flux[:-1]) * np.diff(t))])
    change = vol - vol[0]
    return float(np.max(np.abs(change - integral)) / max(np.max(np.abs(change)), 1e-300))


def run_case(name, sc, t_end, limit, grid):
    thickness = getattr(sc.solid, "thickness", None)
    if thickness is not None:  # the spacing must resolve the layer
        grid = ej.layer_grid(grid.n, float(thickness) / np.sqrt(2 * 0.0175 * float(sc.drive.initial_gap)))
    # Saves dense near the start (the start-up transient) and uniform after.
    ts = np.unique(np.concatenate([np.geomspace(1e-6 * t_end, 0.05 * t_end, 60),
                                   np.linspace(0.0, t_end, 241)]))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = ej.simulate(sc, ts, grid)
        sol.h.block_until_ready()
        start = time.perf_counter()
        sol = ej.simulate(sc, ts, grid)
        sol.h.block_until_ready()
        wall = time.perf_counter() - start
    h = np.asarray(sol.h)
    valid = np.asarray(sol.valid)
    nan_in_valid = bool(np.any(~np.isfinite(h[valid])))
    row = dict(case=name, status=sol.message, steps=int(sol.num_steps),
               rejected=int(sol.num_rejected), wall_s=wall, nan_in_valid=nan_in_valid,
               h_min_nm=float(np.nanmin(h[valid])) * 1e9,
               volume=volume_mismatch(sc, sol, grid),
               warnings="; ".join(sorted({str(w.message).split(":")[0] for w in caught})))
    if not isinstance(sc.solid, ej.Rigid):
        E = float(sc.solid.young_modulus)
        row["strain"] = float(np.nanmax(np.asarray(sol.p)[valid])) / E
    if limit is not None:
        ref = ej.simulate(limit[1], ts, ej.make_grid(n=grid.n) if thickness else grid)
        both = valid & np.asarray(ref.valid)
        row["limit"] = limit[0]
        row["error_nm"] = float(np.max(np.abs(h[both, 0] - np.asarray(ref.h)[both, 0]))) * 1e9
    return row


def write_markdown(rows, path, grid_n, total):
    lines = [
        "# Stress matrix of the forward solver",
        "",
        f"`python benchmarks/stress.py --grid-n {grid_n}` on {datetime.date.today()}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"jax {jax.__version__}, default `SolverOptions()` (Rodas5P, rtol = atol = 1e-6); "
        f"{total:.0f} s in all. Around the paper's thick film (eta 0.2 Pa s, R 1.75 cm, "
        "k 165.3 N/m, E 1.08 MPa, nu 0.5, V 137 nm/s, h00 2.5 um), one parameter at a time.",
        "",
        "Columns: status; steps (rejected); steady-state wall time; smallest gap reached; "
        "volume = relative mismatch of the discrete fluid-volume balance along the run "
        "(trapezoid on the saves, so it also measures the save spacing); strain = peak "
        "p/E (the model assumes small strain, < 0.5 %); error against the limit where one "
        "exists (max over t of |h(0,t) - limit|).",
        "",
        "| case | status | steps (rej.) | wall s | min gap nm | volume | strain | limit: error nm | warnings |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lim = f"{r['limit']}: {r['error_nm']:.3g}" if "limit" in r else ""
        strain = f"{r['strain']:.2g}" if "strain" in r else ""
        vol = "" if np.isnan(r["volume"]) else f"{r['volume']:.1e}"
        lines.append(
            f"| {r['case']} | {r['status']}{' (NaN!)' if r['nan_in_valid'] else ''} | "
            f"{r['steps']} ({r['rejected']}) | {r['wall_s']:.3f} | {r['h_min_nm']:.4g} | "
            f"{vol} | {strain} | {lim} | {r['warnings']} |")
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid-n", type=int, default=121)
    args = ap.parse_args(argv)
    grid = ej.make_grid(n=args.grid_n)
    rows = []
    start = time.perf_counter()
    for name, sc, t_end, limit in cases():
        row = run_case(name, sc, t_end, limit, grid)
        rows.append(row)
        print(f"{name:40s} {row['status'][:60]:60s} steps {row['steps']:5d} "
              f"{row['wall_s']:.3f}s vol {row['volume']:.1e} "
              f"{row.get('error_nm', float('nan')):.3g} nm", flush=True)
    write_markdown(rows, Path(__file__).parent / "STRESS.md", args.grid_n,
                   time.perf_counter() - start)
    return 0


if __name__ == "__main__":
    sys.exit(main())
