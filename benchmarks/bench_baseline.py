"""What a free AFM baseline costs: the fit with offset, slope and drag eliminated by
variable projection against the same fit with all three known (fixed by their keys).

Curve: ``tests/data/instrument/afm_trigger`` (a 10 um colloidal probe approaching a
Kelvin-Voigt film to a setpoint and retracting, 1703 samples, 50 pN of seeded noise added
here), fitted by ``fitting.fit`` with default settings. Timed, interleaved (free, known,
free, known, ...) so load from other processes falls on both alike, each warm (after a
first fit of each that builds and caches the programs, reported apart):

- ``evaluation``: one Jacobian evaluation of the residual program on the fit's 81-node
  grid, the unit a fit repeats (median of ``--evaluations``);
- ``fit``: the whole default fit (median of ``--fits``).

Run from the repository root::

    python benchmarks/bench_baseline.py            # about 10 minutes on 2 cores
    python benchmarks/bench_baseline.py --fits 0   # evaluations only, a minute

Writes ``benchmarks/results/baseline.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import ROOT, prepare  # noqa: E402

prepare()

import numpy as np  # noqa: E402

CASE = Path(ROOT) / "tests" / "data" / "instrument" / "afm_trigger"
KEYS = {"force_offset_N": "afm_force_offset_N",
        "virtual_deflection_N_per_m": "afm_baseline_slope_N_per_m",
        "drag_N_s_per_m": "afm_drag_N_s_per_m"}


def _experiment(folder: Path, known: bool):
    """The curve with 50 pN of seeded noise; ``known``: the three terms fixed at truth."""
    import fitting

    truth = json.loads((CASE / "truth.json").read_text())
    rng = np.random.default_rng(0)
    lines = []
    for line in (CASE / "curve.tab").read_text().splitlines():
        if line.startswith("#") or not line.strip():
            lines.append(line)
            continue
        cells = line.split("\t")
        cells[0] = f"{float(cells[0]) + truth['noise_N'] * rng.standard_normal():.9e}"
        lines.append("\t".join(cells))
    (folder / "curve.tab").write_text("\r\n".join(lines) + "\r\n")
    extra = "".join(f"{key} = {truth[name]!r}\n" for name, key in KEYS.items()) if known else ""
    (folder / "experiment.toml").write_text(
        (CASE / "experiment.toml").read_text().rstrip("\n") + "\n" + extra)
    return fitting.load_experiment(folder / "experiment.toml")


def _model(experiment):
    """The fit's elastic-film Jacobian program on its first grid, at a start theta."""
    import math

    from fitting._statistics.noise import data_set
    from fitting._residuals.batch import fit_grid, make_batch
    from fitting._residuals.model import Model, Tolerance
    from fitting._residuals.parameters import Layout

    runs = list(experiment.runs)
    data = data_set(runs, None, None)
    layout = Layout(True, True, "free", (0,), 1)
    model = Model(experiment, layout, make_batch(runs, data.weights()), (0.0, 0.0),
                  fit_grid(experiment, runs, 81), Tolerance(1e-6))
    return model, np.array([math.log(2e5), 2e-3, 0.0])


def main() -> None:
    import fitting

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=9)
    parser.add_argument("--fits", type=int, default=2)
    args = parser.parse_args()
    out = {"machine": platform.platform(), "processor": platform.processor(),
           "case": str(CASE.relative_to(ROOT)), "cold_s": {}, "evaluation_s": {},
           "fit_s": {}, "results": {}}
    with tempfile.TemporaryDirectory() as tmp:
        experiments = {}
        for name in ("free", "known"):
            folder = Path(tmp) / name
            folder.mkdir()
            experiments[name] = _experiment(folder, name == "known")
        models = {name: _model(e) for name, e in experiments.items()}
        for name, (model, theta) in models.items():
            start = time.perf_counter()
            model.jacobian(theta)
            out["cold_s"][f"evaluation_{name}"] = time.perf_counter() - start
        times = {name: [] for name in models}
        for _ in range(args.evaluations):
            for name, (model, theta) in models.items():
                start = time.perf_counter()
                model.jacobian(theta)
                times[name].append(time.perf_counter() - start)
        out["evaluation_s"] = {name: float(np.median(t)) for name, t in times.items()}
        fits = {name: [] for name in experiments}
        for k in range(args.fits + (1 if args.fits else 0)):
            for name, experiment in experiments.items():
                start = time.perf_counter()
                result = fitting.fit(experiment)
                elapsed = time.perf_counter() - start
                if k == 0:
                    out["cold_s"][f"fit_{name}"] = elapsed
                else:
                    fits[name].append(elapsed)
                out["results"][name] = {"E_Pa": result.young_modulus_Pa,
                                        "E_Pa_stderr": result.young_modulus_stderr_Pa,
                                        "eta_s_Pa_s": result.solid_viscosity_Pa_s,
                                        "grid_n": result.grid_n, "valid": result.valid,
                                        "evaluations": result.timing_s.get("evaluations")}
                print(f"{name}: {elapsed:.1f} s, E = {result.young_modulus_Pa:.6g} +- "
                      f"{result.young_modulus_stderr_Pa:.2g} Pa", flush=True)
        if args.fits:
            out["fit_s"] = {name: float(np.median(t)) for name, t in fits.items()}
    ratio = {k: out[k]["free"] / out[k]["known"] for k in ("evaluation_s", "fit_s")
             if out[k]}
    out["ratio_free_over_known"] = ratio
    print(json.dumps({k: out[k] for k in ("evaluation_s", "fit_s", "ratio_free_over_known")},
                     indent=2))
    path = Path(ROOT) / "benchmarks" / "results" / "baseline.json"
    path.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
