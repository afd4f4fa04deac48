"""Force-map throughput: ``fit-map`` over a 16 x 16 map against a shell loop of
``fit-modulus``, one process per curve, over a subset of the same curves.

Map: ``benchmarks/data/map16`` from ``tests/data/make_map_data.py bench`` (made first if
missing, about 10 minutes): 256 trigger-mode colloidal-probe curves (801-1001 samples
each) on a soft film with a stiff inclusion, each with its own baseline and noise, 8 of
them without a film (noise only, contact from the start).

Measured as a user runs them, whole processes, on this machine:

- ``fit-map EXP --out DIR --no-plots`` (local processes, one per core), on an empty
  program cache (cold: every program compiled) unless ``--warm``;
- ``fit-modulus EXP_k --out DIR_k --no-plots`` for each of ``--loop`` curves in turn
  (each curve its own experiment file, ``afm_index = k``), the first on an empty cache,
  the others on what it left (what a user's loop gets after its first curve).

Throughput is curves per minute of wall time; the loop's is its warm median's.
``--fit-map-only`` / ``--loop-only`` run one side. Run from the repository root::

    python benchmarks/bench_map.py                # about 25 minutes on 2 cores

Writes ``benchmarks/results/map.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import ROOT  # noqa: E402

MAP = Path(ROOT) / "benchmarks" / "data" / "map16"
BIN = Path(sys.executable).parent


def _env(cache: Path) -> dict:
    env = dict(os.environ, EHDJAX_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    env.pop("JAX_ENABLE_X64", None)
    return env


def _timed(cmd, env) -> tuple[float, int, str]:
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    return time.perf_counter() - start, done.returncode, done.stdout + done.stderr


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--loop", type=int, default=5, help="curves of the fit-modulus loop")
    p.add_argument("--warm", action="store_true", help="fit-map on a warm cache")
    side = p.add_mutually_exclusive_group()
    side.add_argument("--fit-map-only", action="store_true")
    side.add_argument("--loop-only", action="store_true")
    args = p.parse_args()
    if not (MAP / "map.h5").exists():
        subprocess.run([sys.executable, str(Path(ROOT) / "tests" / "data" / "make_map_data.py"),
                        "bench"], check=True)
    truth = json.loads((MAP / "truth.json").read_text())
    work = Path(tempfile.mkdtemp(prefix="bench-map-"))
    record = {"machine": f"{platform.processor() or platform.machine()}, "
                         f"{os.cpu_count()} cores", "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "load_average_at_start": os.getloadavg(), "curves": len(truth["curves"])}
    if not args.loop_only:
        cache = work / "cache-map"
        if args.warm:
            cache = Path(os.environ.get("EHDJAX_CACHE_DIR", work / "cache-map"))
        cmd = [str(BIN / "fit-map"), str(MAP / "experiment.toml"), "--out", str(work / "map"),
               "--no-plots"]
        seconds, code, text = _timed(cmd, _env(cache))
        print(text[-3000:], flush=True)
        assert code == 0, text[-3000:]
        info = json.loads((work / "map" / "map.json").read_text())
        record["fit_map"] = {"command": " ".join(cmd[1:]), "wall_s": seconds,
                             "cache": "warm" if args.warm else "cold",
                             "curves_per_minute": 60.0 * len(truth["curves"]) / seconds,
                             "valid": info["valid"], "workers": info["workers"]}
        record["fit_map"]["accuracy"] = _accuracy(work / "map" / "map.csv", truth)
        print(json.dumps(record["fit_map"], indent=1), flush=True)
    if not args.fit_map_only:
        cache = work / "cache-loop"
        picks = [c["index"] for c in truth["curves"] if c["kind"] == "film"][::37][:args.loop]
        times = []
        for k in picks:
            toml = work / f"curve{k}.toml"
            toml.write_text((MAP / "experiment.toml").read_text().replace(
                'afm = "map.h5"', f'afm = "{MAP / "map.h5"}"\nafm_index = {k}'))
            cmd = [str(BIN / "fit-modulus"), str(toml), "--out", str(work / f"fit{k}"),
                   "--no-plots", "--quiet"]
            seconds, code, text = _timed(cmd, _env(cache))
            assert code in (0, 1), text[-3000:]
            times.append(seconds)
            print(f"fit-modulus curve {k}: {seconds:.1f} s", flush=True)
        warm = sorted(times[1:])
        median = warm[len(warm) // 2] if warm else times[0]
        record["loop"] = {"curves": picks, "wall_s": times, "cold_first_s": times[0],
                          "warm_median_s": median, "curves_per_minute": 60.0 / median}
    if "fit_map" in record and "loop" in record:
        record["throughput_ratio"] = (record["fit_map"]["curves_per_minute"]
                                      / record["loop"]["curves_per_minute"])
    out = Path(ROOT) / "benchmarks" / "results" / "map.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record, indent=2))
    shutil.rmtree(work, ignore_errors=True)


def results_md_section(r: dict) -> list:
    """benchmarks/RESULTS.md's section from ``results/map.json``."""
    lines = ["## Force maps (`python benchmarks/bench_map.py`)", "",
             f"Measured {r['date']}, {r['machine']}, load average at start "
             f"{', '.join(f'{x:.1f}' for x in r['load_average_at_start'])}. A 16 x 16 map of "
             f"{r['curves']} trigger-mode colloidal-probe curves (`tests/data/make_map_data.py "
             "bench`: a soft film, 200 kPa, with a stiff inclusion, 2 MPa, each curve with "
             "its own baseline and noise, 8 curves without a film), fitted by whole "
             "processes as a user runs them:", "",
             "| command | curves | wall s | curves per minute |", "|---|---|---|---|"]
    fm, lp = r.get("fit_map"), r.get("loop")
    if fm:
        lines.append(f"| `fit-map` ({fm['workers']}, {fm['cache']} program cache) | "
                     f"{r['curves']} | {fm['wall_s']:.0f} | {fm['curves_per_minute']:.1f} |")
    if lp:
        lines.append(f"| `fit-modulus` loop, first curve (empty cache) | 1 | "
                     f"{lp['cold_first_s']:.1f} | {60.0 / lp['cold_first_s']:.2f} |")
        lines.append(f"| `fit-modulus` loop, each later curve (median of "
                     f"{len(lp['wall_s']) - 1}) | {len(lp['wall_s'])} | "
                     f"{lp['warm_median_s']:.1f} | {lp['curves_per_minute']:.2f} |")
    lines.append("")
    if "throughput_ratio" in r:
        lines.append(f"Throughput, fit-map against the loop's warm curves: "
                     f"**{r['throughput_ratio']:.1f}x** (target 10x; the 16 x 16 map within "
                     f"15 minutes: {fm['wall_s'] / 60:.1f} min).")
        lines.append("")
    if fm and fm.get("accuracy"):
        a = fm["accuracy"]
        z = [float(x) for x in a.get("z_scores", [])]
        spread = ""
        if z:
            mean = sum(z) / len(z)
            sd = (sum((x - mean) ** 2 for x in z) / max(len(z) - 1, 1)) ** 0.5
            spread = (f" (E - truth in standard errors: mean {mean:.2f}, standard deviation "
                      f"{sd:.2f}, largest {max(abs(x) for x in z):.2f}: the error bars are "
                      "what the scatter is)")
        lines.append(f"The map against its truth: {a['film_valid']} of {a['film_curves']} film "
                     f"curves valid, {a['film_within_3se']} of them with E within 3 standard "
                     f"errors{spread}; {a['no_film_invalid']} of the {a['no_film_curves']} "
                     "curves without a film marked invalid, each with its reason.")
        lines.append("")
    lines += [
        "Where the time goes: a curve costs its fit, about 5 s of one core (a few dozen "
        "Jacobian evaluations of 0.06-0.08 s on 96 nodes, the numerical check's residuals "
        "on 161, 321 and a wider grid, once), in a map as alone: the lanes share the "
        "compiled programs and their calls, not the arithmetic, since on a CPU the lanes "
        "of a call are solved one after the other (vmap was slower than a loop: Sweeps, "
        "above). So fit-map's gain over the loop is the loop's process start and program "
        "loading (about 4 s of each warm curve) and the second core; 10x would need the "
        "curve's solve itself about 3x cheaper (a W-method reusing one LU over several "
        "steps is the lever), or an accelerator, on which the same lane program vmaps.",
        ""]
    return lines


def _accuracy(csv_path: Path, truth: dict) -> dict:
    """How the map came out against the truth: the valid film and inclusion curves within
    3 standard errors, the curves without a film marked invalid."""
    import csv

    with open(csv_path) as fh:
        rows = {int(r["index"]): r for r in csv.DictReader(fh)}
    out = {"film_within_3se": 0, "film_curves": 0, "film_valid": 0,
           "no_film_invalid": 0, "no_film_curves": 0, "z_scores": []}
    for c in truth["curves"]:
        r = rows[c["index"]]
        if c["kind"] != "film":
            out["no_film_curves"] += 1
            out["no_film_invalid"] += r["valid"] == "false"
            continue
        out["film_curves"] += 1
        if r["valid"] != "true":
            continue
        out["film_valid"] += 1
        z = (float(r["E_Pa"]) - c["E_Pa"]) / float(r["E_Pa_stderr"])
        out["z_scores"].append(round(z, 3))
        out["film_within_3se"] += abs(z) < 3
    return out


if __name__ == "__main__":
    main()
