"""Make instrument-like test data: what an AFM, an SFA camera or a dynamic SFA records,
with the instrument's own artefacts, from a model solved far finer than any fit's.

    python tests/data/make_instrument_data.py [CASE ...]   # writes tests/data/instrument/<case>/

No inverse crime: every time-domain case is solved on grids of 501 and 1001 nodes to
r_max = 40 sqrt(2 R h00) at rtol = atol = 1e-9 and Richardson-extrapolated
(``x1 + (x1 - x0) / 3``); the dynamic response on response grids of 801 and 1601 nodes,
extrapolated the same way (the fits use 81-241 and 401). The files hold NOISE-FREE model
values (the tests add their own seeded noise, at the level each ``truth.json`` recommends)
except the AFM's measured height, whose 0.2 nm sensor noise is the record's own. Each
case's ``truth.json`` holds every true value: the film (E_Pa, eta_s_Pa_s), h00 per run, and
every artefact (baseline, drag, piezo calibration, apex position, distance offset, ...).
Cases (see tests/data/instrument/README.md):

* AFM force curves as afmformats ``.tab`` files: ``afm_trigger``, ``afm_near``,
  ``afm_far``, ``afm_contact``, ``afm_distance_drag``;
* SFA gap profiles in the camera's frame, the apex off the origin: ``line_scan``,
  ``image``, ``line_drift``;
* a dynamic SFA's G*(f, D): ``response_offset``, ``response_repeats``.

Takes about 16 minutes (13 of CPU) on one core.
"""

from __future__ import annotations

import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent / "instrument"
GRID_NS, R_MAX, RTOL = (501, 1001), 40.0, 1e-9  # as tests/data/make_fit_data.py
RESPONSE_NS = (801, 1601)
MAX_STEPS = 100_000

# The SFA of Wang, Dhong & Frechette (as make_fit_data's PAPER).
PAPER = {"viscosity": 0.2, "radius": 0.0175, "stiffness": 165.3, "poisson": 0.5}
# A colloidal probe: a 10 um sphere in a 0.1 Pa s silicone oil; the lever's k per case.
AFM = {"viscosity": 0.1, "radius": 10e-6, "poisson": 0.5}


def _solver():
    """ehdjax in float64 on one thread: (ehdjax, jax.numpy, gap_at_points)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import ehdjax as ej
    from ehdjax._physics.sampling import gap_at_points

    warnings.filterwarnings("ignore", category=ej.ValidityWarning)  # peak strain is printed
    return ej, jnp, gap_at_points


def _richardson(pair):
    """The second-order extrapolation of (coarse, fine) and its change to the fine one."""
    coarse, fine = (np.asarray(x) for x in pair)
    return fine + (fine - coarse) / 3.0, np.abs(fine - coarse) / 3.0


def _solid(ej, E, eta_s, poisson):
    elastic = ej.HalfSpace(E, poisson)
    return ej.KelvinVoigt(elastic, eta_s) if eta_s > 0 else elastic


def _head(name: str, app: dict, stiffness: float) -> list[str]:
    return [f"# Made by tests/data/make_instrument_data.py (case {name}); truth in truth.json.",
            "[fluid]", f"viscosity_Pa_s = {app['viscosity']}", "[sphere]",
            f"radius_m = {app['radius']}", "[spring]", f"stiffness_N_per_m = {stiffness}",
            "[film]", f"poisson_ratio = {app['poisson']}", ""]


def _sizes(folder: Path) -> str:
    return ", ".join(f"{p.name} {p.stat().st_size / 1000:.1f} kB"
                     for p in sorted(folder.iterdir()) if p.is_file())


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n")


# ------------------------------------------------------------------------- AFM curves
#
# The RECORDED force is the probe's (the model's spring force) plus the instrument's
# baseline: an offset b0, a virtual deflection b1 * travel (N per m of actual travel) and a
# viscous drag on the lever b2 * v (v the actual motor velocity: +V approaching, -V
# retracting). The MEASURED height (z sensor) is the actual motion, constant-velocity
# ramps, plus 0.2 nm of seeded sensor noise; the PIEZO height is the nominal (commanded)
# one, which moves NOMINAL = 1.03 times as far. Both heights fall toward the surface.

NOMINAL = 1.03
HEIGHT_NOISE_M = 0.2e-9
FORCE_NOISE_N = 5e-11  # recommended test noise: a lever's thermal noise

AFM_CASES = {
    # Trigger mode on a Kelvin-Voigt film (tau = 2 ms): approach at 15 um/s until the probe
    # force reaches 60 nN, then retract as far.
    "afm_trigger": dict(k=0.5, E=2e5, eta_s=400.0, h00_nm=3000.0, V_um_s=15.0,
                        rate_hz=4000.0, mode="trigger", setpoint_N=6e-8,
                        b0=2.0e-9, b1=4.0e-4, b2=1.0e-4, seed=11,
                        heights_m=(22.8157e-6, 28.7832e-6)),
    # Starting 1 um away with a large drag (about 4.6x the hydrodynamic force at first).
    "afm_near": dict(k=0.5, E=5e5, eta_s=0.0, h00_nm=1000.0, V_um_s=10.0,
                     rate_hz=5000.0, mode="trigger", setpoint_N=2.5e-8,
                     b0=-1.5e-9, b1=3.0e-4, b2=8.0e-4, seed=12,
                     heights_m=(14.2031e-6, 17.6615e-6)),
    # Starting 10 um away: a long flat far field, a softer lever.
    "afm_far": dict(k=0.35, E=2e5, eta_s=0.0, h00_nm=10000.0, V_um_s=20.0,
                    rate_hz=2000.0, mode="trigger", setpoint_N=5e-8,
                    b0=2.5e-9, b1=4.5e-4, b2=3.0e-5, seed=13,
                    heights_m=(31.4402e-6, 36.9018e-6)),
    # Approach only, into hard contact: from the time the model's least gap falls to 20 nm
    # the probe force is a contact loading at twice k V, for 30 ms more.
    "afm_contact": dict(k=0.5, E=2e6, eta_s=0.0, h00_nm=1500.0, V_um_s=10.0,
                        rate_hz=5000.0, mode="contact", contact_gap_nm=20.0,
                        contact_factor=2.0, contact_extra_s=0.03,
                        b0=1.8e-9, b1=4.0e-4, b2=1.5e-4, seed=14,
                        heights_m=(18.0923e-6, 21.5507e-6)),
    # As afm_far, but the drag grows as the lever's body nears the surface:
    # b2(t) = b2_0 (1 + H / (h(t) + H_body)), h the model's least sphere-film gap.
    "afm_distance_drag": dict(k=0.35, E=2e5, eta_s=0.0, h00_nm=9500.0, V_um_s=20.0,
                              rate_hz=2000.0, mode="trigger", setpoint_N=5e-8,
                              b0=2.5e-9, b1=4.5e-4, b2=3.0e-5, seed=15,
                              drag_H_m=20e-6, drag_H_body_m=20e-6,
                              heights_m=(30.9377e-6, 35.2245e-6)),
}


def _afm_scene(ej, case, schedule_m):
    return ej.Scene(ej.Fluid(AFM["viscosity"]), ej.Sphere(AFM["radius"]),
                    ej.Drive(case["k"], initial_gap=case["h00_nm"] * 1e-9,
                             schedule=ej.Schedule.of(schedule_m)),
                    _solid(ej, case["E"], case["eta_s"], AFM["poisson"]))


def _afm_grid(ej, n, case, travel_m):
    length = np.sqrt(2 * AFM["radius"] * case["h00_nm"] * 1e-9)
    rim = np.sqrt(AFM["radius"] * travel_m / 2.0)
    return ej.make_grid(n=n, r_max=R_MAX, r_core=max(1.5, 1.2 * rim / length))


def _afm_solve(ej, case, schedule_m, times, ns, allow_stop=False):
    """Force, least gap, central gap at ``times`` on each grid of ``ns``; last solution."""
    travel = float(np.max(np.cumsum([d * v for d, v in schedule_m])))
    scene = _afm_scene(ej, case, schedule_m)
    out = []
    for n in ns:
        sol = ej.simulate(scene, times, _afm_grid(ej, n, case, travel),
                          ej.SolverOptions(rtol=RTOL, atol=RTOL, max_steps=MAX_STEPS))
        if not allow_stop:
            assert sol.finished, sol.message
        h = np.asarray(sol.h)
        out.append((np.asarray(sol.force), np.min(h, axis=1), h[:, 0]))
    return out, sol


def _tab_text(columns: dict, metadata: dict) -> str:
    """An afmformats .tab file (as ``AFMData.export_data(path, fmt="tab")`` writes it)."""
    try:
        import afmformats
        version = afmformats.__version__
    except ImportError:
        version = "0.18.7"
    lines = [f"# afmformats {version}", "#", "# BEGIN METADATA"]
    lines += ["# " + line for line in json.dumps(metadata, sort_keys=True, indent=2).split("\n")]
    lines += ["# END METADATA", "#", "# " + "\t".join(columns)]
    data = list(columns.values())
    for i in range(data[0].size):
        lines.append("\t".join(f"{int(c[i])}" if c.dtype.kind in "iu" else f"{c[i]:.8g}"
                               for c in data))
    return "\r\n".join(lines) + "\r\n"


def write_afm_case(folder: Path, name: str, case: dict) -> None:
    """Solve one AFM curve at converged resolution; write curve.tab, experiment and truth."""
    ej, _, _ = _solver()
    from ehdjax._experiment.afm import read_afm_curve

    folder.mkdir(parents=True, exist_ok=True)
    V_nm = case["V_um_s"] * 1000.0
    h00, V, dt = case["h00_nm"] * 1e-9, V_nm * 1e-9, 1.0 / case["rate_hz"]
    k = case["k"]
    # 1. Where the approach ends (trigger) or contact begins: a fine-grid approach-only solve.
    # It ends near where the motor has closed h00 plus the lever's deflection at the
    # setpoint (or 10 % more than h00 for contact); run on 20 % longer until it is found.
    trigger = case["mode"] == "trigger"
    t_probe = (h00 + 3 * case["setpoint_N"] / k) / V if trigger else 1.1 * h00 / V
    while True:
        probe_times = np.arange(int(t_probe / dt) + 1) * dt
        (probe,), psol = _afm_solve(ej, case, [[probe_times[-1], V]], probe_times,
                                    GRID_NS[1:], allow_stop=True)
        hit = (np.flatnonzero(probe[0] >= case["setpoint_N"]) if trigger else
               np.flatnonzero(probe[1] <= case["contact_gap_nm"] * 1e-9))
        if hit.size:
            break
        assert psol.finished, f"{name}: the probe solve stopped first: {psol.message}"
        t_probe *= 1.2
    truth_extra = {}
    if trigger:
        i_turn = int(hit[0])
        t_turn = round(i_turn * dt, 12)
        n_ret = i_turn  # retract as far as the approach went
        schedule = [[t_turn, V], [t_turn, -V]]
        n_samples = i_turn + n_ret + 1
        segment = np.where(np.arange(n_samples) <= i_turn, 0, 1).astype(np.int64)
        solve_upto = n_samples
    else:
        i_est = int(hit[0])
        n_samples = int(np.ceil((i_est * dt + case["contact_extra_s"]) / dt)) + 1
        schedule = [[round((n_samples - 1) * dt, 12), V]]
        segment = np.zeros(n_samples, dtype=np.int64)
        solve_upto = i_est + 8  # the model is needed up to contact only
    times = np.arange(n_samples) * dt
    # 2. The model on both grids, extrapolated.
    pairs, sol = _afm_solve(ej, case, schedule, times[:solve_upto], GRID_NS)
    force, moved_f = _richardson([p[0] for p in pairs])
    least, moved_h = _richardson([p[1] for p in pairs])
    central, _ = _richardson([p[2] for p in pairs])
    rel_moved = float(np.max(moved_f) / np.max(np.abs(force)))
    # 3. The actual motion, its velocity, and the probe force as recorded.
    knots_t = np.concatenate([[0.0], np.cumsum([d for d, _ in schedule])])
    knots_d = np.concatenate([[0.0], np.cumsum([d * v for d, v in schedule])])
    travel = np.interp(times, knots_t, knots_d)
    velocity = np.where(segment == 0, V, -V)
    probe_force = np.full(n_samples, np.nan)
    probe_force[:solve_upto] = force
    if case["mode"] == "contact":
        g = case["contact_gap_nm"] * 1e-9
        i_c = int(np.flatnonzero(least <= g)[0])
        lam = (least[i_c - 1] - g) / (least[i_c - 1] - least[i_c])
        t_c = times[i_c - 1] + lam * dt  # the model's least gap reaches 20 nm
        f_c = force[i_c - 1] + lam * (force[i_c] - force[i_c - 1])
        after = times >= t_c
        probe_force = np.where(after, f_c + case["contact_factor"] * k * V * (times - t_c),
                               probe_force)
        truth_extra.update({
            "contact_gap_nm": case["contact_gap_nm"],
            "contact_start_s": float(t_c),
            "contact_force_N": float(f_c),
            "contact_loading_N_per_s": case["contact_factor"] * k * V,
            "contact_note": (f"from contact_start_s the probe force is not the model's but "
                             f"contact_force_N + {case['contact_factor']:g} k V (t - "
                             f"contact_start_s); contact_start_s is when the model's least "
                             f"gap falls to contact_gap_nm"),
            "last_sample_before_contact_s": float(times[i_c - 1]),
            "last_sample_before_contact_index": i_c - 1,
            "last_sample_above_gap_s": {"curve": float(times[i_c - 1])},
            "least_gap_nm_at_last_model_sample": float(least[i_c - 1] * 1e9),
        })
        model_rows = slice(0, i_c)
    else:
        model_rows = slice(0, n_samples)
    assert np.all(np.isfinite(probe_force))
    if "drag_H_m" in case:
        drag = case["b2"] * (1.0 + case["drag_H_m"] / (least + case["drag_H_body_m"]))
        truth_extra.update({
            "drag_H_m": case["drag_H_m"], "drag_H_body_m": case["drag_H_body_m"],
            "drag_model": ("b2(t) = drag_N_s_per_m * (1 + drag_H_m / (h(t) + drag_H_body_m)),"
                           " h(t) the model's least sphere-film gap: the drag of the "
                           "lever's body grows as it nears the surface, a residual trend "
                           "that a constant drag cannot describe"),
            "drag_N_s_per_m_range": [float(np.min(drag)), float(np.max(drag))],
        })
    else:
        drag = np.full(n_samples, case["b2"])
        truth_extra["drag_model"] = "b2 * v(t), a constant b2 = drag_N_s_per_m"
    if case["mode"] == "contact":
        truth_extra["drag_note"] = ("approach only: the drag b2 V is a constant "
                                    f"({case['b2'] * V:.4g} N), indistinguishable from the "
                                    "offset b0; only b0 + b2 V is determined")
    baseline = case["b0"] + case["b1"] * travel + drag * velocity
    recorded = probe_force + baseline
    rng = np.random.default_rng(case["seed"])
    h_meas0, h_piezo0 = case["heights_m"]
    measured = h_meas0 - travel + HEIGHT_NOISE_M * rng.standard_normal(n_samples)
    piezo = h_piezo0 - NOMINAL * travel
    # 4. The file, as afmformats exports one.
    n_app = int(np.sum(segment == 0))
    n_ret = n_samples - n_app
    meta = {
        "curve id": f"ehdjax-synthetic-{name}:0",
        "date": "2025-01-15",
        "duration": float(n_samples * dt),
        "duration approach": float(n_app * dt),
        "enum": 0,
        "feedback mode": "contact",
        "format": "afmformats tab-separated values (synthetic, ehdjax)",
        "imaging mode": "force-distance",
        "instrument": "synthetic colloidal probe (tests/data/make_instrument_data.py)",
        "path": "curve.tab",
        "point count": n_samples,
        "position x": 0.0,
        "position y": 0.0,
        "rate approach": case["rate_hz"],
        "segment count": 2 if n_ret else 1,
        "sensitivity": 5.2e-08,
        "session id": f"ehdjax-synthetic-{name}",
        "setpoint": (case["setpoint_N"] if case["mode"] == "trigger"
                     else float(np.round(recorded[-1] - case["b0"], 10))),
        "software": "ehdjax make_instrument_data",
        "software version": "0.1.0",
        "speed approach": NOMINAL * V,
        "spring constant": k,
        "time": "12:00:00.000",
        "z range": float(NOMINAL * np.max(travel)),
    }
    if n_ret:
        meta.update({"duration retract": float(n_ret * dt), "rate retract": case["rate_hz"],
                     "speed retract": NOMINAL * V})
    columns = {"force": recorded, "height (measured)": measured, "height (piezo)": piezo,
               "segment": segment, "time": times}
    path = folder / "curve.tab"
    with open(path, "w", newline="") as fh:
        fh.write(_tab_text(columns, meta))
    # 5. It must read back: forces to the file's 8 digits, both travels.
    segments = ["both", "approach", "retract"] if n_ret else ["approach"]
    for seg in segments:
        c = read_afm_curve(path, seg)
        rows = {"both": np.arange(n_samples), "approach": np.flatnonzero(segment == 0),
                "retract": np.flatnonzero(segment == 1)}[seg]
        assert len(c) == rows.size, (seg, len(c), rows.size)
        np.testing.assert_allclose(c.t_s, times[rows], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(c.force_N, recorded[rows], rtol=1e-7, atol=1e-18)
        moved = travel[rows] - travel[rows[0]]
        np.testing.assert_allclose(c.travel_measured_m, moved, rtol=0, atol=3e-9)
        np.testing.assert_allclose(c.travel_m, NOMINAL * moved, rtol=0, atol=1e-11)
        assert c.spring_constant_N_per_m == k and c.metadata["imaging mode"] == "force-distance"
    toml = _head(name, AFM, k) + ["[[run]]", 'afm = "curve.tab"']
    if n_ret:
        toml.append('afm_segment = "both"')
    (folder / "experiment.toml").write_text("\n".join(toml) + "\n")
    hydro0 = float(np.median(force[5:25]))
    truth = {
        "E_Pa": case["E"], "eta_s_Pa_s": case["eta_s"], "h00_nm": {"curve": case["h00_nm"]},
        "apparatus": {"viscosity_Pa_s": AFM["viscosity"], "radius_m": AFM["radius"],
                      "stiffness_N_per_m": k, "poisson_ratio": AFM["poisson"]},
        "file": "curve.tab",
        "motion_schedule_s_nm_per_s": [[d, float(np.sign(v)) * V_nm] for d, v in schedule],
        "motion_note": ("the actual motion (the solver's schedule, the measured height's); "
                        "positive velocity approaches"),
        "velocity_nm_per_s": V_nm,
        "sampling_rate_Hz": case["rate_hz"], "samples": n_samples,
        "approach_samples": n_app, "retract_samples": n_ret,
        "recorded_force": ("probe force + force_offset_N + virtual_deflection_N_per_m * "
                           "travel + b2(t) * v(t); travel the actual motor travel toward the "
                           "surface since t = 0 (m), v its velocity (m/s, +V approaching, -V "
                           "retracting)"),
        "force_offset_N": case["b0"],
        "virtual_deflection_N_per_m": case["b1"],
        "drag_N_s_per_m": case["b2"],
        "drag_N_at_start": float(drag[0] * V),
        "probe_force_N_at_start": hydro0,
        "nominal_piezo_factor": NOMINAL,
        "piezo_note": ("height (piezo) is the nominal height: it moves nominal_piezo_factor "
                       "times the actual (measured) travel; height (measured) is the actual "
                       "motion plus the sensor noise, both falling toward the surface"),
        "height_measured_at_start_m": h_meas0, "height_piezo_at_start_m": h_piezo0,
        "height_noise_nm": HEIGHT_NOISE_M * 1e9, "height_noise_seed": case["seed"],
        "least_gap_nm": float(np.min(least[model_rows]) * 1e9),
        "least_central_gap_nm": float(np.min(central[model_rows]) * 1e9),
        "peak_probe_force_N": float(np.max(probe_force)),
        "min_probe_force_N": float(np.min(probe_force)),
        "peak_recorded_force_N": float(np.max(recorded)),
        "extrapolation_max_change_N": float(np.max(moved_f)),
        "noise_N": FORCE_NOISE_N,
        "noise_note": ("the force column is noise-free (to the file's 8 digits); add "
                       "noise_N of Gaussian noise per sample in tests"),
    }
    if trigger:
        truth.update({"setpoint_N": case["setpoint_N"], "turnaround_s": float(t_turn),
                      "turnaround_index": i_turn,
                      "trigger_note": ("the approach stops at the first sample whose probe "
                                       "force (model, no baseline) reaches setpoint_N; the "
                                       "retract then travels as far, at the same speed")})
    truth.update(truth_extra)
    _write_json(folder / "truth.json", truth)
    if truth["least_gap_nm"] < 10.0:
        print(f"{name}: WARNING: the least gap {truth['least_gap_nm']:.1f} nm is below "
              f"10 nm: lower the setpoint", flush=True)
    print(f"{name}: {n_samples} samples ({n_app} approach, {n_ret} retract) at "
          f"{case['rate_hz']:g} Hz, {int(sol.num_steps)} steps; peak probe force "
          f"{truth['peak_probe_force_N']:.4g} N, min {truth['min_probe_force_N']:.4g} N, "
          f"least gap {truth['least_gap_nm']:.1f} nm, drag/probe at start "
          f"{truth['drag_N_at_start'] / hydro0:.2f}, peak strain {float(ej.peak_strain(sol)):.3g}; "
          f"the extrapolation moved the force by up to {np.max(moved_f):.3g} N "
          f"({rel_moved:.2e} of the peak) and the least gap by "
          f"{np.max(moved_h[model_rows]) * 1e9:.4f} nm; files: {_sizes(folder)}", flush=True)


# ------------------------------------------------------------------------- SFA profiles
#
# The camera's frame: the apex of the axisymmetric gap sits at (x_c, y_c), not at the
# origin, and not at any sample point; each point's gap is the model's at
# r = distance from the apex. The sample positions are the camera's: irregular but the
# same in every frame of a run.

PROFILE_NOISE_NM = 1.0

SFA_CASES = {
    # Two runs of a line scan, the apex moved between them; irregular spacing, 3 more
    # points on the +x side.
    "line_scan": dict(kind="line", E=1.0e6, eta_s=1.5e5, runs=[
        dict(V=137.0, h00=2500.0, t_end=50.0, dt=2.5, x_c=11.4, span=(-180.0, 204.0),
             spacing=8.0, seed=21),
        dict(V=200.0, h00=2450.0, t_end=50.0, dt=4.0, x_c=-23.7, span=(-196.0, 180.0),
             spacing=8.0, seed=22),
    ]),
    # A 2-D scatter: 11 x 11 jittered points over +-150 um about a frame centre near the apex.
    "image": dict(kind="image", E=1.0e6, eta_s=0.0, runs=[
        dict(V=170.0, h00=2400.0, t_end=50.0, dt=5.0, x_c=52.3, y_c=-17.8,
             centre=(50.0, -20.0), half=150.0, n=11, seed=31),
    ]),
    # A line scan whose apex drifts by +0.8 um per frame (linear in t).
    "line_drift": dict(kind="line", E=1.2e6, eta_s=1.5e5, runs=[
        dict(V=160.0, h00=2550.0, t_end=50.0, dt=2.5, x_c=11.4, drift_per_frame=0.8,
             span=(-180.0, 204.0), spacing=8.0, seed=41),
    ]),
}


def _line_points(run, n_frames):
    """Camera pixel positions x (um), fixed over the run, jittered +-35 % of the spacing."""
    rng = np.random.default_rng(run["seed"])
    lo = run["x_c"] + run["span"][0]
    hi = run["x_c"] + run["span"][1] + run.get("drift_per_frame", 0.0) * (n_frames - 1)
    base = np.arange(lo, hi + 1e-9, run["spacing"])
    x = base + run["spacing"] * rng.uniform(-0.35, 0.35, base.size)
    return np.round(np.sort(x), 3)


def _image_points(run):
    rng = np.random.default_rng(run["seed"])
    side = np.linspace(-run["half"], run["half"], run["n"])
    step = side[1] - side[0]
    gx, gy = np.meshgrid(side, side, indexing="ij")
    x = run["centre"][0] + gx.ravel() + step * rng.uniform(-0.3, 0.3, gx.size)
    y = run["centre"][1] + gy.ravel() + step * rng.uniform(-0.3, 0.3, gy.size)
    return np.round(x, 3), np.round(y, 3)


def write_sfa_case(folder: Path, name: str, case: dict) -> None:
    """Profiles in the camera's frame at converged resolution, noise-free."""
    ej, jnp, gap_at_points = _solver()
    folder.mkdir(parents=True, exist_ok=True)
    app = PAPER
    solid = _solid(ej, case["E"], case["eta_s"], app["poisson"])
    toml = _head(name, app, app["stiffness"])
    truth = {"E_Pa": case["E"], "eta_s_Pa_s": case["eta_s"], "h00_nm": {},
             "apparatus": {"viscosity_Pa_s": app["viscosity"], "radius_m": app["radius"],
                           "stiffness_N_per_m": app["stiffness"],
                           "poisson_ratio": app["poisson"]},
             "velocity_nm_per_s": {}, "apex_x_um": {}, "frame_times_s": {},
             "points_per_frame": {}}
    if case["kind"] == "image":
        truth["apex_y_um"] = {}
    for k, run in enumerate(case["runs"]):
        run_name = f"run{k}"
        times = np.round(np.arange(0.0, run["t_end"] + 1e-9, run["dt"]), 6)
        drift = run.get("drift_per_frame", 0.0)
        x_c = run["x_c"] + drift * times / run["dt"]  # apex per frame, um
        if case["kind"] == "line":
            x = _line_points(run, times.size)
            y = None
            xs = np.tile(x, times.size)
            r_um = np.abs(xs - np.repeat(x_c, x.size))
        else:
            x, y = _image_points(run)
            xs, ys = np.tile(x, times.size), np.tile(y, times.size)
            r_um = np.hypot(xs - np.repeat(x_c, x.size), ys - run["y_c"])
        ti = np.repeat(np.arange(times.size), x.size)
        rr = r_um * 1e-6
        length = np.sqrt(2 * app["radius"] * run["h00"] * 1e-9)
        scene = ej.Scene(ej.Fluid(app["viscosity"]), ej.Sphere(app["radius"]),
                         ej.Drive(app["stiffness"], run["V"] * 1e-9, run["h00"] * 1e-9),
                         solid)
        gaps = []
        for n in GRID_NS:
            grid = ej.make_grid(n=n, r_max=R_MAX,
                                r_core=max(1.5, 1.2 * float(np.max(rr)) / length))
            sol = ej.simulate(scene, times, grid, ej.SolverOptions(rtol=RTOL, atol=RTOL,
                                                                   max_steps=MAX_STEPS))
            assert sol.finished, sol.message
            gaps.append(np.asarray(gap_at_points(sol, app["radius"], jnp.asarray(ti),
                                                 jnp.asarray(rr))))
        h, moved = _richardson(gaps)
        with open(folder / f"{run_name}.csv", "w") as fh:
            if y is None:
                fh.write("t_s,x_um,h_nm\n")
                for t, xx, hh in zip(times[ti], xs, h * 1e9):
                    fh.write(f"{t:.6g},{xx:.3f},{hh:.6f}\n")
            else:
                fh.write("t_s,x_um,y_um,h_nm\n")
                for t, xx, yy, hh in zip(times[ti], xs, ys, h * 1e9):
                    fh.write(f"{t:.6g},{xx:.3f},{yy:.3f},{hh:.6f}\n")
        toml += ["[[run]]", f"velocity_nm_per_s = {run['V']}", f'profiles = "{run_name}.csv"',
                 ""]
        truth["h00_nm"][run_name] = run["h00"]
        truth["velocity_nm_per_s"][run_name] = run["V"]
        truth["frame_times_s"][run_name] = [float(t) for t in times]
        truth["points_per_frame"][run_name] = int(x.size)
        if drift:
            truth["apex_x_um"][run_name] = [round(float(v), 6) for v in x_c]
            truth["apex_drift_um_per_frame"] = drift
            truth["apex_drift_um_per_s"] = drift / run["dt"]
            truth["apex_x_um_at_t0"] = run["x_c"]
        else:
            truth["apex_x_um"][run_name] = run["x_c"]
        if y is not None:
            truth["apex_y_um"][run_name] = run["y_c"]
        side = (f"{int(np.sum(x < run['x_c']))} points left of the apex, "
                f"{int(np.sum(x > run['x_c']))} right" if y is None else
                f"{x.size} points per frame")
        print(f"{name}/{run_name}: {h.size} points ({times.size} frames, {side}), "
              f"{int(sol.num_steps)} steps, final central gap "
              f"{float(sol.h[-1, 0]) * 1e9:.1f} nm, least sampled gap {np.min(h) * 1e9:.1f} nm, "
              f"peak strain {float(ej.peak_strain(sol)):.3g}; the extrapolation moved the gaps "
              f"by up to {np.max(moved) * 1e9:.4f} nm", flush=True)
    truth["gap_definition"] = ("h_nm at each point is the axisymmetric model's gap at r = "
                               "distance from the apex (x_c[, y_c]) in the camera's frame")
    truth["noise_nm"] = PROFILE_NOISE_NM
    truth["noise_note"] = "h_nm is noise-free; add noise_nm of Gaussian noise per point"
    (folder / "experiment.toml").write_text("\n".join(toml))
    _write_json(folder / "truth.json", truth)
    print(f"{name}: files: {_sizes(folder)}", flush=True)


# ------------------------------------------------------------------------- dynamic SFA
#
# G*(f, D) of a 3 mm sphere in a 0.05 Pa s liquid over a 2 MPa Kelvin-Voigt film
# (tau = 1 ms), as make_fit_data's RESPONSE_CASE, at 10, 40 and 160 Hz. The recorded
# distance D_nm is the instrument's: the true mean gap is D_nm - distance_offset_nm.

RESPONSE = dict(apparatus={"viscosity": 0.05, "radius": 3e-3, "stiffness": 100.0,
                           "poisson": 0.5}, E=2e6, eta_s=2000.0,
                frequencies=(10.0, 40.0, 160.0))
RESPONSE_NOISE_RELATIVE = 0.01
RESPONSE_CASES = {
    "response_offset": dict(offset_nm=15.0, gaps_nm=(100.0, 20000.0), n_gaps=50, repeats=1),
    # Each (f, D) recorded three times: three sweeps over the same distances per frequency.
    "response_repeats": dict(offset_nm=15.0, gaps_nm=(100.0, 20000.0), n_gaps=40,
                             repeats=3),
}


def write_response_run(folder: Path, name: str, case: dict) -> None:
    """G*(f, D) at converged resolution, noise-free, with the instrument's distance offset."""
    ej, _, _ = _solver()
    from ehdjax._numerics.response import default_response_grid

    folder.mkdir(parents=True, exist_ok=True)
    spec = RESPONSE
    app = spec["apparatus"]
    contact = ej.Contact(ej.Fluid(app["viscosity"]), ej.Sphere(app["radius"]),
                         _solid(ej, spec["E"], spec["eta_s"], app["poisson"]))
    recorded_nm = np.round(np.geomspace(*case["gaps_nm"], case["n_gaps"]) + case["offset_nm"],
                           3)
    true_m = (recorded_nm - case["offset_nm"]) * 1e-9
    g = [np.asarray(ej.response(contact, spec["frequencies"], true_m,
                                default_response_grid(n)).G) for n in RESPONSE_NS]
    best = g[1] + (g[1] - g[0]) / 3.0
    rel = np.abs(g[1] - g[0]) / 3.0 / np.abs(g[1])
    with open(folder / "g.csv", "w") as fh:
        fh.write("f_Hz,D_nm,G_real_N_per_m,G_imag_N_per_m\n")
        for i, f in enumerate(spec["frequencies"]):
            for _ in range(case["repeats"]):
                for d, z in zip(recorded_nm, best[i]):
                    fh.write(f"{f:g},{d:.9g},{z.real:.9e},{z.imag:.9e}\n")
    toml = _head(name, app, app["stiffness"]) + ["[[run]]", 'response = "g.csv"', ""]
    (folder / "experiment.toml").write_text("\n".join(toml))
    sigma = RESPONSE_NOISE_RELATIVE * float(np.median(np.abs(best)))
    truth = {"E_Pa": spec["E"], "eta_s_Pa_s": spec["eta_s"], "h00_nm": {},
             "apparatus": {"viscosity_Pa_s": app["viscosity"], "radius_m": app["radius"],
                           "poisson_ratio": app["poisson"]},
             "frequencies_Hz": list(spec["frequencies"]),
             "distance_offset_nm": case["offset_nm"],
             "distance_offset_sign": ("true mean gap = D_nm - distance_offset_nm (the "
                                      "instrument's zero lies distance_offset_nm inside the "
                                      "hydrodynamic origin's side: D_nm reads larger)"),
             "true_gap_range_nm": [float(true_m[0] * 1e9), float(true_m[-1] * 1e9)],
             "gaps_per_frequency": case["n_gaps"], "repeats": case["repeats"],
             "rows": int(best.size * case["repeats"]),
             "extrapolation_max_relative_change": float(np.max(rel)),
             "noise_relative": RESPONSE_NOISE_RELATIVE,
             "noise_N_per_m": float(f"{sigma:.3g}"),
             "noise_note": ("G is noise-free; add noise_N_per_m (noise_relative x the median "
                            "|G*|) of Gaussian noise to G' and to G'' of every row, "
                            "independently per row")}
    if case["repeats"] > 1:
        truth["repeat_layout"] = (f"per frequency, {case['repeats']} consecutive sweeps over "
                                  f"the same {case['n_gaps']} distances: every (f, D) row "
                                  f"appears {case['repeats']} times with identical values")
    _write_json(folder / "truth.json", truth)
    print(f"{name}: {best.size * case['repeats']} rows ({best.size} distinct points), "
          f"|G*| {np.min(np.abs(best)):.3g}..{np.max(np.abs(best)):.3g} N/m; the "
          f"extrapolation moved G* by up to {np.max(rel):.2e} of |G*|; files: "
          f"{_sizes(folder)}", flush=True)


# ------------------------------------------------------------------------- main

ALL = ([(n, write_afm_case, c) for n, c in AFM_CASES.items()]
       + [(n, write_sfa_case, c) for n, c in SFA_CASES.items()]
       + [(n, write_response_run, c) for n, c in RESPONSE_CASES.items()])


def main() -> None:
    only = set(sys.argv[1:])
    unknown = only - {n for n, _, _ in ALL}
    if unknown:
        sys.exit(f"unknown case(s) {sorted(unknown)}; cases: {[n for n, _, _ in ALL]}")
    start = time.perf_counter()
    for name, write, case in ALL:
        if not only or name in only:
            t0 = time.perf_counter()
            print(f"{name}: solving ...", flush=True)
            write(HERE / name, name, case)
            print(f"{name}: done in {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"all done in {time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
