"""Regenerate every benchmark figure and table, then ``benchmarks/RESULTS.md``.

    python benchmarks/run_all.py            # everything: about 40 minutes on 2 cores
    python benchmarks/run_all.py --quick    # the scripts' short versions where they have one
    python benchmarks/run_all.py --only pareto,fit
    python benchmarks/run_all.py --results-only   # rewrite RESULTS.md from the JSON files

Runs each script below in its own process, one after another (they time things: never
two at once), stops at the first that fails, and writes ``benchmarks/RESULTS.md`` from
``benchmarks/results/*.json`` with the machine and date each number came from.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
_ROOT = os.path.dirname(_HERE)
_RESULTS = os.path.join(_HERE, "results")

# name -> (script, full arguments, quick arguments); in the order they run.
SCRIPTS = {
    "forward": ("bench_forward.py", [], ["--quick"]),
    "pareto": ("pareto.py", [], ["--quick"]),
    "fit": ("bench_fit.py", [], []),
    "sweep": ("bench_sweep.py", [], ["--quick"]),
    "startup": ("bench_startup.py", [], ["--repeats", "1"]),
    "commands": ("bench_commands.py", [], ["--repeats", "1"]),
    "stress": ("stress.py", [], []),
    "paper_figures": ("paper_figures.py", [], []),
    "thin_film": ("thin_film.py", [], ["--quick"]),
    "layer_fit_bias": ("layer_fit_bias.py", [], []),
    "response": ("bench_response.py", [], []),
    "baseline": ("bench_baseline.py", ["--fits", "2"], ["--fits", "0"]),
    "map": ("bench_map.py", [], ["--loop", "2"]),
}


def run_scripts(names, quick) -> None:
    env = dict(os.environ, OPENBLAS_NUM_THREADS=os.environ.get("OPENBLAS_NUM_THREADS", "1"),
               PJRT_NPROC=os.environ.get("PJRT_NPROC", "1"))
    for name in names:
        script, full, short = SCRIPTS[name]
        cmd = [sys.executable, os.path.join(_HERE, script)] + (short if quick else full)
        print(f"\n=== {name}: {' '.join(cmd[1:])}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        done = subprocess.run(cmd, cwd=_ROOT, env=env)
        print(f"=== {name}: exit {done.returncode} after {time.perf_counter() - t0:.0f} s",
              file=sys.stderr, flush=True)
        if done.returncode != 0:
            raise SystemExit(f"run_all: {script} failed (exit {done.returncode})")


def _load(stem):
    path = os.path.join(_RESULTS, f"{stem}.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def _machine_line(m):
    """One line from ``bench_forward.machine_info()`` as the scripts record it."""
    if not m:
        return "machine not recorded"
    return (f"{m.get('date', '?')}, {m.get('processor', '?')}, {m.get('cpu_count', '?')} "
            f"cores, jax {m.get('jax', '?')}, load average at start "
            f"{', '.join(f'{x:.1f}' for x in m.get('load_average_at_start', []))}")


def write_results_md() -> str:
    lines = ["# Benchmark results", "",
             "Written by `python benchmarks/run_all.py` (`--results-only` rewrites this file "
             "from `benchmarks/results/*.json`). Every number below is from the JSON file "
             "named with it; each section says the machine and date it was measured on and "
             "the command that reproduces it. Times are medians of repeats within one run "
             "of one script; ratios compare things measured side by side in that run.", ""]

    fwd = _load("forward")
    if fwd:
        h = fwd["headline"]
        lines += ["## Forward solve against scipy (`python benchmarks/bench_forward.py`)", "",
                  f"Measured {_machine_line(fwd['machine'])}. Paper scene, N = 201, 0-60 s saved "
                  "every 0.5 s; error = max over t of |h(0,t) - h_ref(0,t)| (time integration "
                  "only: both solve the same discretisation).", "",
                  "| solver | settings | median s | error nm |", "|---|---|---|---|"]
        default = [r for r in fwd["rows"] if r.get("default")]
        for r in [h.get("ehdjax"), h.get("scipy")] + default[:1]:
            if r:
                extra = ", stages unrolled" if r.get("unroll_stages") else ""
                extra += " (the default options)" if r.get("default") else ""
                lines.append(f"| {r['solver']} {r['method']} | rtol {r['rtol']:.0e} atol "
                             f"{r['atol']:.0e}{extra} | {r['median_s']:.4f} | "
                             f"{r['err_nm']:.3g} |")
        if h.get("ratio_ehdjax_over_scipy"):
            lines += ["", f"Fastest runs reaching 0.1 nm, re-timed interleaved: ehdjax / scipy BDF "
                          f"= **{h['ratio_ehdjax_over_scipy']:.2f}** (target <= 0.5)."]
        th = fwd.get("threads")
        if th:
            lines += ["", f"The fastest ehdjax run in fresh processes: "
                          f"{th['one_thread_median_s']:.4f} s with XLA's CPU runtime on one "
                          f"thread (`PJRT_NPROC=1`, as the commands set it), "
                          f"{th['default_threads_median_s']:.4f} s with its default pool "
                          f"({th['cpu_count']} threads)."]
        kv = fwd.get("kelvin_voigt")
        if kv:
            lines += ["", f"Kelvin-Voigt scene, default options: {kv['median_s']:.3f} s, "
                          f"{kv['steps']} steps."]
        lines.append("")

    par = _load("pareto")
    if par:
        lines += ["## Error against run time (`python benchmarks/pareto.py`)", "",
                  f"Measured {_machine_line(par['machine'])}. Error against a Richardson-"
                  "extrapolated reference (N = 401/801, tolerance 1e-10): grid plus "
                  "time-stepping error. Figure: `results/pareto.png`.", "",
                  "Fastest configuration reaching 0.1 nm:", "",
                  "| solid | solver | N | tol | median s | error nm |", "|---|---|---|---|---|---|"]
        for key, r in par["headline"].items():
            if isinstance(r, dict) and "/" in key:
                kind, solver = key.split("/")
                lines.append(f"| {kind} | {solver} {r['method']} | {r['n']} | {r['rtol']:.0e} | "
                             f"{r['median_s']:.4f} | {r['err_nm']:.3f} |")
        ratio = par["headline"].get("elastic ratio ehdjax/scipy")
        if ratio:
            lines += ["", f"Elastic film, ehdjax / scipy at 0.1 nm (grid and tolerance both free): "
                          f"**{ratio:.2f}** from the sweep's medians"]
            inter = par["headline"].get("elastic interleaved")
            if inter:
                lines[-1] += (f"; the two re-timed alternately ({inter['pairs']} pairs): "
                              f"{inter['ehdjax_median_s']:.4f} s against "
                              f"{inter['scipy_median_s']:.4f} s, **{inter['ratio']:.2f}**")
            lines[-1] += "."
        d = par["default"]
        lines += ["", f"Default (N = {d['n']}, tolerance {d['rtol']:g}):", "",
                  "| solid | median s | error nm | force rel. error | steps |", "|---|---|---|---|---|"]
        for r in par["rows"]:
            if r["solver"] == "ehdjax" and r["n"] == d["n"] and r["rtol"] == d["rtol"]:
                lines.append(f"| {r['solid']} | {r['median_s']:.4f} | {r['err_nm']:.3f} | "
                             f"{r['force_rel_err']:.1e} | {r['steps']} |")
        g = par["gradient"]
        lines += ["", f"Gradient of a profile loss with respect to (log E, log eta_s), "
                      f"Kelvin-Voigt, N = {g['n']} (reference at 1e-10 agrees with central "
                      f"differences to {g['finite_difference_rel_diff']:.1e}):", "",
                  "| tol | forward s | jacfwd s (x forward) | rel. error | grad s (x forward) | rel. error |",
                  "|---|---|---|---|---|---|"]
        for r in g["rows"]:
            f, b = r["forward_mode"], r["reverse_mode"]
            lines.append(f"| {r['rtol']:.0e} | {r['forward_median_s']:.4f} | {f['median_s']:.4f} "
                         f"({f['cost_over_forward']:.2f}x) | {f['rel_err']:.1e} | "
                         f"{b['median_s']:.4f} ({b['cost_over_forward']:.2f}x) | {b['rel_err']:.1e} |")
        lines.append("")

    fit = _load("fit")
    if fit:
        t = fit["timings"]
        cold, warm = t["fit_modulus_cold_split_s"], t["fit_modulus_warm_split_s"]

        def split(d):
            keys = ("start_scan", "elastic_fit", "kelvin_voigt_fit", "numerical_check")
            return ", ".join(f"{k.replace('_', ' ')} {d[k]:.1f} s" for k in keys if k in d)

        shift = fit["numerical_shift"]
        lines += ["## Fit (`python benchmarks/bench_fit.py`)", "",
                  f"Measured {_machine_line(fit['machine'])}. {fit['n_points']} points in three "
                  "runs of a Kelvin-Voigt film (E = 1.08 MPa, eta_s = 1.5e5 Pa s, 1 nm noise), "
                  "made at converged resolution independent of the fit (501 and 1001 nodes, "
                  "extrapolated); the whole `fit-modulus` process with its defaults, numerical "
                  "check included, against the plain numpy/scipy script that simulates the "
                  f"same three runs once (`simulate_scipy.py`, N = 241, BDF); medians of "
                  f"{fit['repeats']} interleaved repeats.", "",
                  "| | s |", "|---|---|",
                  f"| `fit-modulus` cold (empty cache) | {t['fit_modulus_cold_s']:.1f} |",
                  f"| `fit-modulus` warm | {t['fit_modulus_warm_s']:.1f} |",
                  f"| `fit-modulus --no-plots` warm | {t['fit_modulus_warm_no_plots_s']:.1f} |",
                  f"| numpy/scipy simulation of the three runs | "
                  f"{t['numpy_scipy_three_runs_s']:.2f} |", "",
                  f"- warm / numpy-scipy = **{t['warm_over_scipy']:.1f}x** (target <= 10x).",
                  f"- split of the fit (inside the process), cold: {split(cold)}; warm: "
                  f"{split(warm)} (the numerical check is part of both fits' times); "
                  f"{warm.get('evaluations')} evaluations, median "
                  f"{warm.get('evaluation_median_s', 0):.2f} s.",
                  f"- model {fit['model']} (likelihood-ratio p = "
                  f"{fit['likelihood_ratio_p_value']:.2g}), grid N = {fit['grid_n']}: "
                  f"E = {fit['E_Pa']:.6g} +- {fit['E_Pa_stderr']:.3g} Pa "
                  f"({fit['E_error_in_stderr']:+.2f} standard errors from the truth), eta_s = "
                  f"{fit['eta_s_Pa_s']:.6g} +- {fit['eta_s_Pa_s_stderr']:.3g} Pa s "
                  f"({fit['eta_s_error_in_stderr']:+.2f}); residual rms "
                  f"{fit['residual_rms_nm']:.3f} nm against {fit['noise_model_free_nm']:.3f} nm "
                  "estimated without the model.",
                  f"- the numerical check corrected E by {shift['E_Pa']:+.4g} Pa "
                  f"({shift['E_Pa'] / fit['E_Pa_stderr']:+.1f} standard errors) and eta_s by "
                  f"{shift['eta_s_Pa_s']:+.4g} Pa s; the correction's estimated error: "
                  f"{abs(fit['numerical_error']['E_Pa']):.2g} Pa and "
                  f"{abs(fit['numerical_error']['eta_s_Pa_s']):.2g} Pa s.", ""]

    resp = _load("response")
    if resp:
        m, first = resp["median_s"], resp["first_call_s"]
        lines += ["## Dynamic response (`python benchmarks/bench_response.py`)", "",
                  f"Measured {resp['date']} ({resp['machine']}, commit {resp['commit']}): "
                  f"G*(D) at {resp['points']} (frequency, gap) points on the response grid "
                  f"(N = {resp['grid_n_response']}), medians of {resp['repeats']} warm calls, "
                  "beside the time-domain route it replaces (one oscillation solved to steady "
                  f"state at one point, N = {resp['grid_n_time_domain']}).", "",
                  "| route | warm s | first call s |", "|---|---|---|",
                  f"| `ehdjax.response` (one eigen-decomposition, then O(N) per point) | "
                  f"{m['spectral']:.4f} | {first['spectral']:.2f} |",
                  f"| jitted `response_model` (inside a fit) | {m['model']:.5f} | "
                  f"{first['model']:.2f} |",
                  f"| `method=\"solve\"` (one complex LU per point) | {m['solve']:.2f} | "
                  f"{first['solve']:.2f} |",
                  f"| time domain, one point, 4 periods | {m['time_domain']:.3f} | "
                  f"{first['time_domain']:.2f} |", "",
                  f"- the routes agree: spectral against direct solves to "
                  f"{resp['spectral_vs_solve_max_rel']:.1e}, the time domain against the "
                  f"linear response to {resp['time_domain_vs_linear_rel']:.1e} of |G*|; "
                  f"{resp['steps_per_period_periodic']:.0f} steps per period in the time "
                  "domain once periodic.", ""]

    sw = _load("sweep")
    if sw:
        lines += ["## Sweeps (`python benchmarks/bench_sweep.py`)", "",
                  f"Measured {_machine_line(sw['machine'])}. Paper scene, 0-60 s, velocities "
                  "50-400 nm/s; time relative to one solve at 137 nm/s on the same grid.", "",
                  "| N | lanes | mode | median s | x one solve |", "|---|---|---|---|---|"]
        for r in sw["rows"]:
            lines.append(f"| {r['n']} | {r['lanes']} | {r['mode']} | {r['median_s']:.3f} | "
                         f"{r['ratio_to_one_solve']:.1f} |")
        shard = sw.get("sharded_2_cpu_devices") or []
        for r in (shard if isinstance(shard, list) else []):
            lines.append(f"| {r['n']} | {r['lanes']} | {r['mode']} (2 CPU devices, own one "
                         f"solve) | {r['median_s']:.3f} | {r['ratio_to_one_solve']:.2f} |")
        lines += ["", "Target: 16 lanes at most 8x one solve.", ""]

    st = _load("startup")
    if st:
        lines += ["## Start-up (`python benchmarks/bench_startup.py`)", "",
                  f"Measured {_machine_line(st['machine'])}. Fresh processes, paper scene, "
                  "default grid and options.", "",
                  f"- cold (empty compilation cache): {st['cold']['before_first_step_s']:.2f} s "
                  "before the first step (target < 10 s)",
                  f"- second process (warm persistent cache): "
                  f"{st['warm_cache']['before_first_step_s']:.2f} s before the first step "
                  f"(target < 2 s); importing JAX and ehdjax takes another "
                  f"{st['warm_cache']['import_s']:.2f} s", ""]

    cm = _load("commands")
    if cm:
        sys.path.insert(0, _HERE)
        from bench_commands import results_md_section

        lines += results_md_section(cm, _machine_line)

    bl = _load("baseline")
    if bl and bl.get("fit_s"):
        free, known = bl["results"]["free"], bl["results"]["known"]
        lines += ["## A free AFM baseline (`python benchmarks/bench_baseline.py --fits 2`)", "",
                  f"Measured on {bl.get('machine', '?')}. The `afm_trigger` instrument curve "
                  "(a Kelvin-Voigt film, offset, virtual deflection and drag in the record, "
                  "50 pN of seeded noise), fitted with `fitting.fit` defaults, once with the "
                  "three baseline terms free (variable projection) and once with all three "
                  "fixed at their true values; interleaved, warm, medians:", "",
                  "| | baseline free | baseline known | free / known |", "|---|---|---|---|",
                  f"| one Jacobian evaluation (81 nodes) | {bl['evaluation_s']['free']:.4f} s | "
                  f"{bl['evaluation_s']['known']:.4f} s | "
                  f"{bl['ratio_free_over_known']['evaluation_s']:.2f} |",
                  f"| the whole fit | {bl['fit_s']['free']:.2f} s | {bl['fit_s']['known']:.2f} s "
                  f"| {bl['ratio_free_over_known']['fit_s']:.2f} |",
                  f"| E (Pa) | {free['E_Pa']:.0f} +- {free['E_Pa_stderr']:.0f} | "
                  f"{known['E_Pa']:.0f} +- {known['E_Pa_stderr']:.0f} | |", "",
                  "The projection is one product with a fixed (Q, 3) matrix per run and "
                  "evaluation, so a free baseline costs what the noise of the measurement "
                  "does (the bound asked for: 1.3x). The first (cold) fit of each is not "
                  "comparable: the free one ran first and built the programs both use "
                  f"({bl['cold_s']['fit_free']:.0f} s against "
                  f"{bl['cold_s']['fit_known']:.0f} s).", ""]

    mp = _load("map")
    if mp:
        sys.path.insert(0, _HERE)
        from bench_map import results_md_section

        lines += results_md_section(mp)

    lines += ["## Other results", "",
              "- `benchmarks/STRESS.md`: extreme scenes (`python benchmarks/stress.py`).",
              "- `docs/figures/`: the paper's figures (`python benchmarks/paper_figures.py`), the "
              "thin film (`python benchmarks/thin_film.py`).",
              "- `results/layer_fit_bias.json`: half-space fit of bonded-layer data "
              "(`python benchmarks/layer_fit_bias.py`).", "",
              f"_File written {datetime.date.today().isoformat()}._", ""]
    text = "\n".join(lines)
    with open(os.path.join(_HERE, "RESULTS.md"), "w") as f:
        f.write(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="the scripts' short versions")
    ap.add_argument("--only", default=None,
                    help=f"comma-separated subset of: {', '.join(SCRIPTS)}")
    ap.add_argument("--results-only", action="store_true",
                    help="only rewrite RESULTS.md from the JSON files")
    args = ap.parse_args(argv)
    names = list(SCRIPTS)
    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = [n for n in names if n not in SCRIPTS]
        if unknown:
            ap.error(f"--only: unknown benchmark(s) {', '.join(unknown)}; "
                     f"choose from {', '.join(SCRIPTS)}")
    if not args.results_only:
        run_scripts(names, args.quick)
    write_results_md()
    print(f"wrote {os.path.join(_HERE, 'RESULTS.md')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
