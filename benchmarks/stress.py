"""Stress matrix: the forward solver on extreme scenes, SFA scale and AFM scale.

    python benchmarks/stress.py [--grid-n 121]      # writes benchmarks/STRESS.md
    python benchmarks/stress.py --section afm       # only the AFM section (prints it)

Two sections, each one parameter pushed at a time (and a few corners), always with the
default ``SolverOptions()``:

- SFA: around the paper's thick film (R 1.75 cm, k 165 N/m, eta 0.2 Pa s), constant
  approach, on ``make_grid(n=--grid-n)``. For every case: status, steps, steady-state
  wall time, the discrete fluid-volume balance along the run (relative mismatch between
  the volume change inside r_max and the time integral of the boundary flux, trapezoid
  on the saves), the peak strain p/E, and where a limit exists the error against it
  (rigid Reynolds for stiff films, the elastic film for tiny eta_s/E).
- AFM: colloidal-probe scale around R 10 um, k 0.5 N/m, eta 0.1 Pa s, E 200 kPa,
  V 20 um/s, h00 2 um, an approach-hold-retract schedule, saved every 1 ms (the kHz
  sampling of a force curve), on the grid an experiment file would get
  (``ehdjax._experiment.layout.experiment_grid``, 241 nodes). Besides the SFA columns: the peak
  strain ``ej.peak_strain``, the most negative pressure, and the error of h(0, t)
  against a converged reference (the same scene on 4x the nodes at rtol = atol = 1e-9),
  split into its time-stepping part (the same grid at rtol 1e-9) and the rest (grid).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
import types
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._commands.environment

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import ehdjax as ej  # noqa: E402
from ehdjax._physics import lubrication as lub  # noqa: E402
from ehdjax._numerics.integrate import build_dynamics  # noqa: E402
from ehdjax._experiment.layout import experiment_grid  # noqa: E402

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
    flux = np.asarray(jax.vmap(lambda a, b: lub.boundary_flux(grid, a, b))(
        jnp.asarray(h), jnp.asarray(p)))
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


# --------------------------------------------------------------------------- AFM scale

# The base colloidal-probe scene: a 10 um sphere on a 0.5 N/m lever, 0.1 Pa s, a 200 kPa
# film, 20 um/s from h00 = 2 um: approach 1.8 um (0.09 s), hold 0.02 s, retract 1 um.
AFM_R, AFM_K, AFM_ETA, AFM_E, AFM_V, AFM_H00 = 10e-6, 0.5, 0.1, 2e5, 20e-6, 2e-6
# (duration in s at AFM_V, velocity / V): a scene at velocity V keeps the travels and
# scales the durations by AFM_V / V.
AFM_PROGRAM = ((0.09, 1.0), (0.02, 0.0), (0.05, -1.0))
AFM_SAVE_DT = 1e-3  # saves every 1 ms: the kHz sampling of an AFM force curve
AFM_GRID_N = 241  # experiment_grid's default
# The converged reference: 4x the nodes (every cell split in four) and tight tolerances.
REF_REFINE, REF_TOL, REF_MAX_SAVES = 4, 1e-9, 2000
# The volume balance is also taken on this many saves (or the 1 ms ones, when more): at
# 1 ms the trapezoid rule's own error (the save spacing) can exceed the solver's.
DENSE_SAVES = 4001
CAVITATION_PA = -1e5  # gauge pressure below -1 atm: a real liquid cavitates there
ERROR_FLAG = 0.01  # errors past 1 % of the (min) gap are listed as problems


def afm_scene(R=AFM_R, k=AFM_K, eta=AFM_ETA, E=AFM_E, V=AFM_V, h00=AFM_H00,
              program=AFM_PROGRAM):
    schedule = ej.Schedule.of([[d * AFM_V / V, u * V] for d, u in program])
    return ej.Scene(ej.Fluid(eta), ej.Sphere(R),
                    ej.Drive(k, initial_gap=h00, schedule=schedule), ej.HalfSpace(E, 0.5))


def afm_cases():
    """(name, scene): the base, one parameter at a time, then the corners."""
    out = [("base", afm_scene())]
    out += [(f"R = {R * 1e6:g} um", afm_scene(R=R)) for R in (5e-6, 50e-6)]
    out += [(f"k = {k:g} N/m", afm_scene(k=k)) for k in (0.01, 10.0)]
    out += [(f"V = {V * 1e6:g} um/s ({0.16 * AFM_V / V:.3g} s)", afm_scene(V=V))
            for V in (0.1e-6, 100e-6)]
    out += [(f"eta = {eta * 1e3:g} mPa s", afm_scene(eta=eta)) for eta in (1e-3, 1.0)]
    out += [(f"E = {E / 1e3:g} kPa", afm_scene(E=E)) for E in (1e3, 1e7)]
    # A force curve pressed past the initial gap (to a setpoint): travel 2.4 um > h00.
    press = ((0.12, 1.0), (0.02, 0.0), (0.07, -1.0))
    out.append(("press: approach 2.4 um > h00, hold, retract", afm_scene(program=press)))
    out.append(("press: water", afm_scene(eta=1e-3, program=press)))
    out.append(("press: 10 MPa, 10 N/m", afm_scene(E=1e7, k=10.0, program=press)))
    out.append(("corner: water, 1 kPa gel, 0.01 N/m",
                afm_scene(eta=1e-3, E=1e3, k=0.01)))
    out.append(("corner: silicone oil 1 Pa s, 10 MPa, 10 N/m",
                afm_scene(eta=1.0, E=1e7, k=10.0)))
    out.append(("corner: R = 50 um at 100 um/s", afm_scene(R=50e-6, V=100e-6)))
    out.append(("corner: R = 5 um at 0.1 um/s (32 s)", afm_scene(R=5e-6, V=0.1e-6)))
    return out


def afm_grid(sc, n=AFM_GRID_N):
    """The grid an experiment file holding this one run gets: ``experiment_grid`` itself,
    on stand-ins for the experiment and its run (the fields that rule reads)."""
    durations = np.asarray(sc.drive.schedule.durations)
    velocities = np.asarray(sc.drive.schedule.velocities)
    run = types.SimpleNamespace(
        initial_gap_m=float(sc.drive.initial_gap), r_m=np.zeros(0),
        max_approach_m=float(max(0.0, np.max(np.cumsum(durations * velocities)))))
    experiment = types.SimpleNamespace(radius_m=float(sc.sphere.radius), thickness_m=None,
                                       runs=(run,))
    return experiment_grid(experiment, runs=(run,), n=n)


def afm_times(sc):
    t_end = float(sc.drive.schedule.duration)
    return AFM_SAVE_DT * np.arange(int(round(t_end / AFM_SAVE_DT)) + 1)


def reference_grid(grid):
    return ej.make_grid(n=REF_REFINE * (grid.n - 1) + 1, r_max=grid.r_max, r_core=grid.r_core)


REF_OPTIONS = ej.SolverOptions(rtol=REF_TOL, atol=REF_TOL, max_steps=500_000)


def _timed(sc, ts, grid, options=ej.SolverOptions(), repeat=True):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = ej.simulate(sc, ts, grid, options)
        sol.h.block_until_ready()
        start = time.perf_counter()
        if repeat:  # steady state: the second call reuses the compiled program
            sol = ej.simulate(sc, ts, grid, options)
            sol.h.block_until_ready()
        wall = time.perf_counter() - start
    return sol, wall, caught


def run_afm_case(name, sc, reference=True):
    grid = afm_grid(sc)
    ts = afm_times(sc)
    sol, wall, caught = _timed(sc, ts, grid)
    h, p, valid = np.asarray(sol.h), np.asarray(sol.p), np.asarray(sol.valid)
    row = dict(case=name, status=sol.message, steps=int(sol.num_steps),
               rejected=int(sol.num_rejected), wall_s=wall, saves=ts.size,
               nan_in_valid=bool(np.any(~np.isfinite(h[valid]))),
               grid=f"{grid.r_core:g} / {grid.r_max:g}",
               h_min_nm=float(np.nanmin(h[valid])) * 1e9,
               volume=volume_mismatch(sc, sol, grid),
               strain=ej.peak_strain(sol),
               p_min_kpa=float(np.nanmin(p[valid])) / 1e3,
               p_max_kpa=float(np.nanmax(p[valid])) / 1e3,
               warnings="; ".join(sorted({str(w.message).split(":")[0] for w in caught})))
    dense_ts = np.linspace(0.0, ts[-1], max(DENSE_SAVES, ts.size))  # never sparser
    dense, _, _ = _timed(sc, dense_ts, grid, repeat=False)
    row["volume_dense"] = volume_mismatch(sc, dense, grid)
    if reference:
        # The reference saves at up to REF_MAX_SAVES of the same times (the steps do not
        # depend on the saves), so a 32 s run at 1 kHz on 961 nodes stays in memory.
        idx = np.unique(np.append(np.arange(0, ts.size, -(-(ts.size - 1) // REF_MAX_SAVES)),
                                  ts.size - 1))
        ref, ref_wall, _ = _timed(sc, ts[idx], reference_grid(grid), REF_OPTIONS, False)
        tight, _, _ = _timed(sc, ts[idx], grid, REF_OPTIONS, False)
        h0, ref0, tight0 = h[idx, 0], np.asarray(ref.h)[:, 0], np.asarray(tight.h)[:, 0]
        both = valid[idx] & np.asarray(ref.valid) & np.asarray(tight.valid)
        err = np.abs(h0 - ref0)[both]
        worst = int(np.argmax(err))
        row.update(
            ref_status=ref.message, ref_steps=int(ref.num_steps), ref_wall_s=ref_wall,
            ref_h_min_nm=float(np.nanmin(np.asarray(ref.h)[np.asarray(ref.valid)])) * 1e9,
            error_nm=float(err[worst]) * 1e9, error_t_s=float(ts[idx][both][worst]),
            error_time_nm=float(np.max(np.abs(h0 - tight0)[both])) * 1e9,
            error_grid_nm=float(np.max(np.abs(tight0 - ref0)[both])) * 1e9,
            compared=int(np.sum(both)), ref_saves=idx.size)
        row["error_rel"] = row["error_nm"] / row["ref_h_min_nm"]
        # The smallest gap at each save (at the centre or at the dimple's rim) likewise,
        # relative to the reference's at that save.
        gap, ref_gap = np.min(h[idx], axis=1)[both], np.min(np.asarray(ref.h), axis=1)[both]
        worst = int(np.argmax(np.abs(gap - ref_gap) / ref_gap))
        row.update(gap_error_nm=float(abs(gap - ref_gap)[worst]) * 1e9,
                   gap_error_rel=float(abs(gap - ref_gap)[worst] / ref_gap[worst]),
                   gap_error_t_s=float(ts[idx][both][worst]))
    # How many cells resolve the narrowest place: at the save with the smallest gap, the
    # radial extent of h < 2 min h, in core cells (none when the minimum is at r = 0).
    i = int(np.nanargmin(np.where(valid, np.min(np.where(np.isfinite(h), h, np.inf), axis=1),
                                  np.inf)))
    j = int(np.argmin(h[i]))
    r = np.asarray(sol.r)
    row["neck_cells"] = (float(np.ptp(r[h[i] < 2 * h[i, j]]) / (r[1] - r[0])) if j > 0
                         else float("nan"))
    row["neck_t_s"] = float(ts[i])
    # The part of the force from beyond the sphere's equator (r > R, matched far field
    # included), where the paraboloid gap x0 + r^2 / 2R no longer describes a sphere: at
    # the saves carrying at least a tenth of the peak |F|.
    radius, length = float(sc.sphere.radius), float(np.sqrt(2 * float(sc.sphere.radius)
                                                            * float(sc.drive.initial_gap)))
    inner = r < radius
    force = np.asarray(sol.force)
    inside = p[:, inner] @ (grid.force_weights[inner] * length ** 2)
    big = valid & (np.abs(force) >= 0.1 * np.nanmax(np.abs(force[valid])))
    row["outer_force"] = float(np.max(np.abs(1.0 - inside[big] / force[big])))
    row["h00_over_R"] = float(sc.drive.initial_gap) / radius
    return row


def afm_problems(r):
    """What is wrong with a case, in words, from its numbers."""
    out = []
    if r["status"] != "finished":
        out.append("did not finish")
    if r["nan_in_valid"]:
        out.append("NaN in valid saves")
    if r.get("ref_status", "finished") != "finished":
        out.append(f"reference: {r['ref_status']}")
    if r["strain"] > ej.MAX_STRAIN:
        out.append(f"strain {100 * r['strain']:.2g} % > {100 * ej.MAX_STRAIN:g} %")
    if r["p_min_kpa"] * 1e3 < CAVITATION_PA:
        out.append(f"p down to {r['p_min_kpa'] / 1e3:.2g} MPa: below -1 atm, would cavitate")
    if r.get("error_rel", 0.0) > ERROR_FLAG:
        part = "time stepping" if r["error_time_nm"] > r["error_grid_nm"] else "grid"
        out.append(f"h(0) error {100 * r['error_rel']:.2g} % of the min gap ({part})")
    if r.get("gap_error_rel", 0.0) > ERROR_FLAG:
        out.append(f"min gap {100 * r['gap_error_rel']:.2g} % off at "
                   f"t = {r['gap_error_t_s']:.4g} s")
    if r["outer_force"] > 0.1:
        out.append(f"{100 * r['outer_force']:.2g} % of F from r > R (paraboloid past the "
                   "sphere)")
    if r["volume_dense"] > 1e-3:
        out.append(f"volume balance {r['volume_dense']:.1e} on dense saves")
    return "; ".join(out)


def afm_table(rows):
    lines = [
        "| case | status | steps (rej.) | wall s | saves | grid core / r_max | min gap nm "
        "| volume: 1 ms / dense saves | strain | min p kPa "
        "| h(0) error nm (of min gap) | time / grid part nm | min-gap error nm (of it) "
        "| neck cells | F from r > R | problems |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error_nm" in r:
            err = (f"{r['error_nm']:.3g} ({100 * r['error_rel']:.2g} %) at "
                   f"t = {r['error_t_s']:.4g} s")
            parts = f"{r['error_time_nm']:.3g} / {r['error_grid_nm']:.3g}"
            gap = (f"{r['gap_error_nm']:.3g} ({100 * r['gap_error_rel']:.2g} %) at "
                   f"t = {r['gap_error_t_s']:.4g} s")
        else:
            err = parts = gap = ""
        neck = "" if np.isnan(r["neck_cells"]) else f"{r['neck_cells']:.0f}"
        lines.append(
            f"| {r['case']} | {r['status']}{' (NaN!)' if r['nan_in_valid'] else ''} | "
            f"{r['steps']} ({r['rejected']}) | {r['wall_s']:.3f} | {r['saves']} | "
            f"{r['grid']} | {r['h_min_nm']:.4g} | {r['volume']:.1e} / {r['volume_dense']:.1e} | "
            f"{r['strain']:.2g} | "
            f"{r['p_min_kpa']:.3g} | {err} | {parts} | {gap} | {neck} | "
            f"{100 * r['outer_force']:.2g} % | {afm_problems(r)} |")
    return lines


def sfa_lines(rows, grid_n):
    lines = [
        "## SFA scale",
        "",
        f"Around the paper's thick film (eta 0.2 Pa s, R 1.75 cm, k 165.3 N/m, E 1.08 MPa, "
        f"nu 0.5, V 137 nm/s, h00 2.5 um), one parameter at a time, on "
        f"`make_grid(n={grid_n})`.",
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
    return lines


AFM_INTRO = (
    "Colloidal-probe AFM scale, around R 10 um, k 0.5 N/m, eta 0.1 Pa s, E 200 kPa, "
    "nu 0.5, V 20 um/s, h00 2 um, with the schedule approach 0.09 s (1.8 um), hold "
    "0.02 s, retract 0.05 s (1 um); a case at another V keeps the travels (durations "
    "x 20 um/s / V). One parameter at a time over the AFM ranges (R 5-50 um, k "
    "0.01-10 N/m, V 0.1-100 um/s, eta 1 mPa s - 1 Pa s, E 1 kPa - 10 MPa), then corners. "
    "Default `SolverOptions()`, the grid `ehdjax._experiment.layout.experiment_grid` gives the "
    "scene (241 nodes, core and r_max in units of sqrt(2 R h00)), saves every 1 ms.")

AFM_COLUMNS = (
    "Columns as above, plus: saves (1 ms apart); volume balance on those saves and on "
    f"{DENSE_SAVES} saves over the run (or the 1 ms ones where more), i.e. the solver's own "
    "conservation, free of the trapezoid rule's error at 1 ms; peak strain = `ej.peak_strain` (surface "
    "slope, warned past 1 %); min p = most negative (gauge) pressure; h(0) error = max "
    "over the saves of |h(0, t) - reference| against the same scene on 4x the nodes "
    "(same core and r_max, every cell split in four) at rtol = atol = 1e-9 (compared at "
    f"up to {REF_MAX_SAVES + 1} of the saves), in nm, in % of the reference's min gap, "
    "and when; time / grid part = |default - same grid at rtol 1e-9| and |same grid at "
    "rtol 1e-9 - reference|; min-gap error = max over the saves of |min_r h - the "
    "reference's| relative to the reference's at that save, and when; neck cells = at the "
    "save with the smallest gap, how many core cells span the region where h < 2 min h "
    "(empty when the minimum is at the centre); F from r > R = the largest share of the "
    "force (at saves with at least a tenth of the peak |F|) from beyond the sphere's "
    "equator, where the model's paraboloid x0 + r^2 / 2R is no sphere (h00 / R is 0.2 for "
    "R = 10 um, 0.4 for 5 um: the lubrication domain, 10 sqrt(2 R h00), reaches 6-9 R). "
    "problems lists, from the numbers: not "
    "finished, strain past 1 %, pressure below -1 atm (a real liquid cavitates; the model "
    "has no cavitation), an error over 1 %, volume balance (dense) over 1e-3.")


def afm_lines(rows, notes=True):
    lines = ["## AFM scale", "", AFM_INTRO, "", AFM_COLUMNS, ""] + afm_table(rows)
    if notes:
        lines += ["", AFM_NOTES]
    return lines


AFM_NOTES = """### What the AFM section shows

- **Inside the AFM ranges the defaults work.** Every run whose program stops short of
  the film (the base program leaves 0.2 um of motor travel) finishes in 100-384 steps
  (10-23 % rejected; the step limit is 20 000), 0.1-1.1 s, and its h(0) is within
  0.093 nm of the converged reference (0.024 % of its min gap; E = 1 kPa is the worst),
  almost all of it the grid's: the time-stepping part is at most 0.003 nm. The solver
  keeps the fluid volume to 2e-4 or better (dense column). No start-up transient shows:
  the largest errors fall at the end of the approach, the hold or the retract, never
  near t = 0.
- **The 1 ms volume column is the save spacing, not the solver**: the trapezoid rule on
  kHz saves misses 3.5e-3 of the volume change of the base run and 1.8e-2 of the
  V = 100 um/s run (33 saves over 32 ms), against 1.9e-5 and 9.8e-6 on dense saves
  (tests/test_stress.py: 3x less per halving of the spacing, independent of rtol). A
  volume check of a fast AFM run needs saves much denser than 1 kHz.
- **Small strain fails before the solver does**: E = 1 kPa reaches a surface slope of
  8.5 %, eta = 1 Pa s 1.1 %, every pressed run 11-15 %; `simulate` warns. At h00 / R =
  0.2-0.4 the paraboloid is also no sphere over most of the domain (r_max =
  10 sqrt(2 R h00) = 6.3 R for R = 10 um): at some point of the run 28-29 % of the force
  comes from r > R at R = 10 um (67 % on the 1 kPa film, whose deflection spreads the
  pressure), 44 % at R = 5 um, 8 % at R = 50 um. These are the model's limits, shared
  by the reference: no grid or tolerance changes them.
- **Pressing past h00 (a force curve to a setpoint) is where the defaults fail**, and the
  cause is the grid at the dimple's rim, never the time stepping (its part is 1e-4 nm):
  - 10 MPa, 10 N/m: the rim neck narrows to 3 core cells (cells of L / 96 = 66 nm at
    R = 10 um, h00 = 2 um) at t = 0.14 s; the default grid's min gap there is 1.09 nm
    against 1.37 nm converged (20 % low, 0.28 nm from the 1 nm floor), and h(0) is off
    by 0.47 nm at the pull-off (t = 0.164 s). It converges as 1/N^2: 0.093 nm on 481
    nodes. `experiment_grid` sizes the core by the rim's radius sqrt(R travel / 2), not
    by the neck's width, which shrinks with the gap.
  - The 1 nm floor: in water (1 mPa s) the film drains fast enough that the continuum
    gap really falls below 1 nm (the reference stops too, at t = 0.1237 s), so the run
    stops at t = 0.1201 s, 3.6 ms early on the default grid (the rim again: 7 cells
    across the neck, its min gap 20 % low just before the stop), and the hold and the
    whole retract are lost (NaN saves; status 1).
  - Cavitation: the 10 MPa retract pulls the pressure down to -1.07 MPa, ten times below
    -1 atm; a real liquid cavitates near -0.1 MPa, which the model does not have, so its
    retract suction force is unphysical there. Nothing in `simulate` warns of it.
  - 200 kPa (the base film): while pressed the min gap is within 0.8 % (14.36 against
    14.47 nm at t = 0.15 s), but at the pull-off (t = 0.173-0.174 s), when the gap jumps
    from 16 to 97 nm in 4 ms, h(0) and the min gap are off by 0.65 and 0.47 nm (5-7 % of
    the 9.85 nm min gap, 0.7 % of h(0) then); 0.12 nm on 481 nodes."""


def write_markdown(sfa_rows, afm_rows, path, grid_n, total):
    lines = [
        "# Stress matrix of the forward solver",
        "",
        f"`python benchmarks/stress.py --grid-n {grid_n}` on {datetime.date.today()}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"jax {jax.__version__}, default `SolverOptions()` (Rodas5P, rtol = atol = 1e-6); "
        f"{total:.0f} s in all.",
        "",
    ] + sfa_lines(sfa_rows, grid_n) + [""] + afm_lines(afm_rows)
    path.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid-n", type=int, default=121, help="nodes of the SFA section's grid")
    ap.add_argument("--section", choices=("all", "sfa", "afm"), default="all",
                    help="all (default) writes STRESS.md; one section prints its table")
    ap.add_argument("--no-reference", action="store_true",
                    help="AFM: skip the converged references (minutes each)")
    ap.add_argument("--only", default=None, help="AFM: run the cases whose name has this")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    sfa_rows, afm_rows = [], []
    if args.section in ("all", "sfa"):
        grid = ej.make_grid(n=args.grid_n)
        for name, sc, t_end, limit in cases():
            row = run_case(name, sc, t_end, limit, grid)
            sfa_rows.append(row)
            print(f"{name:40s} {row['status'][:60]:60s} steps {row['steps']:5d} "
                  f"{row['wall_s']:.3f}s vol {row['volume']:.1e} "
                  f"{row.get('error_nm', float('nan')):.3g} nm", flush=True)
    if args.section in ("all", "afm"):
        for name, sc in afm_cases():
            if args.only is not None and args.only not in name:
                continue
            row = run_afm_case(name, sc, reference=not args.no_reference)
            afm_rows.append(row)
            print(f"{name:44s} {row['status'][:50]:50s} steps {row['steps']:5d} "
                  f"{row['wall_s']:.3f}s vol {row['volume']:.1e} / {row['volume_dense']:.1e} "
                  f"err {row.get('error_nm', float('nan')):.3g} nm "
                  f"({row.get('error_time_nm', float('nan')):.3g} / "
                  f"{row.get('error_grid_nm', float('nan')):.3g}) "
                  f"[{time.perf_counter() - start:.0f} s]", flush=True)
    total = time.perf_counter() - start
    if args.section == "all" and args.only is None:
        write_markdown(sfa_rows, afm_rows, Path(__file__).parent / "STRESS.md", args.grid_n,
                       total)
    else:
        lines = sfa_lines(sfa_rows, args.grid_n) if sfa_rows else []
        print("\n".join(lines + (afm_lines(afm_rows, notes=False) if afm_rows else [])))
        print(f"{total:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
