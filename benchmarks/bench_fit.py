"""Fit benchmark: the whole ``fit-modulus`` process on three runs, about 18,500 points.

    python benchmarks/bench_fit.py [--repeats 2]

Data: the paper's thick-film scene as a Kelvin-Voigt half-space (E = 1.08 MPa,
eta_s = 1.5e5 Pa s), runs at 69, 137 and 355 nm/s (the last stops after 8.3 um), 0-60 s
every 1 s, r = 0..200 um every 2 um, 1 nm Gaussian noise (seed 7). Made at converged
resolution, independent of the fit's discretisation (``tests/data/make_fit_data.py``:
501 nodes to r_max = 20 sqrt(2 R h00), rtol 1e-9), cached under
``~/.cache/ehdjax/bench_fit_data``.

Timed as a user runs it, whole processes, side by side in one run:
- ``fit-modulus EXPERIMENT --out DIR`` cold (empty compile cache) and warm (the cache
  filled by the cold run), with plots and with ``--no-plots``; the fit's own split
  (start scan, elastic and Kelvin-Voigt fits, numerical check) from its fit.json;
- the plain numpy/scipy script that simulates the same three runs once
  (``benchmarks/simulate_scipy.py``, elastic film, N = 241, BDF): the target is a warm
  ``fit-modulus`` within 10x of it.

Writes ``benchmarks/results/fit.json`` and prints a summary: the recovered E and eta_s in
standard errors from the truth, and the numerical shift the check corrected.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "tests" / "data"))

TRUE_E, TRUE_ETA = 1.08e6, 1.5e5
CACHE = Path(os.path.expanduser("~")) / ".cache" / "ehdjax" / "bench_fit_data"
NOISE_NM, SEED = 1.0, 7


def make_data() -> Path:
    """The noisy experiment's TOML path (made once, then reused)."""
    noisy = CACHE / "noisy"
    if (noisy / "experiment.toml").exists():
        return noisy / "experiment.toml"
    import make_fit_data as m
    import numpy as np

    case = dict(apparatus=m.PAPER, E=TRUE_E, eta_s=TRUE_ETA, runs=[
        dict(V=v, h00=h00, stop=stop, t_end=60.0, sampling=("regular", 1.0, 200.0, 2.0))
        for v, h00, stop in ((69.0, 2600.0, None), (137.0, 2500.0, None),
                             (355.0, 2550.0, 8.3e3 / 355.0))])
    clean = CACHE / "clean"
    m.write_case(clean, "bench_fit", case)
    rng = np.random.default_rng(SEED)
    noisy.mkdir(parents=True, exist_ok=True)
    for path in sorted(clean.iterdir()):
        if path.suffix != ".csv":
            shutil.copy(path, noisy / path.name)
            continue
        lines = path.read_text().splitlines()
        rows = [line.split(",") for line in lines[1:]]
        h = np.array([float(r[2]) for r in rows]) + NOISE_NM * rng.standard_normal(len(rows))
        text = [lines[0]] + [f"{r[0]},{r[1]},{x:.4f}" for r, x in zip(rows, h)]
        (noisy / path.name).write_text("\n".join(text) + "\n")
    return noisy / "experiment.toml"


def timed(argv, cache: Path) -> tuple[float, subprocess.CompletedProcess]:
    env = dict(os.environ, EHDJAX_CACHE_DIR=str(cache))
    start = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env=env)
    return time.perf_counter() - start, proc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=2, help="warm repeats (median)")
    args = ap.parse_args(argv)
    from bench_forward import machine_info

    t0 = time.perf_counter()
    experiment = make_data()
    print(f"data: {experiment.parent} ({time.perf_counter() - t0:.1f} s)", flush=True)
    fit_cmd = [sys.executable, "-m", "fitting.cli", str(experiment)]
    scipy_cmd = [sys.executable, str(HERE / "simulate_scipy.py"), str(experiment),
                 "--young-modulus-Pa", str(TRUE_E)]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cache = tmp / "cache"
        wall, proc = timed(fit_cmd + ["--out", str(tmp / "cold")], cache)
        if proc.returncode not in (0, 1):
            print(proc.stderr, file=sys.stderr)
            return 1
        rows["fit_modulus_cold_s"] = wall
        payload = json.loads((tmp / "cold" / "fit.json").read_text())
        rows["fit_modulus_cold_split_s"] = payload["timing_s"]
        warm, bare, scipy = [], [], []
        for k in range(args.repeats):  # interleaved, so load drifts hit all alike
            wall, proc = timed(fit_cmd + ["--out", str(tmp / f"warm{k}")], cache)
            warm.append(wall)
            wall, proc = timed(fit_cmd + ["--out", str(tmp / f"bare{k}"), "--no-plots"], cache)
            bare.append(wall)
            wall, proc = timed(scipy_cmd + ["--out", str(tmp / f"scipy{k}")], cache)
            if proc.returncode != 0:
                print(proc.stderr, file=sys.stderr)
                return 1
            scipy.append(wall)
        warm_payload = json.loads((tmp / "warm0" / "fit.json").read_text())
    rows.update(
        fit_modulus_warm_s=statistics.median(warm),
        fit_modulus_warm_no_plots_s=statistics.median(bare),
        numpy_scipy_three_runs_s=statistics.median(scipy),
        fit_modulus_warm_split_s=warm_payload["timing_s"],
        fit_modulus_warm_fit_wall_s=warm_payload["wall_time_s"],
    )
    rows["warm_over_scipy"] = rows["fit_modulus_warm_s"] / rows["numpy_scipy_three_runs_s"]
    p = payload
    out = dict(
        machine=machine_info(), n_points=p["n_points"], model=p["model"],
        valid=p["valid"], grid_n=p["grid_n"],
        E_Pa=p["E_Pa"], E_Pa_stderr=p["E_Pa_stderr"],
        E_error_in_stderr=(p["E_Pa"] - TRUE_E) / p["E_Pa_stderr"],
        eta_s_Pa_s=p["eta_s_Pa_s"], eta_s_Pa_s_stderr=p["eta_s_Pa_s_stderr"],
        eta_s_error_in_stderr=(p["eta_s_Pa_s"] - TRUE_ETA) / p["eta_s_Pa_s_stderr"],
        numerical_shift=p["numerical_shift"], numerical_error=p["numerical_error"],
        likelihood_ratio_p_value=p["likelihood_ratio_p_value"],
        residual_rms_nm=p["residual_rms_nm"], noise_model_free_nm=p["noise_model_free_nm"],
        timings=rows, repeats=args.repeats,
    )
    path = HERE / "results" / "fit.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    print(f"\nfit-modulus on {p['n_points']} points: cold {rows['fit_modulus_cold_s']:.1f} s, "
          f"warm {rows['fit_modulus_warm_s']:.1f} s ({rows['fit_modulus_warm_no_plots_s']:.1f} s "
          f"without plots); numpy/scipy simulation of the three runs "
          f"{rows['numpy_scipy_three_runs_s']:.2f} s: warm/scipy = {rows['warm_over_scipy']:.1f} "
          f"(target <= 10). E {out['E_error_in_stderr']:+.2f} and eta_s "
          f"{out['eta_s_error_in_stderr']:+.2f} standard errors from the truth.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
