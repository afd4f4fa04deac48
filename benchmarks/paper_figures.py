"""Reproduce the figures of Wang, Dhong & Frechette (thick film) with ehdjax.

Runs the paper scene (Table S1: eta = 0.2 Pa s, R = 1.75 cm, k = 165.3 N/m, E = 1.08 MPa,
nu = 0.5, h00 = 2.5 um) at V = 69, 137 and 355 nm/s, each as an elastic half-space, a
Kelvin-Voigt film (eta_s = 1.5e5 Pa s by default, Table S1; the main text says 1.5e6) and
rigid surfaces (Reynolds), on the default grid, with the motor never stopping. Writes

    fig2a_profiles.png     h(r) at t = 3.8 ... 53.8 s, V = 137 nm/s (paper Fig. 2A)
    fig2_central_gap.png   h(0, t) for the three velocities (Fig. 2B, C, E)
    fig3a_rim.png          rim radius against sqrt(R V dt / 2) (Fig. 3A)
    fig4_force.png         force against central gap and against time (Fig. 4 and inset)
    fig_cumforce.png       radial cumulative force beside Hertz at equal load (Fig. 3B)
    paper_numbers.json     dimple times, h_inf, rim-growth slopes and a few more numbers

Usage: ``python benchmarks/paper_figures.py [--out docs/figures]`` (a few minutes on CPU).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import _common  # noqa: E402  (beside this script)

_common.prepare()  # before JAX starts: threads, float64, Agg, this checkout first

import jax  # noqa: E402, F401
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import ehdjax  # noqa: E402
from ehdjax._physics import observables as ob  # noqa: E402
from ehdjax._physics.dynamics import force_weights  # noqa: E402

# Table S1 (thick film).
ETA = 0.2
RADIUS = 0.0175
STIFFNESS = 165.3
YOUNG = 1.08e6
POISSON = 0.5
H00 = 2.5e-6
MOTOR_TRAVEL = 8.3e-6  # maximum motor travel (m): the experiments end there

VELOCITIES = (69e-9, 137e-9, 355e-9)
T_END = {69e-9: 200.0, 137e-9: 120.0, 355e-9: 60.0}  # long enough to reach h_inf
PROFILE_TIMES = (3.8, 8.8, 13.8, 18.8, 23.8, 33.8, 53.8)
ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII")
MARKERS = {69e-9: "s", 137e-9: "o", 355e-9: "^"}
COLOURS = {69e-9: "tab:blue", 137e-9: "tab:green", 355e-9: "tab:purple"}
MODELS = ("elastic", "kelvin_voigt")


def scene(velocity, model, eta_s):
    half_space = ehdjax.HalfSpace(YOUNG, POISSON)
    solid = {
        "elastic": half_space,
        "kelvin_voigt": ehdjax.KelvinVoigt(half_space, eta_s),
        "rigid": ehdjax.Rigid(),
    }[model]
    s = ehdjax.paper_scene(velocity=velocity, solid=solid, initial_gap=H00)
    # Table S1 as this script states it; fail loudly if paper_scene ever drifts.
    assert float(s.fluid.viscosity) == ETA and float(s.sphere.radius) == RADIUS
    assert float(s.drive.stiffness) == STIFFNESS
    return s


def save_times(t_end, dt):
    ts = np.arange(0.0, t_end + 0.5 * dt, dt)
    return np.unique(np.round(np.concatenate([ts, PROFILE_TIMES]), 9))


def run_all(dt, eta_s, eta_s_alt, grid):
    runs = {}
    for v in VELOCITIES:
        ts = save_times(T_END[v], dt)
        runs[v] = {}
        jobs = [(model, model, eta_s) for model in MODELS + ("rigid",)]
        if v == 137e-9 and eta_s_alt:
            jobs.append(("kelvin_voigt_alt", "kelvin_voigt", eta_s_alt))
        for key, model, eta in jobs:
            t0 = time.perf_counter()
            sol = ehdjax.simulate(scene(v, model, eta), ts, grid=grid)
            jax.block_until_ready(sol.h)
            print(f"  V = {v * 1e9:5.0f} nm/s  {key:16s} {time.perf_counter() - t0:6.1f} s  "
                  f"{int(sol.num_steps):5d} steps  {sol.message}", flush=True)
            runs[v][key] = sol
    return runs


def elastic_force_share(sol, grid, velocity):
    """F_E / F for a Kelvin-Voigt run: F_E = a . p_E with w = C p_E (the spring branch)."""
    length = np.sqrt(2 * RADIUS * H00)
    c = 4 * (1 - POISSON**2) / (np.pi * YOUNG) * length * ehdjax.influence_matrix(grid)
    a = force_weights(grid) * length**2
    w = np.asarray(sol.w)
    p_e = np.linalg.solve(c[: grid.n_free], w[:, : grid.n_free].T).T
    force = np.asarray(sol.force)
    share = np.full(force.shape, np.nan)
    share[force > 0] = (p_e @ a)[force > 0] / force[force > 0]
    return share


def share_summary(sol, grid, velocity):
    """Elastic share of the load at 0.5, 1, 2 and 5 s and its minimum over (0, 5] s."""
    share = elastic_force_share(sol, grid, velocity)
    ts = np.asarray(sol.ts)
    first = (ts > 0) & (ts <= 5.0)
    out = {f"at_{t:g}s": float(np.interp(t, ts[1:], share[1:])) for t in (0.5, 1, 2, 5)}
    out["min_over_first_5s_saves"] = float(np.nanmin(share[first]))
    return out


# --------------------------------------------------------------------------- numbers


def numbers(runs, grid, eta_s):
    out = {
        "scene": {"eta_Pa_s": ETA, "R_m": RADIUS, "k_N_per_m": STIFFNESS, "E_Pa": YOUNG,
                  "nu": POISSON, "h00_m": H00, "eta_s_Pa_s": eta_s,
                  "grid_nodes": grid.n, "grid_far_field": grid.far_field,
                  "motor": "never stops", "save_interval_s": None},
        "definitions": {
            "dimple_time_s": "first time d2h/dr2(r=0) < 0 (fit h = c0 + c2 r^2, 4 nodes)",
            "h_inf_m": "central gap at the first time |dh(0)/dt| < 1 % V after start-up",
            "rim_slope": "LSQ slope through 0 of r_b vs sqrt(R V (t - t_d) / 2)",
            "rim_slope_first_20s": "same, t_d < t <= t_d + 20 s",
            "rim_slope_to_travel_limit": "same, t_d < t <= 8.3 um / V (paper's motor range)",
            "rim_exponent": "log-log slope of r_b vs t - t_d, t_d + 1.5 s < t <= t_d + 20 s",
        },
        "velocities": {},
    }
    for v, models in runs.items():
        entry = {}
        t_travel = MOTOR_TRAVEL / v
        for model in MODELS:
            sol = models[model]
            ts = np.asarray(sol.ts)
            t_d = ob.dimple_time(sol)
            inf = ob.long_time(sol, v)
            e = {"status": int(sol.status), "dimple_time_s": t_d,
                 "t_inf_s": None if inf is None else inf[0],
                 "h_inf_m": None if inf is None else inf[1],
                 "h_center_end_m": float(ob.central_gap(sol)[-1]),
                 "h_min_end_m": float(ob.minimum_gap(sol)[-1]),
                 "rim_radius_end_m": float(ob.rim_radius(sol)[-1]),
                 "t_end_s": float(ts[-1])}
            if t_d is not None:
                e["rim_slope"] = ob.rim_growth_slope(sol, RADIUS, v, t_d)
                e["rim_slope_first_20s"] = ob.rim_growth_slope(sol, RADIUS, v, t_d, t_d + 20)
                e["rim_slope_to_travel_limit"] = (
                    ob.rim_growth_slope(sol, RADIUS, v, t_d, t_travel)
                    if t_travel > t_d + 1 else None)
                rb = ob.rim_radius(sol)
                sel = (ts > t_d + 1.5) & (ts <= t_d + 20) & (rb > 0)
                e["rim_exponent"] = (float(np.polyfit(np.log(ts[sel] - t_d), np.log(rb[sel]), 1)[0])
                                     if np.count_nonzero(sel) > 3 else None)
            e["h_center_at_profile_times_m"] = {
                f"{t:g}": float(np.interp(t, ts, ob.central_gap(sol))) for t in PROFILE_TIMES}
            entry[model] = e
        # Elastic share of the load in the Kelvin-Voigt film (paper: p_E/p_tot < 0.7, 5 s).
        entry["kelvin_voigt"]["elastic_force_share"] = share_summary(
            models["kelvin_voigt"], grid, v)
        el_share = elastic_force_share(models["elastic"], grid, v)
        # Self-check of the share computation: exactly 1 for the elastic film.
        entry["elastic"]["elastic_force_share_check"] = float(np.nanmax(np.abs(el_share - 1)))
        if "kelvin_voigt_alt" in models:
            alt = models["kelvin_voigt_alt"]
            ref = models["kelvin_voigt"]
            ts = np.asarray(alt.ts)
            early = ts <= 10.0
            entry["kelvin_voigt_alt"] = {
                "eta_s_Pa_s": float(alt_eta(alt)),
                "status": int(alt.status),
                "dimple_time_s": ob.dimple_time(alt),
                "h_inf_m": ob.long_time_gap(alt, v),
                "elastic_force_share": share_summary(alt, grid, v),
                "max_abs_h0_difference_to_kv_first_10s_m": float(np.max(np.abs(
                    ob.central_gap(alt)[early] - ob.central_gap(ref)[early]))),
                "max_abs_h0_difference_to_kv_m": float(np.nanmax(np.abs(
                    ob.central_gap(alt) - ob.central_gap(ref)))),
            }
        # Force against Reynolds.
        rig = models["rigid"]
        gap_r, f_r = ob.force_vs_gap(rig)
        entry["rigid"] = {"status": int(rig.status), "t_final_s": float(rig.t_final)}
        gap, f = ob.force_vs_gap(models["kelvin_voigt"])
        ratios = {}
        for h in (1500e-9, 1000e-9, 500e-9, 300e-9, 200e-9):
            if gap.min() < h < gap.max():
                k = int(np.argmax(gap < h))
                f_ehd = np.interp(h, [gap[k], gap[k - 1]], [f[k], f[k - 1]])
                ratios[f"{h * 1e9:.0f}nm"] = float(f_ehd / np.interp(h, gap_r[::-1], f_r[::-1]))
        entry["kv_over_reynolds_at_equal_gap"] = ratios
        n = gap_r.size
        tr = np.asarray(rig.ts)[:n]
        entry["kv_over_reynolds_at_equal_time"] = {
            f"{t:g}s": float(np.interp(t, tr[1:], f[1:n] / f_r[1:])) for t in (5, 15, 25, 35)
            if t < tr[-1]}
        out["velocities"][f"{v * 1e9:.0f}nm/s"] = entry
    return out


_ALT_ETA = {}


def alt_eta(sol):
    return _ALT_ETA["value"]


# --------------------------------------------------------------------------- figures


def save_figure(fig, path, *grid_axes, rect=None):
    """Light grid lines on ``grid_axes``, a tight layout (within ``rect``, figure
    fractions; None: the whole figure), written to ``path`` at 130 dpi and closed."""
    for a in grid_axes:
        a.grid(alpha=0.3)
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def fig2a_profiles(runs, path):
    v = 137e-9
    models = runs[v]
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(12, 5.2), gridspec_kw={"width_ratios": [3, 2]})
    for sol_key, colour, lw, label in (("kelvin_voigt", "k", 1.8, "Kelvin-Voigt"),
                                       ("elastic", "tab:red", 1.0, "elastic")):
        sol = models[sol_key]
        ts = np.asarray(sol.ts)
        r = np.asarray(sol.r)
        keep = r <= 205e-6
        rr = np.concatenate([-r[keep][::-1], r[keep][1:]]) * 1e6
        for n, t in enumerate(PROFILE_TIMES):
            i = int(np.argmin(np.abs(ts - t)))
            h = np.asarray(sol.h[i])[keep]
            hh = np.concatenate([h[::-1], h[1:]]) * 1e9
            for a in (ax, zoom):
                a.plot(rr, hh, color=colour, lw=lw, label=label if n == 0 else None,
                       ls="-" if sol_key == "kelvin_voigt" else (0, (4, 3)), zorder=3)
            if sol_key == "kelvin_voigt":
                x0 = float(sol.x0[i])
                sphere = (x0 + (rr * 1e-6) ** 2 / (2 * RADIUS)) * 1e9
                ax.plot(rr, sphere, color="0.5", ls="--", lw=0.9,
                        label="undeformed sphere" if n == 0 else None)
                ax.text(203, hh[-1], ROMAN[n], va="center", ha="left", fontsize=9)
                if t >= 18.8:
                    zoom.text(0, hh[hh.size // 2] + 12, ROMAN[n], va="bottom", ha="center",
                              fontsize=9)
    ax.set_xlim(-200, 225)
    ax.set_ylim(0, 4000)
    ax.set_xlabel("r (µm)")
    ax.set_ylabel("h (nm)")
    ax.set_title("(a) V = 137 nm/s, t = 3.8 (I) ... 53.8 s (VII)")
    ax.legend(loc="upper center", fontsize=9)
    zoom.set_xlim(-200, 200)
    zoom.set_ylim(100, 1000)
    zoom.set_xlabel("r (µm)")
    zoom.set_ylabel("h (nm)")
    zoom.set_title("(b) zoom on the centre (IV-VII)")
    save_figure(fig, path, ax, zoom)


def fig2_central_gap(runs, num, path):
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    for ax, v in zip(axes, VELOCITIES):
        models = runs[v]
        entry = num["velocities"][f"{v * 1e9:.0f}nm/s"]
        rig = models["rigid"]
        ax.plot(np.asarray(rig.ts), ob.central_gap(rig) * 1e9, "k--", lw=1.2,
                label="Reynolds (rigid)")
        for key, colour, label in (("elastic", "tab:red", "elastic"),
                                   ("kelvin_voigt", "k", "Kelvin-Voigt")):
            sol = models[key]
            ts = np.asarray(sol.ts)
            hc = ob.central_gap(sol) * 1e9
            ax.plot(ts, hc, color=colour, lw=1.6 if key == "kelvin_voigt" else 1.2,
                    label=label)
            t_d = entry[key]["dimple_time_s"]
            if t_d is not None:
                h_d = np.interp(t_d, ts, hc)
                ax.annotate("", xy=(t_d, h_d), xytext=(t_d, h_d + 500),
                            arrowprops=dict(arrowstyle="->", color=colour, lw=1.3))
            if entry[key]["h_inf_m"] is not None:
                t_i, h_i = entry[key]["t_inf_s"], entry[key]["h_inf_m"] * 1e9
                ax.plot([t_i], [h_i], marker="D", color=colour, ms=5)
                if key == "kelvin_voigt":
                    ax.axhline(h_i, color="0.4", ls=":", lw=1)
                    ax.text(ts[-1], h_i + 40, f"$h_\\infty$ = {h_i:.0f} nm", ha="right",
                            va="bottom", fontsize=9)
        if "kelvin_voigt_alt" in models:
            alt = models["kelvin_voigt_alt"]
            ax.plot(np.asarray(alt.ts), ob.central_gap(alt) * 1e9, color="tab:orange",
                    lw=1.0, ls=(0, (5, 2)),
                    label=f"Kelvin-Voigt, $\\eta_s$ = {alt_eta(alt):.1e} Pa s")
            ax.legend(fontsize=8, loc="center right")
        t_travel = MOTOR_TRAVEL / v
        if t_travel < ts[-1]:
            ax.axvline(t_travel, color="0.6", ls="-.", lw=0.9)
            ax.text(t_travel, 2450, " 8.3 µm travel", fontsize=8, color="0.4", va="top")
        kv = entry["kelvin_voigt"]
        ax.set_title(f"V = {v * 1e9:.0f} nm/s: $t_d$ = {kv['dimple_time_s']:.1f} s (KV), "
                     f"{entry['elastic']['dimple_time_s']:.1f} s (el.)", fontsize=10)
        ax.set_xlim(0, ts[-1])
        ax.set_ylim(0, 2600)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("central gap h(0, t) (nm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="center right")
    fig.text(0.5, 0.005, "arrows: dimple time ($d^2h/dr^2 < 0$ at r = 0);  diamonds: "
             "first time $|dh(0)/dt|$ < 1 % V ($h_\\infty$);  dash-dot: 8.3 µm motor travel "
             "(the experiments end there; here the motor never stops)", ha="center",
             fontsize=9)
    save_figure(fig, path, rect=(0, 0.03, 1, 1))


def fig3a_rim(runs, num, path):
    fig, ax = plt.subplots(figsize=(6.4, 5.4))
    top = 0.0
    for v in VELOCITIES:
        entry = num["velocities"][f"{v * 1e9:.0f}nm/s"]
        for key, fill in (("elastic", "full"), ("kelvin_voigt", "none")):
            sol = runs[v][key]
            t_d = entry[key]["dimple_time_s"]
            if t_d is None:
                continue
            ts = np.asarray(sol.ts)
            rb = ob.rim_radius(sol)
            sel = (ts > t_d) & (rb > 0)
            x = ob.rim_growth_prediction(ts[sel], t_d, RADIUS, v) * 1e6
            step = max(1, int(np.count_nonzero(sel) / 40))
            slope = entry[key]["rim_slope"]
            ax.plot(x[::step], rb[sel][::step] * 1e6, ls="", marker=MARKERS[v], ms=5,
                    color=COLOURS[v], fillstyle=fill,
                    label=f"{v * 1e9:.0f} nm/s, {'elastic' if key == 'elastic' else 'KV'}"
                          f" (slope {slope:.2f})")
            top = max(top, x.max())
            t_travel = MOTOR_TRAVEL / v
            if key == "elastic" and t_travel > t_d:
                ax.axvline(float(ob.rim_growth_prediction(t_travel, t_d, RADIUS, v)) * 1e6,
                           color=COLOURS[v], ls="--", lw=0.9)
    xs = np.array([0, top])
    ax.plot(xs, xs, "k-", lw=1.2, label=r"$r_b = \sqrt{R V \Delta t / 2}$ (slope 1)")
    ax.set_xlim(0, top * 1.02)
    ax.set_ylim(0, top * 1.02)
    ax.set_xlabel(r"$\sqrt{R V (t - t_d) / 2}$ (µm)")
    ax.set_ylabel(r"rim radius $r_b$ (µm)")
    ax.set_title("Barrier-rim growth after dimple formation\n"
                 "(dashed: 8.3 µm motor travel, where the experiments stop)", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    save_figure(fig, path, ax)


def fig4_force(runs, path):
    fig, (ax, axt) = plt.subplots(1, 2, figsize=(12, 5))
    fmax = 0.0
    for v in VELOCITIES:
        c = COLOURS[v]
        kv = runs[v]["kelvin_voigt"]
        el = runs[v]["elastic"]
        rig = runs[v]["rigid"]
        for sol, ls, lw, tag in ((kv, "-", 1.8, "EHD (KV)"), (el, ":", 1.4, "EHD (elastic)"),
                                 (rig, "--", 1.2, "Reynolds")):
            gap, f = ob.force_vs_gap(sol)
            ax.plot(gap * 1e9, f * 1e3, color=c, ls=ls, lw=lw,
                    label=f"{v * 1e9:.0f} nm/s {tag}")
            ts = np.asarray(sol.ts)[np.asarray(sol.valid)]
            axt.plot(ts, f * 1e3, color=c, ls=ls, lw=lw)
        fmax = max(fmax, float(np.nanmax(np.asarray(kv.force))))
    ax.set_xlim(0, 2500)
    ax.set_yscale("log")
    ax.set_ylim(1e-2, fmax * 1e3 * 1.5)
    ax.set_xlabel("central gap h(0, t) (nm)")
    ax.set_ylabel("force F (mN)")
    ax.set_title("(a) force against central gap")
    ax.legend(fontsize=7, ncol=3, loc="upper right")
    axt.set_ylim(0, 1.0)
    axt.set_xlim(0, 80)
    axt.set_xlabel("t (s)")
    axt.set_ylabel("force F (mN)")
    axt.set_title("(b) force against time (Reynolds ends at the 1 nm floor)")
    save_figure(fig, path, ax, axt)


def fig_cumforce(runs, path):
    v = 137e-9
    sol = runs[v]["elastic"]
    ts = np.asarray(sol.ts)
    r = np.asarray(sol.r)
    fig, ax = plt.subplots(figsize=(7, 5))
    cmap = plt.get_cmap("viridis")
    chosen = (1, 3, 5, 6)  # II, IV, VI, VII
    for k, n in enumerate(chosen):
        t = PROFILE_TIMES[n]
        i = int(np.argmin(np.abs(ts - t)))
        colour = cmap(k / (len(chosen) - 1) * 0.9)
        force = float(sol.force[i])
        cum = ob.cumulative_force(sol, i)
        ax.plot(r * 1e6, cum * 100, ls="--", color=colour, lw=1.6,
                label=f"{ROMAN[n]}: t = {t} s, F = {force * 1e3:.2f} mN, EHD")
        r_fine = np.linspace(0.0, 500e-6, 2001)
        ax.plot(r_fine * 1e6,
                ob.hertz_cumulative_force(r_fine, force, RADIUS, YOUNG, POISSON) * 100,
                ls="-", color=colour, lw=1.2, label=f"{ROMAN[n]}: Hertz, same load")
    ax.set_xlim(0, 500)
    ax.set_ylim(0, 102)
    ax.set_xlabel("r (µm)")
    ax.set_ylabel("cumulative force F(<r)/F (%)")
    ax.set_title("Radial cumulative force, V = 137 nm/s (elastic)")
    secax = ax.secondary_xaxis("top", functions=(lambda x: x * 1e-6 / RADIUS * 1e3,
                                                  lambda y: y * 1e-3 * RADIUS * 1e6))
    secax.set_xlabel(r"r/R ($10^{-3}$)")
    ax.legend(fontsize=8, loc="lower right")
    save_figure(fig, path, ax)


# --------------------------------------------------------------------------- main


def summary(num):
    lines = []
    for key, entry in num["velocities"].items():
        for model in MODELS:
            e = entry[model]
            td = "none" if e["dimple_time_s"] is None else f"{e['dimple_time_s']:.1f} s"
            hi = ("not reached" if e["h_inf_m"] is None
                  else f"{e['h_inf_m'] * 1e9:.1f} nm at {e['t_inf_s']:.1f} s")
            sl = e.get("rim_slope")
            s20 = e.get("rim_slope_first_20s")
            lines.append(f"V = {key:9s} {model:13s} t_d = {td:8s} h_inf = {hi:22s} "
                         f"rim slope = {sl:.2f} (first 20 s: {s20:.2f})" if sl is not None
                         else f"V = {key:9s} {model:13s} t_d = {td:8s} h_inf = {hi}")
        kv_share = entry["kelvin_voigt"]["elastic_force_share"]
        if "kelvin_voigt_alt" in entry:
            alt = entry["kelvin_voigt_alt"]
            lines.append(f"    KV eta_s = {alt['eta_s_Pa_s']:.2e}: t_d = {alt['dimple_time_s']:.1f} s,"
                         f" elastic share at 1 s {alt['elastic_force_share']['at_1s']:.3f}, "
                         f"5 s {alt['elastic_force_share']['at_5s']:.3f}; max |dh(0)| to "
                         f"eta_s = {num['scene']['eta_s_Pa_s']:.2e}: "
                         f"{alt['max_abs_h0_difference_to_kv_m'] * 1e9:.1f} nm")
        lines.append(f"    KV elastic share of the load at 1 s {kv_share['at_1s']:.3f}, "
                     f"5 s {kv_share['at_5s']:.3f}; "
                     f"KV/Reynolds at equal gap {entry['kv_over_reynolds_at_equal_gap']}; "
                     f"at equal time {entry['kv_over_reynolds_at_equal_time']}")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/figures", help="output folder")
    parser.add_argument("--dt", type=float, default=0.25, help="save interval (s)")
    parser.add_argument("--eta-s", type=float, default=1.5e5,
                        help="Kelvin-Voigt solid viscosity (Pa s); Table S1: 1.5e5")
    parser.add_argument("--eta-s-alt", type=float, default=1.5e6,
                        help="second Kelvin-Voigt viscosity at 137 nm/s (Pa s; main text: "
                             "1.5e6; 0 to skip)")
    parser.add_argument("--n", type=int, default=None, help="grid nodes (default grid)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    grid = ehdjax.default_grid() if args.n is None else ehdjax.make_grid(n=args.n)
    print(f"grid: {grid.n} nodes, r_max = {grid.r_max} sqrt(2 R h00), {grid.far_field}")
    t0 = time.perf_counter()
    _ALT_ETA["value"] = args.eta_s_alt
    runs = run_all(args.dt, args.eta_s, args.eta_s_alt, grid)
    num = numbers(runs, grid, args.eta_s)
    num["scene"]["save_interval_s"] = args.dt
    with open(os.path.join(args.out, "paper_numbers.json"), "w") as fh:
        json.dump(num, fh, indent=2)
    fig2a_profiles(runs, os.path.join(args.out, "fig2a_profiles.png"))
    fig2_central_gap(runs, num, os.path.join(args.out, "fig2_central_gap.png"))
    fig3a_rim(runs, num, os.path.join(args.out, "fig3a_rim.png"))
    fig4_force(runs, os.path.join(args.out, "fig4_force.png"))
    fig_cumforce(runs, os.path.join(args.out, "fig_cumforce.png"))
    print(summary(num))
    print(f"wrote {args.out}/ in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
