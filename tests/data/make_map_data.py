"""Make synthetic AFM force maps: a soft film with a stiff inclusion, on a tilted sample,
each curve with its own baseline and noise, and curves no fit should accept.

    python tests/data/make_map_data.py test    # tests/data/map/: 3 x 3 curves (~4 min)
    python tests/data/make_map_data.py bench   # benchmarks/data/map16/: 16 x 16 (~6 min)

No inverse crime: every distinct curve (film or inclusion, at each h00 the tilt gives) is
solved as ``make_instrument_data.py`` solves its AFM cases: on 501 and 1001 nodes to
r_max = 40 sqrt(2 R h00) at rtol = atol = 1e-9, Richardson-extrapolated, in trigger mode
(approach until the probe force reaches the setpoint, retract as far). The fits use 81-321
nodes. Each curve then gets its own baseline (offset, virtual deflection, drag on the
lever), the piezo's 3 % calibration error, 0.2 nm of height noise and ``NOISE_N`` of force
noise, all seeded by its index, so the map file is what an instrument would write. Two
kinds of curve carry no film to fit:

* ``noise``: the probe never came near the surface (the drive ran, nothing else): the
  force is the baseline and the noise;
* ``contact``: the probe starts in contact: the force rises linearly with travel from
  the first sample (an indentation at twice the lever's stiffness).

The map is one afmformats HDF5 file (``map.h5``, a group per curve, with "grid index
x/y" and "position x/y" metadata), an ``experiment.toml`` naming it, and ``truth.json``
with every curve's kind, E, h00 and baseline.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from make_instrument_data import (AFM, GRID_NS, HEIGHT_NOISE_M, NOMINAL,  # noqa: E402
                                  _afm_solve, _head, _richardson, _solver, _write_json)

ROOT = Path(__file__).resolve().parents[2]
NOISE_N = 5e-11  # the lever's thermal noise per sample
LEVER = dict(k=0.5, V_um_s=10.0, rate_hz=2000.0, setpoint_N=2.0e-8, eta_s=0.0)
FILM_E, INCLUSION_E = 2.0e5, 2.0e6  # Pa
PITCH_UM = 2.0  # between neighbouring curves

MAPS = {
    # 3 x 3: the inclusion at (1, 1) and (2, 1), noise only at (0, 2), contact at (2, 2).
    "test": dict(folder=ROOT / "tests" / "data" / "map", n=3, h00_nm=(2000.0,),
                 inclusion=lambda ix, iy: (ix, iy) in ((1, 1), (2, 1)),
                 special={(0, 2): "noise", (2, 2): "contact"}),
    # 16 x 16: a disc of radius 4 pitches in the middle; the tilt steps h00 from 2000 to
    # 2400 nm across x; 4 noise-only and 4 contact curves along the edges.
    "bench": dict(folder=ROOT / "benchmarks" / "data" / "map16", n=16,
                  h00_nm=(2000.0, 2400.0),
                  inclusion=lambda ix, iy: (ix - 7.5) ** 2 + (iy - 7.5) ** 2 <= 16.0,
                  special={**{(0, j): "noise" for j in (0, 5, 10, 15)},
                           **{(15, j): "contact" for j in (0, 5, 10, 15)}}),
}


def _probe_force(ej, E, h00_nm):
    """The trigger-mode curve of a film E at h00: (times, travel, segment, probe force)."""
    case = dict(LEVER, E=E, h00_nm=h00_nm)
    k, V, dt = case["k"], case["V_um_s"] * 1e-6, 1.0 / case["rate_hz"]
    t_probe = (h00_nm * 1e-9 + 3 * case["setpoint_N"] / k) / V
    while True:
        probe_times = np.arange(int(t_probe / dt) + 1) * dt
        (probe,), psol = _afm_solve(ej, case, [[probe_times[-1], V]], probe_times,
                                    GRID_NS[1:], allow_stop=True)
        hit = np.flatnonzero(probe[0] >= case["setpoint_N"])
        if hit.size:
            break
        t_probe *= 1.2
    i_turn = int(hit[0])
    t_turn = round(i_turn * dt, 12)
    schedule = [[t_turn, V], [t_turn, -V]]
    n = 2 * i_turn + 1
    times = np.arange(n) * dt
    pairs, sol = _afm_solve(ej, case, schedule, times, GRID_NS)
    force, moved = _richardson([p[0] for p in pairs])
    least, _ = _richardson([p[1] for p in pairs])
    segment = np.where(np.arange(n) <= i_turn, 0, 1).astype(np.int64)
    travel = np.interp(times, [0.0, t_turn, 2 * t_turn], [0.0, V * t_turn, 0.0])
    print(f"  E = {E:.3g} Pa, h00 = {h00_nm:g} nm: {n} samples, least gap "
          f"{np.min(least) * 1e9:.1f} nm, extrapolation moved the force by up to "
          f"{np.max(moved):.2g} N", flush=True)
    return times, travel, segment, force, float(np.min(least) * 1e9)


def make_map(name: str) -> None:
    import h5py
    import afmformats

    spec = MAPS[name]
    folder, n = spec["folder"], spec["n"]
    folder.mkdir(parents=True, exist_ok=True)
    ej, _, _ = _solver()
    solved = {}
    for E in (FILM_E, INCLUSION_E):
        for h00 in spec["h00_nm"]:
            solved[E, h00] = _probe_force(ej, E, h00)
    k, V = LEVER["k"], LEVER["V_um_s"] * 1e-6
    path = folder / "map.h5"
    if path.exists():
        path.unlink()
    curves = []
    with h5py.File(path, "w") as h5:
        for iy in range(n):
            for ix in range(n):
                index = iy * n + ix
                rng = np.random.default_rng(1000 + index)
                h00 = spec["h00_nm"][min(ix * len(spec["h00_nm"]) // n,
                                         len(spec["h00_nm"]) - 1)]
                kind = spec["special"].get((ix, iy), "film")
                inclusion = kind == "film" and spec["inclusion"](ix, iy)
                E = INCLUSION_E if inclusion else FILM_E
                times, travel, segment, probe, least = solved[E, h00]
                velocity = np.where(segment == 0, V, -V)
                if kind == "noise":
                    probe = np.zeros_like(probe)
                elif kind == "contact":
                    probe = 5e-9 + 2.0 * k * travel
                b0 = float(rng.uniform(-2e-9, 2e-9))
                b1 = float(rng.uniform(1e-4, 5e-4))
                b2 = float(rng.uniform(0.5e-4, 1.5e-4))
                recorded = (probe + b0 + b1 * travel + b2 * velocity
                            + NOISE_N * rng.standard_normal(times.size))
                h_meas0 = 15e-6 + 1e-9 * (h00 - 2000.0)
                measured = h_meas0 - travel + HEIGHT_NOISE_M * rng.standard_normal(times.size)
                piezo = 18e-6 + 1e-9 * (h00 - 2000.0) - NOMINAL * travel
                data = {"force": recorded, "height (measured)": measured,
                        "height (piezo)": piezo, "segment": segment,
                        "time": times}
                meta = {"enum": index, "path": path, "imaging mode": "force-distance",
                        "spring constant": k, "sensitivity": 5.2e-8,
                        "rate approach": LEVER["rate_hz"], "rate retract": LEVER["rate_hz"],
                        "speed approach": NOMINAL * V, "speed retract": NOMINAL * V,
                        "setpoint": LEVER["setpoint_N"], "segment count": 2,
                        "duration": float(times[-1]), "point count": int(times.size),
                        "grid index x": ix, "grid index y": iy,
                        "grid shape x": n, "grid shape y": n,
                        "position x": ix * PITCH_UM * 1e-6, "position y": iy * PITCH_UM * 1e-6,
                        "software": "ehdjax make_map_data", "software version": "0.1.0",
                        "date": "2025-01-15", "time": "12:00:00.000",
                        "session id": f"ehdjax-synthetic-map-{name}",
                        "curve id": f"ehdjax-synthetic-map-{name}:{index}"}
                afmformats.AFMForceDistance(data, meta).export_data(h5, fmt="hdf5")
                curves.append({"index": index, "ix": ix, "iy": iy, "kind": kind,
                               "E_Pa": E if kind == "film" else None,
                               "inclusion": inclusion, "h00_nm": h00,
                               "least_gap_nm": least if kind == "film" else None,
                               "force_offset_N": b0, "virtual_deflection_N_per_m": b1,
                               "drag_N_s_per_m": b2})
    toml = _head(f"map_{name}", AFM, k) + ["[[run]]", 'afm = "map.h5"',
                                           'afm_segment = "both"']
    (folder / "experiment.toml").write_text("\n".join(toml) + "\n")
    truth = {
        "film_E_Pa": FILM_E, "inclusion_E_Pa": INCLUSION_E, "eta_s_Pa_s": 0.0,
        "noise_N": NOISE_N, "grid": [n, n], "pitch_um": PITCH_UM,
        "apparatus": {"viscosity_Pa_s": AFM["viscosity"], "radius_m": AFM["radius"],
                      "stiffness_N_per_m": k, "poisson_ratio": AFM["poisson"]},
        "lever": LEVER, "nominal_piezo_factor": NOMINAL,
        "height_noise_nm": HEIGHT_NOISE_M * 1e9,
        "recorded_force": ("probe force + force_offset_N + virtual_deflection_N_per_m * "
                           "travel + drag_N_s_per_m * v + noise"),
        "index_note": ("index: the curve's place in map.h5 as afmformats lists it (what "
                       "afm_index picks and map.csv's index column names); written "
                       "iy * n + ix as the group's enum, listed in the groups' name order"),
        "curves": curves}
    index_by_file(folder, truth)


def index_by_file(folder: Path, truth: dict) -> None:
    """Each truth curve's ``index`` set to its place in the file as read back (afmformats
    lists an .h5's groups by name: "0", "1", "10", ...), every grid position checked;
    truth.json written."""
    from ehdjax._experiment.maps import load_map

    m = load_map(folder / "experiment.toml")
    n = truth["grid"][0]
    assert len(m) == n * n and m.shape == (n, n), (len(m), m.shape)
    at = {(int(m.ix[k]), int(m.iy[k])): k for k in range(len(m))}
    for c in truth["curves"]:
        c["index"] = at[c["ix"], c["iy"]]
    truth["curves"].sort(key=lambda c: c["index"])
    _write_json(folder / "truth.json", truth)
    path = folder / "map.h5"
    print(f"{folder.name}: {n} x {n} curves in {path} ({path.stat().st_size / 1e6:.1f} MB)",
          flush=True)


def main() -> None:
    names = sys.argv[1:] or list(MAPS)
    unknown = set(names) - set(MAPS)
    if unknown:
        sys.exit(f"unknown map(s) {sorted(unknown)}; maps: {list(MAPS)}")
    for name in names:
        start = time.perf_counter()
        print(f"{name}: solving ...", flush=True)
        make_map(name)
        print(f"{name}: done in {time.perf_counter() - start:.0f} s", flush=True)


if __name__ == "__main__":
    main()
