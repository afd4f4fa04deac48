"""Finite-thickness film (bonded layer) against the half-space, for both films of the paper.

Thin film (Table S1: T = 10.9 um, R = 1.10 cm, E = 1 MPa, nu = 0.5, eta = 0.2 Pa s,
k = 165.3 N/m, V = 164 nm/s, h00 = 2.5 um, motor stop after 8.3 um of travel, 0-80 s):
central gap h(0, t) of the bonded layer, of the paper's 84 MPa half-space stand-in, of a
1 MPa half-space (what the film would do if it were thick) and of rigid surfaces
(Reynolds).

Thick film (T = 330 um, R = 1.75 cm, E = 1.08 MPa, V = 137 nm/s, 0-60 s): how much the
half-space assumption moves h(0, t) and the force, elastic and Kelvin-Voigt
(eta_s = 1.5e5 Pa s).

Also: the layer's central deflection under the rigid Reynolds pressure, relative to the
half-space's, against T / sqrt(2 R h) (the rule for when a half-space is good enough),
and a grid check (N = 241 against a finer grid) of the layer runs.

Writes ``thin_film.png``, ``thick_film_layer.png`` and ``layer_numbers.json`` to
``--out`` (default docs/figures) and prints a summary. Usage:
``python benchmarks/thin_film.py [--out docs/figures] [--quick]`` (minutes on CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import _common  # noqa: E402  (beside this script)

_common.prepare()  # before JAX starts: threads, float64, Agg, this checkout first

import jax  # noqa: E402, F401
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ehdjax  # noqa: E402
from ehdjax._physics import observables as ob  # noqa: E402
from ehdjax._physics.grid import layer_grid  # noqa: E402
from ehdjax._physics.layer import BondedLayer, layer_correction_matrix  # noqa: E402

ETA = 0.2
STIFFNESS = 165.3
H00 = 2.5e-6
NU = 0.5
TRAVEL = 8.3e-6

THIN = dict(radius=0.0110, thickness=10.9e-6, young=1.0e6, stand_in=84e6, velocity=164e-9,
            t_end=80.0)
THICK = dict(radius=0.0175, thickness=330e-6, young=1.08e6, velocity=137e-9, t_end=60.0,
             eta_s=1.5e5)


def length_scale(radius):
    return np.sqrt(2 * radius * H00)


def scene(radius, velocity, solid, motor_stop=None):
    return ehdjax.Scene(ehdjax.Fluid(ETA), ehdjax.Sphere(radius),
                        ehdjax.Drive(STIFFNESS, velocity, H00, motor_stop), solid)


def run(label, sc, ts, grid):
    t0 = time.perf_counter()
    sol = ehdjax.simulate(sc, ts, grid)
    jax.block_until_ready(sol.h)
    print(f"  {label:34s} {time.perf_counter() - t0:6.1f} s  {int(sol.num_steps):5d} steps  "
          f"{sol.message}", flush=True)
    return sol


def at(sol, t):
    """h(0, t) in nm at save time t."""
    i = int(np.argmin(np.abs(np.asarray(sol.ts) - t)))
    return float(np.asarray(sol.h)[i, 0] * 1e9)


def thin_film(dt, fine_n):
    p = THIN
    length = length_scale(p["radius"])
    t_over_l = p["thickness"] / length
    grid = layer_grid(241, t_over_l)
    stop = TRAVEL / p["velocity"]
    ts = np.arange(0.0, p["t_end"] + 0.5 * dt, dt)
    print(f"thin film: T/L = {t_over_l:.4f} (L = {length * 1e6:.1f} um), grid N = {grid.n}, "
          f"core spacing {grid.r_core / grid.n_core:.4f} L, motor stop {stop:.2f} s")
    sols = {
        "layer": run("bonded layer 1 MPa, T = 10.9 um",
                     scene(p["radius"], p["velocity"], BondedLayer(p["young"], NU, p["thickness"]),
                           stop), ts, grid),
        "half_space_84MPa": run("half-space 84 MPa (paper stand-in)",
                                scene(p["radius"], p["velocity"],
                                      ehdjax.HalfSpace(p["stand_in"], NU), stop), ts, grid),
        "half_space_1MPa": run("half-space 1 MPa",
                               scene(p["radius"], p["velocity"], ehdjax.HalfSpace(p["young"], NU),
                                     stop), ts, grid),
        "rigid": run("rigid (Reynolds)", scene(p["radius"], p["velocity"], ehdjax.Rigid(), stop),
                     ts, grid),
    }
    fine = None
    if fine_n:
        fgrid = layer_grid(fine_n, t_over_l)
        fine = run(f"bonded layer, N = {fgrid.n}",
                   scene(p["radius"], p["velocity"],
                         BondedLayer(p["young"], NU, p["thickness"]), stop), ts, fgrid)
    return sols, fine, grid, stop


def thick_film(dt, fine_n):
    p = THICK
    length = length_scale(p["radius"])
    t_over_l = p["thickness"] / length
    grid = layer_grid(241, t_over_l)
    ts = np.arange(0.0, p["t_end"] + 0.5 * dt, dt)
    print(f"thick film: T/L = {t_over_l:.3f} (L = {length * 1e6:.1f} um), grid N = {grid.n}")
    layer = BondedLayer(p["young"], NU, p["thickness"])
    hs = ehdjax.HalfSpace(p["young"], NU)
    sols = {
        "layer": run("bonded layer, T = 330 um", scene(p["radius"], p["velocity"], layer), ts,
                     grid),
        "half_space": run("half-space 1.08 MPa", scene(p["radius"], p["velocity"], hs), ts, grid),
        "layer_kv": run("Kelvin-Voigt layer",
                        scene(p["radius"], p["velocity"], ehdjax.KelvinVoigt(layer, p["eta_s"])),
                        ts, grid),
        "half_space_kv": run("Kelvin-Voigt half-space",
                             scene(p["radius"], p["velocity"], ehdjax.KelvinVoigt(hs, p["eta_s"])),
                             ts, grid),
        "rigid": run("rigid (Reynolds)", scene(p["radius"], p["velocity"], ehdjax.Rigid()), ts,
                     grid),
    }
    fine = None
    if fine_n:
        fgrid = layer_grid(fine_n, t_over_l)
        fine = run(f"bonded layer, N = {fgrid.n}", scene(p["radius"], p["velocity"], layer), ts,
                   fgrid)
    return sols, fine, grid


def deflection_ratio_curve(nu=NU):
    """w_layer(0) / w_half-space(0) under the Reynolds pressure 1/(1 + r^2)^2.

    Lengths in a = sqrt(2 R x0): T/a is the only parameter (the matched far field carries
    the r^-4 tail). Large T: 1 - ratio -> (2 |G0| / pi) a / T, G0 = Int (C - 1) dx.
    """
    grid = ehdjax.make_grid(n=241)
    m = ehdjax.influence_matrix(grid)
    p = 1.0 / (1.0 + grid.r**2) ** 2
    w_hs = float(m[0] @ p)
    out = []
    for t in (0.05, 0.1, 0.2, 0.5, 1, 2, 3, 5, 10, 20, 50, 100):
        dm = np.asarray(layer_correction_matrix(grid, t, nu, rows=(0,)))[0]
        out.append({"T_over_a": t, "ratio": float((m[0] + dm) @ p / w_hs)})
    return out


def stats_pair(a, b, ts):
    """max |h_a(0) - h_b(0)| (nm) and where; force difference (relative) at the end."""
    ha, hb = np.asarray(a.h)[:, 0], np.asarray(b.h)[:, 0]
    ok = np.asarray(a.valid) & np.asarray(b.valid)
    d = np.where(ok, ha - hb, 0.0)
    i = int(np.argmax(np.abs(d)))
    fa, fb = np.asarray(a.force), np.asarray(b.force)
    rel = np.where(ok & (np.abs(fb) > 0), fa / np.where(fb == 0, 1, fb) - 1, 0.0)
    j = int(np.argmax(np.abs(rel)))
    last = int(np.nonzero(ok)[0][-1])
    return {
        "max_abs_dh0_nm": float(abs(d[i]) * 1e9), "at_s": float(ts[i]),
        "dh0_end_nm": float(d[last] * 1e9),
        "force_rel_diff_end": float(rel[last]),
        "force_rel_diff_max": float(rel[j]), "force_rel_diff_max_at_s": float(ts[j]),
    }


def plot_thin(sols, stop, path):
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"layer": ("k", "-", "bonded layer (E = 1 MPa, T = 10.9 um)"),
              "half_space_84MPa": ("tab:red", "-", "half-space, E = 84 MPa (paper's stand-in)"),
              "half_space_1MPa": ("tab:blue", "-", "half-space, E = 1 MPa"),
              "rigid": ("k", "--", "rigid (Reynolds)")}
    for key, (colour, ls, label) in styles.items():
        s = sols[key]
        ax.plot(np.asarray(s.ts), np.asarray(s.h)[:, 0] * 1e9, color=colour, ls=ls,
                label=label)
    ax.axvline(stop, color="0.7", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("central gap h(0, t) (nm)")
    ax.set_yscale("log")
    ax.set_title("thin film: R = 1.10 cm, V = 164 nm/s (motor stops at the grey line)")
    ax.legend(fontsize=8)
    ts = np.asarray(sols["layer"].ts)
    h_layer = np.asarray(sols["layer"].h)[:, 0]
    for key, colour in (("rigid", "k"), ("half_space_84MPa", "tab:red")):
        ax2.plot(ts, (np.asarray(sols[key].h)[:, 0] - h_layer) * 1e9, color=colour,
                 ls="--" if key == "rigid" else "-", label=f"{key} - layer")
    ax2.axhline(0, color="0.7", lw=0.8)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("h(0, t) difference (nm)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_thick(sols, path):
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax, ax2, ax3 = axes
    specs = (("half_space", "tab:blue", "-", "half-space (elastic)"),
             ("layer", "k", "-", "bonded layer T = 330 um (elastic)"),
             ("half_space_kv", "tab:blue", ":", "half-space, Kelvin-Voigt"),
             ("layer_kv", "k", ":", "layer, Kelvin-Voigt"),
             ("rigid", "0.5", "--", "rigid (Reynolds)"))
    for key, colour, ls, label in specs:
        s = sols[key]
        ax.plot(np.asarray(s.ts), np.asarray(s.h)[:, 0] * 1e9, color=colour, ls=ls, label=label)
        ax2.plot(np.asarray(s.ts), np.asarray(s.force) * 1e3, color=colour, ls=ls, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("h(0, t) (nm)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title("thick film: R = 1.75 cm, E = 1.08 MPa, V = 137 nm/s")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("force (mN)")
    ts = np.asarray(sols["layer"].ts)
    for key, ref, ls in (("layer", "half_space", "-"), ("layer_kv", "half_space_kv", ":")):
        ax3.plot(ts, (np.asarray(sols[key].h)[:, 0] - np.asarray(sols[ref].h)[:, 0]) * 1e9,
                 color="k", ls=ls, label=f"h(0): {key} - {ref} (nm)")
    ax3b = ax3.twinx()
    f_l, f_h = np.asarray(sols["layer"].force), np.asarray(sols["half_space"].force)
    rel = np.where(f_h > 0, f_l / np.where(f_h > 0, f_h, 1) - 1, np.nan) * 100
    ax3b.plot(ts, rel, color="tab:red", label="force: layer / half-space - 1 (%)")
    ax3.set_xlabel("t (s)")
    ax3.set_ylabel("central-gap difference (nm)")
    ax3b.set_ylabel("force difference (%)", color="tab:red")
    ax3.legend(fontsize=8, loc="lower left")
    ax3b.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join("docs", "figures"))
    ap.add_argument("--dt", type=float, default=0.5, help="save interval (s)")
    ap.add_argument("--quick", action="store_true", help="skip the finer-grid checks")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    fine_n = 0 if args.quick else 401
    t_start = time.perf_counter()

    thin, thin_fine, thin_grid, stop = thin_film(args.dt, fine_n)
    thick, thick_fine, thick_grid = thick_film(args.dt, fine_n)
    curve = deflection_ratio_curve()

    ts_thin = np.asarray(thin["layer"].ts)
    ts_thick = np.asarray(thick["layer"].ts)
    probe_thin = (5, 10, 20, 30, 40, 50, 60, 70, 80)
    probe_thick = (5, 10, 20, 30, 40, 50, 60)
    numbers = {
        "machine": {"processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "jax": jax.__version__,
                    "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
        "thin_film": {
            "params": {**THIN, "nu": NU, "eta": ETA, "k": STIFFNESS, "h00": H00,
                       "motor_stop_s": stop,
                       "T_over_L": THIN["thickness"] / length_scale(THIN["radius"]),
                       "grid": {"n": thin_grid.n, "r_max": thin_grid.r_max,
                                "core_spacing_over_L": thin_grid.r_core / thin_grid.n_core}},
            "h0_nm": {k: {str(t): at(s, t) for t in probe_thin} for k, s in thin.items()},
            "status": {k: s.message for k, s in thin.items()},
            "layer_vs_rigid": stats_pair(thin["rigid"], thin["layer"], ts_thin),
            "stand_in_84MPa_vs_layer": stats_pair(thin["half_space_84MPa"], thin["layer"],
                                                  ts_thin),
            "half_space_1MPa_vs_layer": stats_pair(thin["half_space_1MPa"], thin["layer"],
                                                   ts_thin),
            "dimple_time_s": {k: ob.dimple_time(s) for k, s in thin.items() if k != "rigid"},
            "max_central_deflection_nm": {
                k: float(np.nanmax(np.asarray(s.w)[:, 0]) * 1e9) for k, s in thin.items()},
        },
        "thick_film": {
            "params": {**THICK, "nu": NU, "eta": ETA, "k": STIFFNESS, "h00": H00,
                       "T_over_L": THICK["thickness"] / length_scale(THICK["radius"]),
                       "grid": {"n": thick_grid.n, "r_max": thick_grid.r_max}},
            "h0_nm": {k: {str(t): at(s, t) for t in probe_thick} for k, s in thick.items()},
            "status": {k: s.message for k, s in thick.items()},
            "layer_vs_half_space_elastic": stats_pair(thick["layer"], thick["half_space"],
                                                      ts_thick),
            "layer_vs_half_space_kelvin_voigt": stats_pair(thick["layer_kv"],
                                                           thick["half_space_kv"], ts_thick),
            "dimple_time_s": {k: ob.dimple_time(s) for k, s in thick.items() if k != "rigid"},
            "force_mN_end": {k: float(np.asarray(s.force)[-1] * 1e3) for k, s in thick.items()},
            "central_deflection_nm_end": {k: float(np.asarray(s.w)[-1, 0] * 1e9)
                                          for k, s in thick.items()},
        },
        "deflection_ratio_reynolds_pressure_nu_0.5": curve,
    }
    if thin_fine is not None:
        d = np.abs(np.asarray(thin_fine.h)[:, 0] - np.asarray(thin["layer"].h)[:, 0])
        numbers["thin_film"]["grid_check"] = {"fine_n": int(len(thin_fine.r)),
                                              "max_abs_dh0_nm": float(np.nanmax(d) * 1e9)}
        d = np.abs(np.asarray(thick_fine.h)[:, 0] - np.asarray(thick["layer"].h)[:, 0])
        numbers["thick_film"]["grid_check"] = {"fine_n": int(len(thick_fine.r)),
                                               "max_abs_dh0_nm": float(np.nanmax(d) * 1e9)}
    numbers["wall_time_s"] = time.perf_counter() - t_start

    plot_thin(thin, stop, os.path.join(args.out, "thin_film.png"))
    plot_thick(thick, os.path.join(args.out, "thick_film_layer.png"))
    with open(os.path.join(args.out, "layer_numbers.json"), "w") as f:
        json.dump(numbers, f, indent=1)

    th, tk = numbers["thin_film"], numbers["thick_film"]
    print("\nsummary")
    print(f"  thin film h(0) at 20/50/80 s (nm): " + "; ".join(
        f"{k} {v['20']:.1f}/{v['50']:.1f}/{v['80']:.1f}" for k, v in th["h0_nm"].items()))
    print(f"  thin: rigid - layer max |dh0| = {th['layer_vs_rigid']['max_abs_dh0_nm']:.2f} nm; "
          f"84 MPa - layer max |dh0| = {th['stand_in_84MPa_vs_layer']['max_abs_dh0_nm']:.2f} nm")
    e, kv = tk["layer_vs_half_space_elastic"], tk["layer_vs_half_space_kelvin_voigt"]
    print(f"  thick: layer - half-space: max |dh0| = {e['max_abs_dh0_nm']:.2f} nm at "
          f"{e['at_s']:.1f} s, dh0(60 s) = {e['dh0_end_nm']:.2f} nm, force "
          f"{100 * e['force_rel_diff_end']:+.1f} % at 60 s (max {100 * e['force_rel_diff_max']:+.1f} %)")
    print(f"  thick (Kelvin-Voigt): max |dh0| = {kv['max_abs_dh0_nm']:.2f} nm, dh0(60 s) = "
          f"{kv['dh0_end_nm']:.2f} nm, force {100 * kv['force_rel_diff_end']:+.1f} % at 60 s")
    print("  deflection ratio under Reynolds pressure: " + ", ".join(
        f"T/a={c['T_over_a']:g}: {c['ratio']:.3f}" for c in curve))
    if "grid_check" in th:
        print(f"  grid check: thin {th['grid_check']}, thick {tk['grid_check']}")
    print(f"  wall time {numbers['wall_time_s']:.0f} s; wrote {args.out}/thin_film.png, "
          f"thick_film_layer.png, layer_numbers.json")


if __name__ == "__main__":
    main()
