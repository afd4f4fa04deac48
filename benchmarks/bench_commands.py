"""The commands as a user runs them: whole processes, cold and warm, side by side.

    python benchmarks/bench_commands.py [--repeats 3] [--only simulate,scipy,...]

Each command runs as a fresh process (``subprocess``), timed from start to exit:

- ``simulate_no_plots``: ``ehdjax simulate --no-plots`` of the bundled three-run
  experiment (``fitting/example/experiment.toml``, 3,403 measured points, elastic film,
  E = 1.08 MPa);
- ``simulate``: the same with its plots;
- ``scipy``: ``benchmarks/simulate_scipy.py``, a plain numpy/scipy script that does the
  same solves at the same accuracy (same grid, scipy BDF at rtol 1e-6, atol 1e-9, whose
  time-integration error matches ehdjax's default options) and writes the same CSVs;
- ``fit``: ``fit-modulus --example``, plots and report included;
- ``fit_no_plots``: ``fit-modulus --example --no-plots`` (skipped, and recorded so, when
  the installed fit-modulus refuses the flag);
- ``bare_jax`` and ``bare_scipy``: a process that only imports JAX and runs one
  operation, and one that only imports numpy and scipy: the floors under each side.

Every repeat gives each command an empty cache folder (``EHDJAX_CACHE_DIR``): the first
process is the cold run, a second one on the cache the first left is the warm run.
Commands run interleaved, repeat by repeat, so that load from other processes hits all
alike; medians are reported, and ratios are of medians from this one run. The largest
difference between the ehdjax and scipy outputs is recorded too (the equal-accuracy
check).

Writes ``benchmarks/results/commands.json``; ``python benchmarks/run_all.py
--results-only`` puts it into ``benchmarks/RESULTS.md``.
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

_HERE = os.path.dirname(os.path.abspath(__file__))
_ROOT = os.path.dirname(_HERE)
EXPERIMENT = os.path.join(_ROOT, "fitting", "example", "experiment.toml")
E_PA = "1.08e6"


def _bin(name):
    """The console script next to this Python (the venv's), else the one on PATH."""
    here = os.path.join(os.path.dirname(sys.executable), name)
    return here if os.path.exists(here) else (shutil.which(name) or name)


def commands(out):
    """name -> argv writing into ``out`` (a folder that does not exist yet)."""
    sim = [_bin("ehdjax"), "simulate", EXPERIMENT, "--young-modulus-Pa", E_PA, "--out", out,
           "--quiet"]
    return {
        "simulate_no_plots": sim + ["--no-plots"],
        "simulate": sim,
        "scipy": [sys.executable, os.path.join(_HERE, "simulate_scipy.py"), EXPERIMENT,
                  "--young-modulus-Pa", E_PA, "--out", out],
        "fit": [_bin("fit-modulus"), "--example", "--out", out, "--quiet"],
        "fit_no_plots": [_bin("fit-modulus"), "--example", "--out", out, "--quiet",
                         "--no-plots"],
        "bare_jax": [sys.executable, "-c",
                     "import jax, jax.numpy as jnp; jnp.zeros(1).block_until_ready()"],
        "bare_scipy": [sys.executable, "-c", "import numpy, scipy.integrate, scipy.linalg"],
    }


def run_once(argv, cache):
    """Wall time of one process (s), its exit code and stderr."""
    env = dict(os.environ, EHDJAX_CACHE_DIR=cache, OPENBLAS_NUM_THREADS="1", PJRT_NPROC="1")
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, cwd=_ROOT)
    return time.perf_counter() - t0, done.returncode, done.stderr


def refused(code, stderr):
    """argparse's answer to an unknown flag."""
    return code == 2 and "unrecognized arguments" in stderr


def max_difference(dir_a, dir_b):
    """Largest |h_nm| difference between two folders' point CSVs, in nm."""
    import numpy as np

    worst = 0.0
    for name in sorted(os.listdir(dir_b)):
        if not name.endswith(".csv") or name.endswith(".force.csv"):
            continue
        a = np.loadtxt(os.path.join(dir_a, name), delimiter=",", skiprows=1)
        b = np.loadtxt(os.path.join(dir_b, name), delimiter=",", skiprows=1)
        if a.shape != b.shape or not np.array_equal(a[:, :2], b[:, :2]):
            return float("nan")
        worst = max(worst, float(np.max(np.abs(a[:, 2] - b[:, 2]))))
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fit-repeats", type=int, default=None,
                    help="repeats of the two fit-modulus commands, at most --repeats "
                         "(default: --repeats)")
    ap.add_argument("--only", default=None, help="comma-separated subset of the commands")
    ap.add_argument("--out", default=os.path.join(_HERE, "results"))
    args = ap.parse_args(argv)
    sys.path.insert(0, _HERE)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    from bench_forward import machine_info

    names = list(commands("x"))
    if args.only:
        names = [n for n in args.only.split(",") if n]
    times = {n: {"cold": [], "warm": []} for n in names}
    skipped = {}
    diff = None
    work = tempfile.mkdtemp(prefix="bench_commands.")
    try:
        for rep in range(args.repeats):
            for name in names:
                if name in skipped:
                    continue
                if name.startswith("fit") and rep >= (args.fit_repeats or args.repeats):
                    continue
                cache = tempfile.mkdtemp(dir=work)
                for kind in ("cold", "warm"):
                    out = os.path.join(work, f"{name}.{rep}.{kind}")
                    seconds, code, err = run_once(commands(out)[name], cache)
                    if refused(code, err):
                        skipped[name] = err.strip().splitlines()[-1]
                        break
                    if code not in (0, 1):  # 1: a fit that did not converge still ran
                        tail = (err.strip().splitlines() or ["?"])[-1]
                        skipped[name] = f"failed (exit {code}): {tail}"
                        print(f"bench_commands: {name} exited {code}:\n{err}", file=sys.stderr)
                        break
                    times[name][kind].append(seconds)
                    print(f"round {rep + 1}: {name} {kind} {seconds:.2f} s", flush=True)
                shutil.rmtree(cache, ignore_errors=True)
        a = os.path.join(work, "simulate_no_plots.0.warm")
        b = os.path.join(work, "scipy.0.warm")
        if os.path.isdir(a) and os.path.isdir(b):
            diff = max_difference(a, b)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    state = {}
    for part in ("ehdjax", "fitting"):  # which code was timed
        try:
            state[f"git_dirty_{part}"] = bool(subprocess.run(
                ["git", "status", "--porcelain", part], cwd=_ROOT, capture_output=True,
                text=True).stdout.strip())
        except OSError:
            pass
    try:
        state["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_ROOT,
                                             capture_output=True, text=True).stdout.strip()
    except OSError:
        pass
    medians = {n: {k: statistics.median(v) for k, v in t.items() if v}
               for n, t in times.items() if n not in skipped}
    result = dict(
        machine=machine_info(), code=state, repeats=args.repeats,
        fit_repeats=min(args.fit_repeats or args.repeats, args.repeats),
        experiment=os.path.relpath(
            EXPERIMENT, _ROOT), young_modulus_Pa=float(E_PA), times_s=times,
        median_s=medians, skipped=skipped, max_h_difference_ehdjax_scipy_nm=diff,
        commands={n: " ".join(os.path.basename(c) if i == 0 else c
                              for i, c in enumerate(commands("OUT")[n])) for n in names},
    )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "commands.json"), "w") as f:
        json.dump(result, f, indent=1)
    print("\n".join(results_md_section(result)))
    return 0


_LABELS = {
    "simulate_no_plots": "`ehdjax simulate --no-plots`",
    "simulate": "`ehdjax simulate` (plots)",
    "scipy": "numpy/scipy script (`benchmarks/simulate_scipy.py`)",
    "fit": "`fit-modulus --example` (plots, report)",
    "fit_no_plots": "`fit-modulus --example --no-plots`",
    "bare_jax": "bare JAX process (import, one operation)",
    "bare_scipy": "bare numpy/scipy process (imports)",
}


def results_md_section(res, machine_line=None) -> list[str]:
    """The RESULTS.md section of ``commands.json``."""
    med = res["median_s"]
    scipy_warm = med.get("scipy", {}).get("warm")
    where = machine_line(res["machine"]) if machine_line else res["machine"].get("date", "?")
    lines = ["## Commands as a user runs them (`python benchmarks/bench_commands.py`)", "",
             f"Measured {where}. Whole processes, bundled three-run experiment "
             f"({res['experiment']}, E = {res['young_modulus_Pa']:g} Pa), medians of "
             f"{res['repeats']} interleaved repeats ({res.get('fit_repeats', res['repeats'])} "
             "for fit-modulus); cold = empty `EHDJAX_CACHE_DIR`, warm = "
             "a second process on the cache the first left.", "",
             "| command | cold s | warm s | warm / numpy-scipy script |", "|---|---|---|---|"]
    for name, label in _LABELS.items():
        if name in res.get("skipped", {}):
            lines.append(f"| {label} | skipped: {res['skipped'][name]} | | |")
            continue
        if name not in med:
            continue
        cold, warm = med[name].get("cold"), med[name].get("warm")
        ratio = f"{warm / scipy_warm:.2f}" if (warm and scipy_warm) else ""
        lines.append(f"| {label} | {cold:.2f} | {warm:.2f} | {ratio} |")
    floor_j = med.get("bare_jax", {}).get("warm")
    floor_s = med.get("bare_scipy", {}).get("warm")
    sim = med.get("simulate_no_plots", {}).get("warm")
    if sim and scipy_warm and floor_j and floor_s:
        lines += ["", f"Above its own floor (a bare process of the same libraries), warm "
                      f"`ehdjax simulate --no-plots` takes {sim - floor_j:.2f} s and the "
                      f"numpy/scipy script {scipy_warm - floor_s:.2f} s; of the "
                      f"{sim - scipy_warm:.2f} s between the whole processes, "
                      f"{floor_j - floor_s:.2f} s is starting JAX ({floor_j:.2f} s) instead "
                      f"of numpy and scipy ({floor_s:.2f} s)."]
    if res.get("code", {}).get("git_dirty_fitting"):
        lines += ["", "The fit-modulus rows were measured on uncommitted work in `fitting/`."]
    diff = res.get("max_h_difference_ehdjax_scipy_nm")
    if diff is not None:
        lines += ["", f"The ehdjax and numpy/scipy outputs differ by at most {diff:.2g} nm "
                      "at every measured point of the three runs (the same grid, both at ~1e-3 nm "
                      "time-integration error)."]
    lines.append("")
    return lines


if __name__ == "__main__":
    sys.exit(main())
