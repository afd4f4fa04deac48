"""Forward-solve benchmark: ehdjax (JAX/diffrax) against scipy's solve_ivp, same ODE.

Scene: ``ehdjax.paper_scene()`` (thick film, elastic half-space E = 1.08 MPa, nu = 0.5,
V = 137 nm/s, h00 = 2.5 um), 0..60 s saved every 0.5 s, grid ``ehdjax.make_grid(n=201)``
(matched far field). Both solvers integrate the same discretised ODE (see
``baseline_scipy.py``), so the error measured here is the time-integration error only:

    err = max over the save times of |h(0, t) - h_ref(0, t)|   (nm)

with h_ref from ehdjax at rtol = atol = 1e-10 (Rodas5P), itself checked against scipy at
tight tolerance. Times are wall-clock seconds of one full solve (median of repeats, after
a first call that for ehdjax includes the JIT compile and is reported apart). ehdjax's
Rodas5P runs with its stages unrolled (rows ``rodas5p``) and as a loop (``rodas5p-loop``,
the default ``SolverOptions``). Like ehdjax's commands, the script runs XLA's CPU runtime
on one thread (``PJRT_NPROC=1``) and OpenBLAS on one thread; the full run also times the
fastest ehdjax configuration in fresh processes with XLA's default thread pool (the
``threads`` record).

Run from the repository root::

    python benchmarks/bench_forward.py            # full (a few minutes on 2 cores)
    python benchmarks/bench_forward.py --quick    # short check (about a minute)

Writes ``benchmarks/results/forward.json`` and ``forward.png`` (``forward_quick.*`` with
``--quick``).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import sys
import time
import warnings

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, _HERE)
import _common  # noqa: E402

_common.prepare()  # before JAX starts: threads, float64, Agg, this checkout first

import jax  # noqa: E402
import numpy as np  # noqa: E402

import baseline_scipy  # noqa: E402
import ehdjax  # noqa: E402

# The small-strain warning fires on the paper scene after ~40 s; not what is measured here.
warnings.simplefilter("ignore", ehdjax.ValidityWarning)

TARGET_NM = 0.1
N_NODES = 201
T_END_S = 60.0
DT_SAVE_S = 0.5


def machine_info() -> dict:
    """Where and when the benchmark ran."""
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        if names:
            cpu = f"{cpu} ({names[0]})" if cpu else names[0]
    except OSError:
        pass
    import diffrax
    import scipy

    return dict(
        date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        processor=cpu, machine=platform.machine(), platform=platform.platform(),
        cpu_count=os.cpu_count(), python=platform.python_version(),
        jax=jax.__version__, jax_backend=jax.default_backend(), diffrax=diffrax.__version__,
        numpy=np.__version__, scipy=scipy.__version__,
        openblas_num_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
        pjrt_nproc=os.environ.get("PJRT_NPROC"),
        load_average_at_start=os.getloadavg(),
    )


def alternate(fn_a, fn_b, pairs):
    """Time ``fn_a`` and ``fn_b`` alternately ``pairs`` times, so that load from other
    processes hits both alike: (seconds of a, seconds of b)."""
    times_a, times_b = [], []
    for _ in range(pairs):
        for fn, times in ((fn_a, times_a), (fn_b, times_b)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return times_a, times_b


def timed(fn, repeats):
    """(first-call seconds, list of repeat seconds, last result)."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return first, times, out


def run_ehdjax(scene, ts, grid, options):
    sol = ehdjax.simulate(scene, ts, grid, options)
    return jax.block_until_ready(sol)


def ehdjax_row(scene, ts, grid, options, ref, repeats):
    """Time one ehdjax configuration; error in nm against ``ref`` (m)."""
    first, times, sol = timed(lambda: run_ehdjax(scene, ts, grid, options), repeats)
    hc = np.asarray(sol.h_center)
    err = float(np.max(np.abs(hc - ref)) * 1e9) if sol.finished else float("nan")
    loop = options.method == "rodas5p" and not options.unroll_stages
    return dict(
        solver="ehdjax", method=options.method + ("-loop" if loop else ""),
        unroll_stages=options.unroll_stages, rtol=options.rtol, atol=options.atol,
        default=(options == ehdjax.SolverOptions()),
        first_call_s=first, median_s=statistics.median(times), min_s=min(times),
        times_s=times, err_nm=err, steps=int(sol.num_steps),
        accepted=int(sol.num_accepted), rejected=int(sol.num_rejected),
        status=sol.message,
    )


def scipy_row(ts, method, rtol, atol, ref, repeats):
    """Time one solve_ivp configuration; error in nm against ``ref`` (m)."""
    def run():
        return baseline_scipy.solve_fields(n=N_NODES, rtol=rtol, atol=atol, method=method,
                                           ts=ts)

    first, times, (h, _, info) = timed(run, repeats)
    err = float(np.max(np.abs(h[:, 0] - ref)) * 1e9)
    return dict(
        solver="scipy", method=method, rtol=rtol, atol=atol, default=False,
        first_call_s=first, median_s=statistics.median(times), min_s=min(times),
        times_s=times, err_nm=err, steps=info["nsteps"], accepted=info["nsteps"],
        rejected=None, nfev=info["nfev"], njev=info["njev"], nlu=info["nlu"],
        status=info["message"],
    )


_THREADS_CHILD = r"""
import json, os, statistics, sys, time, warnings
sys.path.insert(0, sys.argv[1])
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import ehdjax
warnings.simplefilter("ignore", ehdjax.ValidityWarning)
scene, grid = ehdjax.paper_scene(), ehdjax.make_grid(n=int(sys.argv[2]))
ts = np.arange(0.0, float(sys.argv[3]) + 1e-9, float(sys.argv[4]))
opts = ehdjax.SolverOptions(rtol=float(sys.argv[5]), atol=float(sys.argv[6]),
                            unroll_stages=sys.argv[8] == "1")
jax.block_until_ready(ehdjax.simulate(scene, ts, grid, opts))
times = []
for _ in range(int(sys.argv[7])):
    t0 = time.perf_counter()
    jax.block_until_ready(ehdjax.simulate(scene, ts, grid, opts))
    times.append(time.perf_counter() - t0)
print(json.dumps(dict(median_s=statistics.median(times), threads=os.environ.get("PJRT_NPROC"))))
"""


def thread_comparison(rtol, atol, unroll, repeats, rounds=3):
    """One solve in fresh processes with XLA's CPU thread pool at one thread
    (``PJRT_NPROC=1``, what ehdjax's commands set) and at its default (one per core),
    alternately; the median of each process's median."""
    import subprocess

    root = os.path.dirname(_HERE)
    out = {"1": [], "default": []}
    for _ in range(rounds):
        for key in out:
            env = dict(os.environ)
            env.pop("PJRT_NPROC", None)
            if key == "1":
                env["PJRT_NPROC"] = "1"
            args = [sys.executable, "-c", _THREADS_CHILD, root, str(N_NODES), str(T_END_S),
                    str(DT_SAVE_S), str(rtol), str(atol), str(max(repeats, 5)),
                    "1" if unroll else "0"]
            done = subprocess.run(args, env=env, capture_output=True, text=True, check=True)
            out[key].append(json.loads(done.stdout.strip().splitlines()[-1])["median_s"])
    return dict(rtol=rtol, atol=atol, unroll_stages=unroll, rounds=rounds,
                one_thread_s=out["1"],
                default_threads_s=out["default"],
                one_thread_median_s=statistics.median(out["1"]),
                default_threads_median_s=statistics.median(out["default"]),
                cpu_count=os.cpu_count())


def fastest(rows, solver):
    ok = [r for r in rows if r["solver"] == solver and r["err_nm"] <= TARGET_NM]
    return min(ok, key=lambda r: r["median_s"]) if ok else None


def label(row):
    if row is None:
        return "none reached the target"
    return f"{row['solver']} {row['method']} rtol={row['rtol']:.0e} atol={row['atol']:.0e}"


def print_row(r):
    extra = (f"rej {r['rejected']:>4}" if r["solver"] == "ehdjax"
             else f"nlu {r['nlu']:>4} njev {r['njev']:>3}")
    print(f"{r['solver']:<7}{r['method']:<13}{r['rtol']:>8.0e}{r['atol']:>8.0e}"
          f"{r['first_call_s']:>9.3f}{r['median_s']:>9.4f}{r['min_s']:>9.4f}"
          f"{r['err_nm']:>11.2e}{r['steps']:>7}  {extra}{'  (default)' if r['default'] else ''}",
          flush=True)


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    series = {}
    for r in rows:
        if r["solver"] == "ehdjax":
            key = f"ehdjax {r['method']} (atol = rtol)"
        else:
            key = f"scipy {r['method']} (atol = {r['atol'] / r['rtol']:g} rtol)"
        series.setdefault(key, []).append(r)
    markers = iter("os^vDP<>X")
    for key, rs in series.items():
        rs = sorted(rs, key=lambda r: r["rtol"])
        x = [r["median_s"] for r in rs]
        y = [max(r["err_nm"], 1e-7) for r in rs]
        ax.plot(x, y, marker=next(markers), label=key)
        _common.annotate_tolerances(ax, rs, x, y, fontsize=6)
    for r in rows:
        if r["default"]:
            ax.plot(r["median_s"], max(r["err_nm"], 1e-7), "k*", ms=16, mfc="none",
                    label="ehdjax SolverOptions() default")
    ax.axhline(TARGET_NM, color="gray", ls="--", label=f"target {TARGET_NM} nm")
    ax.set_xscale("log")
    ax.set_xlabel("run time per solve (s, median; compile excluded)")
    ax.set_ylabel("max_t |h(0,t) - h_ref(0,t)| (nm)")
    ax.set_title(f"Paper scene, N = {N_NODES}, 0-{T_END_S:g} s: error vs run time")
    _common.save_log_plot(fig, ax, path, dpi=130, legend_size=7)


def main(argv=None):
    ap = _common.timing_parser(
        __doc__, quick_help="few configurations, 2 repeats",
        repeats_help="timed repeats per configuration (default 7; 2 with --quick)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 7)
    stem = "forward_quick" if args.quick else "forward"

    info = machine_info()
    print("machine:", json.dumps(info, indent=1), flush=True)

    scene = ehdjax.paper_scene()
    ts = np.arange(0.0, T_END_S + 1e-9, DT_SAVE_S)
    grid = ehdjax.make_grid(n=N_NODES)

    # 1. Reference and cross-validation.
    ref_opts = ehdjax.SolverOptions(rtol=1e-10, atol=1e-10, method="rodas5p", max_steps=100_000)
    t0 = time.perf_counter()
    ref_sol = run_ehdjax(scene, ts, grid, ref_opts)
    ref_time = time.perf_counter() - t0
    if not ref_sol.finished:
        raise RuntimeError(f"reference run did not finish: {ref_sol.message}")
    ref = np.asarray(ref_sol.h_center)
    print(f"\nreference: ehdjax rodas5p rtol=atol=1e-10, {int(ref_sol.num_steps)} steps, "
          f"{ref_time:.1f} s incl. compile; h(0, {T_END_S:g} s) = {ref[-1] * 1e9:.4f} nm")
    validation = []
    for method in ("BDF", "Radau"):
        t0 = time.perf_counter()
        h, force, vinfo = baseline_scipy.solve_fields(n=N_NODES, rtol=1e-10, atol=1e-10,
                                                      method=method, ts=ts)
        f_ref = np.asarray(ref_sol.force)
        v = dict(method=method, rtol=1e-10, atol=1e-10, time_s=time.perf_counter() - t0,
                 max_diff_h0_nm=float(np.max(np.abs(h[:, 0] - ref)) * 1e9),
                 max_diff_h_all_nodes_nm=float(np.max(np.abs(h - np.asarray(ref_sol.h))) * 1e9),
                 max_rel_diff_force=float(np.max(np.abs(force - f_ref)) / np.max(np.abs(f_ref))),
                 steps=vinfo["nsteps"])
        validation.append(v)
        print(f"validation: scipy {method} rtol=atol=1e-10 vs reference: max |dh(0,t)| = "
              f"{v['max_diff_h0_nm']:.2e} nm, all nodes {v['max_diff_h_all_nodes_nm']:.2e} nm, "
              f"force rel. {v['max_rel_diff_force']:.1e}", flush=True)

    # 2. Tolerance sweeps.
    # (method, tolerance, unroll_stages); "rodas5p-loop" rows: the stages as a loop.
    if args.quick:
        ehd_cfgs = [("rodas5p", 1e-4, True), ("rodas5p", 1e-4, False), ("rodas5p", 1e-5, True),
                    ("kvaerno3", 1e-3, False)]
        sp_cfgs = [("BDF", 1e-5, 1.0), ("BDF", 1e-6, 1.0), ("Radau", 1e-5, 1.0)]
    else:
        # 1e-3 extends the brief's 1e-4..1e-7: ehdjax's error is far below its tolerance,
        # so without it the fastest ehdjax run that meets the target is not bracketed.
        ehd_cfgs = ([("rodas5p", tol, True) for tol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)]
                    + [("rodas5p", tol, False) for tol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)]
                    + [(m, tol, False) for m in ("kvaerno3", "kvaerno5")
                       for tol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)])
        sp_cfgs = [(m, tol, fac) for m in ("BDF", "Radau")
                   for tol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8) for fac in (1.0, 1e-3)]
    print(f"\n{repeats} timed repeats per configuration; times in s; err in nm")
    print(f"{'solver':<7}{'method':<13}{'rtol':>8}{'atol':>8}{'first':>9}{'median':>9}"
          f"{'min':>9}{'err_nm':>11}{'steps':>7}")
    rows = []
    for method, tol, unroll in ehd_cfgs:
        opts = ehdjax.SolverOptions(rtol=tol, atol=tol, method=method, unroll_stages=unroll)
        rows.append(ehdjax_row(scene, ts, grid, opts, ref, repeats))
        print_row(rows[-1])
    for method, tol, fac in sp_cfgs:
        rows.append(scipy_row(ts, method, tol, tol * fac, ref, repeats))
        print_row(rows[-1])

    # 3. Headline.
    best_e, best_s = fastest(rows, "ehdjax"), fastest(rows, "scipy")
    print(f"\nfastest to reach {TARGET_NM} nm (same process, same grid):")
    for b in (best_e, best_s):
        print(f"  {label(b)}" + (f": {b['median_s']:.4f} s, err {b['err_nm']:.3f} nm"
                                 if b else ""))
    headline = dict(ehdjax=best_e, scipy=best_s, ratio_ehdjax_over_scipy=None)
    if best_e and best_s:
        # Re-time the two winners alternately, so that load from other processes hits both.
        opts = ehdjax.SolverOptions(rtol=best_e["rtol"], atol=best_e["atol"],
                                    method=best_e["method"].removesuffix("-loop"),
                                    unroll_stages=best_e["unroll_stages"])
        te, tsp = alternate(
            lambda: run_ehdjax(scene, ts, grid, opts),
            lambda: baseline_scipy.solve_fields(n=N_NODES, rtol=best_s["rtol"],
                                                atol=best_s["atol"], method=best_s["method"],
                                                ts=ts),
            2 * repeats)
        ratio = statistics.median(te) / statistics.median(tsp)
        headline.update(interleaved_ehdjax_s=te, interleaved_scipy_s=tsp,
                        ratio_ehdjax_over_scipy=ratio,
                        ratio_of_minima=min(te) / min(tsp))
        print(f"  interleaved re-timing ({2 * repeats} pairs): ehdjax median "
              f"{statistics.median(te):.4f} s (min {min(te):.4f}), scipy median "
              f"{statistics.median(tsp):.4f} s (min {min(tsp):.4f})")
        print(f"  time ratio ehdjax / scipy = {ratio:.2f} (ratio of minima "
              f"{min(te) / min(tsp):.2f}): "
              f"{'ehdjax faster' if ratio < 1 else 'scipy faster'} by {max(ratio, 1 / ratio):.1f}x")

    # 3b. XLA's CPU thread pool: one thread against one per core, fresh processes.
    threads = None
    if best_e and not args.quick:
        threads = thread_comparison(best_e["rtol"], best_e["atol"], best_e["unroll_stages"],
                                    repeats)
        print(f"  one XLA CPU thread (PJRT_NPROC=1): {threads['one_thread_median_s']:.4f} s; "
              f"XLA's default ({os.cpu_count()} threads): "
              f"{threads['default_threads_median_s']:.4f} s")

    # 4. Kelvin-Voigt scene, default options, for information.
    kv_scene = ehdjax.paper_scene(
        solid=ehdjax.KelvinVoigt(ehdjax.HalfSpace(1.08e6, 0.5), 1.5e5))
    kv_opts = ehdjax.SolverOptions()
    first, times, kv_sol = timed(lambda: run_ehdjax(kv_scene, ts, grid, kv_opts),
                                 max(2, repeats // 2))
    kv = dict(solid="KelvinVoigt(HalfSpace(1.08e6, 0.5), 1.5e5)", method=kv_opts.method,
              rtol=kv_opts.rtol, atol=kv_opts.atol, first_call_s=first,
              median_s=statistics.median(times), times_s=times, steps=int(kv_sol.num_steps),
              rejected=int(kv_sol.num_rejected), status=kv_sol.message,
              h0_end_nm=float(np.asarray(kv_sol.h_center)[-1] * 1e9))
    print(f"\nKelvin-Voigt scene (ehdjax defaults, N = {N_NODES}): first call {first:.2f} s, "
          f"median {kv['median_s']:.3f} s, {kv['steps']} steps ({kv['rejected']} rejected), "
          f"{kv['status']}; h(0, {T_END_S:g} s) = {kv['h0_end_nm']:.3f} nm")

    # 5. Outputs.
    os.makedirs(args.out, exist_ok=True)
    info["load_average_at_end"] = os.getloadavg()
    print(f"load average at start {info['load_average_at_start']}, at end "
          f"{info['load_average_at_end']} (other processes on the machine skew timings)")
    result = dict(
        machine=info, quick=args.quick, repeats=repeats,
        scene=dict(name="ehdjax.paper_scene()", velocity_m_s=137e-9, young_modulus_pa=1.08e6,
                   poisson_ratio=0.5, t_end_s=T_END_S, dt_save_s=DT_SAVE_S,
                   grid=f"ehdjax.make_grid(n={N_NODES})"),
        error_definition="max over save times of |h(0,t) - h_ref(0,t)| in nm",
        reference=dict(method="rodas5p", rtol=1e-10, atol=1e-10, steps=int(ref_sol.num_steps),
                       time_incl_compile_s=ref_time, h0_end_nm=float(ref[-1] * 1e9)),
        validation=validation, target_nm=TARGET_NM, rows=rows,
        headline=headline, threads=threads,
        kelvin_voigt=kv,
    )
    json_path = os.path.join(args.out, f"{stem}.json")
    with open(json_path, "w") as f:
        json.dump(result, f, indent=1)
    png_path = os.path.join(args.out, f"{stem}.png")
    plot(rows, png_path)
    print(f"\nwrote {json_path} and {png_path}")


if __name__ == "__main__":
    main()
