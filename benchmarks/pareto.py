"""Error against run time: grid size x tolerance, elastic and Kelvin-Voigt, and gradients.

    python benchmarks/pareto.py            # full: about 10 minutes on 2 cores
    python benchmarks/pareto.py --quick    # fewer points, about 3 minutes

Scene: ``ehdjax.paper_scene()`` (V = 137 nm/s, h00 = 2.5 um, E = 1.08 MPa, nu = 0.5),
0..60 s saved every 0.5 s, as an elastic half-space and as a Kelvin-Voigt film with
eta_s = 1.5e5 Pa s.

Reference (per solid): the project's own solver at rtol = atol = 1e-10 on N = 401 and
N = 801, Richardson-extrapolated for the observed order 2 (``h_ref = h_801 + (h_801 -
h_401) / 3``; its distance from N = 801 is printed as the reference's own uncertainty).
Each point is one (N, tolerance) pair with the default solver, Rodas5P:

    error  = max over t of |h(0, t) - h_ref(0, t)|  (nm: grid plus time-stepping error)
    force  = max over t of |F - F_ref| / max |F_ref|

timed at steady state (median of repeats, compile reported apart). The scipy baseline
(``baseline_scipy.py``: same discretisation, analytic Jacobian, ``solve_ivp`` BDF and
Radau) runs on the same grids for the elastic film (it has no Kelvin-Voigt model).

Gradient (Kelvin-Voigt scene, N = 201): the scalar loss
``L = mean over saves and nodes r < 200 um of (h - h_data)^2 / (1 nm)^2`` against data
made at 2 % higher E and 10 % higher eta_s, differentiated with respect to
(log E, log eta_s) by forward mode (``SolverOptions(adjoint="forward")``, jacfwd) and by
reverse mode (checkpointed, jax.grad). Its error is relative to the gradient at
rtol = atol = 1e-10 (which is checked against central finite differences); its cost is the
ratio to one forward solve of L at the same tolerance.

Writes ``benchmarks/results/pareto.json`` and ``pareto.png`` (``pareto_quick.*``).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
import warnings

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, _HERE)
import _common  # noqa: E402

_common.prepare()  # before JAX starts: threads, float64, Agg, this checkout first

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import baseline_scipy  # noqa: E402
import ehdjax  # noqa: E402
import bench_forward  # noqa: E402
from bench_forward import machine_info  # noqa: E402

T_END_S, DT_SAVE_S = 60.0, 0.5
E_PA, ETA_PA_S = 1.08e6, 1.5e5
TARGET_NM = 0.1

# The model's small-strain warning fires on the paper scene after ~40 s; it is not what
# this benchmark measures.
warnings.simplefilter("ignore", ehdjax.ValidityWarning)


def scene_of(kind, young_modulus=E_PA, solid_viscosity=ETA_PA_S):
    elastic = ehdjax.HalfSpace(young_modulus, 0.5)
    solid = elastic if kind == "elastic" else ehdjax.KelvinVoigt(elastic, solid_viscosity)
    return ehdjax.paper_scene(solid=solid)


def timed(fn, repeats):
    """(first call s, median s, min s, last result); the first call includes compiling."""
    first, times, out = bench_forward.timed(fn, repeats)
    return first, statistics.median(times), min(times), out


def simulate(scene, ts, n, tol, unroll=False):
    opts = ehdjax.SolverOptions(rtol=tol, atol=tol, max_steps=200_000, unroll_stages=unroll)
    return jax.block_until_ready(ehdjax.simulate(scene, ts, ehdjax.make_grid(n=n), opts))


def reference(kind, ts):
    """Richardson-extrapolated h(0, t) (m) and F (N) from N = 401 and 801 at 1e-10."""
    coarse = simulate(scene_of(kind), ts, 401, 1e-10)
    fine = simulate(scene_of(kind), ts, 801, 1e-10)
    h = np.asarray(fine.h_center) + (np.asarray(fine.h_center) - np.asarray(coarse.h_center)) / 3
    f = np.asarray(fine.force) + (np.asarray(fine.force) - np.asarray(coarse.force)) / 3
    uncertainty = float(np.max(np.abs(h - np.asarray(fine.h_center))) * 1e9)
    return h, f, uncertainty


def errors(h_center, force, ref_h, ref_f):
    return (float(np.max(np.abs(np.asarray(h_center) - ref_h)) * 1e9),
            float(np.max(np.abs(np.asarray(force) - ref_f)) / np.max(np.abs(ref_f))))


def forward_rows(kind, ts, grids, tols, ref_h, ref_f, repeats, unroll=False):
    rows = []
    for n in grids:
        for tol in tols:
            first, med, fastest, sol = timed(
                lambda: simulate(scene_of(kind), ts, n, tol, unroll), repeats)
            err, ferr = errors(sol.h_center, sol.force, ref_h, ref_f)
            method = "rodas5p-unrolled" if unroll else "rodas5p"
            rows.append(dict(solver="ehdjax", method=method, solid=kind, n=n, rtol=tol,
                             atol=tol, first_call_s=first, median_s=med, min_s=fastest,
                             err_nm=err, force_rel_err=ferr, steps=int(sol.num_steps),
                             rejected=int(sol.num_rejected), status=sol.message))
            print(_fmt(rows[-1]), flush=True)
    return rows


def scipy_rows(ts, grids, tols, ref_h, ref_f, repeats):
    rows = []
    for method in ("BDF", "Radau"):
        for n in grids:
            for tol in tols:
                def run():
                    return baseline_scipy.solve_fields(n=n, rtol=tol, atol=tol,
                                                       method=method, ts=ts)

                first, med, fastest, (h, force, info) = timed(run, repeats)
                err, ferr = errors(h[:, 0], force, ref_h, ref_f)
                rows.append(dict(solver="scipy", method=method, solid="elastic", n=n,
                                 rtol=tol, atol=tol, first_call_s=first, median_s=med,
                                 min_s=fastest, err_nm=err, force_rel_err=ferr,
                                 steps=info["nsteps"], nlu=info["nlu"], status=info["message"]))
                print(_fmt(rows[-1]), flush=True)
    return rows


def _fmt(r):
    return (f"{r['solver']:<7}{r['method']:<17}{r['solid']:<13}{r['n']:>5}{r['rtol']:>8.0e}"
            f"{r['first_call_s']:>8.2f}{r['median_s']:>9.4f}{r['err_nm']:>10.3g}"
            f"{r['force_rel_err']:>10.2g}{r['steps']:>7}")


def pareto_front(rows):
    """Rows not beaten on both time and error by another row of the same list."""
    front = []
    for r in sorted(rows, key=lambda r: r["median_s"]):
        if not front or r["err_nm"] < front[-1]["err_nm"]:
            front.append(r)
    return front


def interleaved(headline, ts, pairs):
    """The two elastic winners re-timed alternately, so that load hits both alike."""
    e, sp = headline["elastic/ehdjax"], headline["elastic/scipy"]
    unroll = e["method"] == "rodas5p-unrolled"
    te, tsp = bench_forward.alternate(
        lambda: simulate(scene_of("elastic"), ts, e["n"], e["rtol"], unroll),
        lambda: baseline_scipy.solve_fields(n=sp["n"], rtol=sp["rtol"], atol=sp["rtol"],
                                            method=sp["method"], ts=ts),
        pairs)
    out = dict(pairs=pairs, ehdjax_median_s=statistics.median(te),
               scipy_median_s=statistics.median(tsp))
    out["ratio"] = out["ehdjax_median_s"] / out["scipy_median_s"]
    return out


# ------------------------------------------------------------------------ gradients


def gradient_rows(n, tols, repeats):
    grid = ehdjax.make_grid(n=n)
    ts = np.arange(0.0, T_END_S + 1e-9, 1.0)
    mask = np.asarray(grid.r) * float(np.sqrt(2 * 0.0175 * 2.5e-6)) < 200e-6
    data = simulate(scene_of("kelvin-voigt", 1.02 * E_PA, 1.1 * ETA_PA_S), ts, n, 1e-10)
    h_data = jnp.asarray(np.asarray(data.h)[:, mask])

    def loss_fn(opts):
        def loss(log_params):
            scene = scene_of("kelvin-voigt", jnp.exp(log_params[0]), jnp.exp(log_params[1]))
            sol = ehdjax.simulate(scene, ts, grid, opts)
            return jnp.mean(((sol.h[:, mask] - h_data) / 1e-9) ** 2)
        return loss

    x = jnp.log(jnp.array([E_PA, ETA_PA_S]))

    def options(tol, adjoint):
        return ehdjax.SolverOptions(rtol=tol, atol=tol, adjoint=adjoint, max_steps=200_000)

    ref = np.asarray(jax.jit(jax.jacfwd(loss_fn(options(1e-10, "forward"))))(x))
    value = jax.jit(loss_fn(options(1e-10, "recursive")))
    eps = 1e-5
    fd = np.array([(float(value(x + eps * e)) - float(value(x - eps * e))) / (2 * eps)
                   for e in np.eye(2)])
    check = float(np.max(np.abs(fd - ref)) / np.max(np.abs(ref)))
    print(f"gradient reference (N = {n}, 1e-10): dL/dlogE = {ref[0]:.6g}, "
          f"dL/dlog eta_s = {ref[1]:.6g}; central differences agree to {check:.1e}", flush=True)

    rows = []
    for tol in tols:
        fwd = jax.jit(loss_fn(options(tol, "recursive")))
        jf = jax.jit(jax.jacfwd(loss_fn(options(tol, "forward"))))
        jr = jax.jit(jax.grad(loss_fn(options(tol, "recursive"))))
        f_first, f_med, _, _ = timed(lambda: jax.block_until_ready(fwd(x)), repeats)
        row = dict(n=n, rtol=tol, atol=tol, forward_first_s=f_first, forward_median_s=f_med)
        for name, fn in (("forward_mode", jf), ("reverse_mode", jr)):
            first, med, _, g = timed(lambda fn=fn: jax.block_until_ready(fn(x)), repeats)
            row[name] = dict(first_call_s=first, median_s=med, cost_over_forward=med / f_med,
                             rel_err=float(np.max(np.abs(np.asarray(g) - ref))
                                           / np.max(np.abs(ref))))
        rows.append(row)
        print(f"grad tol {tol:.0e}: forward {f_med:.4f} s; jacfwd {row['forward_mode']['median_s']:.4f} s "
              f"({row['forward_mode']['cost_over_forward']:.2f}x, err {row['forward_mode']['rel_err']:.1e}); "
              f"grad {row['reverse_mode']['median_s']:.4f} s "
              f"({row['reverse_mode']['cost_over_forward']:.2f}x, err {row['reverse_mode']['rel_err']:.1e})",
              flush=True)
    return dict(n=n, loss="mean over saves (every 1 s) and nodes r < 200 um of "
                          "(h - h_data)^2 / (1 nm)^2; data at 1.02 E, 1.1 eta_s",
                reference=ref.tolist(), finite_difference=fd.tolist(),
                finite_difference_rel_diff=check, rows=rows)


# ------------------------------------------------------------------------- plotting


def plot(result, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 3, figsize=(17, 5.2))
    default_n, default_tol = result["default"]["n"], result["default"]["rtol"]
    for ax, kind in zip(axes[:2], ("elastic", "kelvin-voigt")):
        rows = [r for r in result["rows"] if r["solid"] == kind]
        groups = {}
        for r in rows:
            groups.setdefault((r["solver"], r["method"], r["n"]), []).append(r)
        for (solver, method, n), rs in sorted(groups.items()):
            rs = sorted(rs, key=lambda r: r["rtol"])
            style = "-o" if solver == "ehdjax" else ("--s" if method == "BDF" else ":^")
            ax.plot([r["median_s"] for r in rs], [r["err_nm"] for r in rs], style, ms=4,
                    label=f"{method if solver == 'ehdjax' else 'scipy ' + method} N={n}")
        front = pareto_front([r for r in rows if r["solver"] == "ehdjax"])
        ax.plot([r["median_s"] for r in front], [r["err_nm"] for r in front], "k-", lw=3,
                alpha=0.25, label="ehdjax Pareto front")
        for r in rows:
            if r["solver"] == "ehdjax" and r["n"] == default_n and r["rtol"] == default_tol:
                ax.plot(r["median_s"], r["err_nm"], "k*", ms=18, mfc="none",
                        label=f"default (N={default_n}, tol {default_tol:g})")
        ax.axhline(TARGET_NM, color="gray", ls="--", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("run time per solve, s (median, compile excluded)")
        ax.set_ylabel("max_t |h(0,t) - h_ref(0,t)|, nm")
        ax.set_title(f"{kind} film, paper scene 0-60 s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    ax = axes[2]
    g = result["gradient"]
    for name, marker in (("forward_mode", "o-"), ("reverse_mode", "s--")):
        xs = [r[name]["cost_over_forward"] for r in g["rows"]]
        ys = [max(r[name]["rel_err"], 1e-16) for r in g["rows"]]
        ax.plot(xs, ys, marker, label=name.replace("_", " "))
        _common.annotate_tolerances(ax, g["rows"], xs, ys, fontsize=7)
    ax.axvline(3.0, color="gray", ls="--", lw=1, label="target 3x")
    ax.set_xlabel("gradient time / forward time (same tolerance)")
    ax.set_ylabel("relative gradient error")
    ax.set_title(f"d loss / d(log E, log eta_s), Kelvin-Voigt, N = {g['n']}")
    _common.save_log_plot(fig, ax, path, dpi=120, legend_size=8)


def main(argv=None):
    ap = _common.timing_parser(__doc__, quick_help="fewer grids and tolerances",
                               repeats_help="timed repeats (default 5, quick 3)")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 5)
    grids = (121, 241) if args.quick else (61, 121, 201, 241, 401)
    tols = (1e-4, 1e-6) if args.quick else (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
    scipy_tols = (1e-5, 1e-7) if args.quick else (1e-4, 1e-5, 1e-6, 1e-7)
    grad_tols = (1e-4, 1e-6) if args.quick else (1e-4, 1e-5, 1e-6, 1e-7)
    info = machine_info()
    print("machine:", json.dumps(info), flush=True)
    ts = np.arange(0.0, T_END_S + 1e-9, DT_SAVE_S)
    default = ehdjax.SolverOptions()
    default_n = ehdjax.default_grid().n
    if default_n not in grids:
        grids = tuple(sorted(grids + (default_n,)))

    rows, refs = [], {}
    for kind in ("elastic", "kelvin-voigt"):
        t0 = time.perf_counter()
        ref_h, ref_f, unc = reference(kind, ts)
        refs[kind] = dict(h0_end_nm=float(ref_h[-1] * 1e9), uncertainty_nm=unc,
                          time_s=time.perf_counter() - t0)
        print(f"\n{kind}: reference h(0, 60 s) = {ref_h[-1] * 1e9:.4f} nm (Richardson "
              f"N = 401/801; differs from N = 801 by {unc:.3g} nm)", flush=True)
        print(f"{'solver':<7}{'method':<17}{'solid':<13}{'N':>5}{'tol':>8}{'first':>8}"
              f"{'median':>9}{'err_nm':>10}{'F rel':>10}{'steps':>7}")
        rows += forward_rows(kind, ts, grids, tols, ref_h, ref_f, repeats)
        if kind == "elastic":  # the stages unrolled, where the 0.1 nm front lies
            rows += forward_rows(kind, ts, [n for n in grids if n in (201, 241)],
                                 [t for t in tols if t in (1e-4, 1e-5)], ref_h, ref_f,
                                 repeats, unroll=True)
            rows += scipy_rows(ts, grids, scipy_tols, ref_h, ref_f, repeats)
    print(flush=True)
    gradient = gradient_rows(201, grad_tols, repeats)

    headline = {}
    for kind in ("elastic", "kelvin-voigt"):
        ok = [r for r in rows if r["solid"] == kind and r["err_nm"] <= TARGET_NM]
        for solver in ("ehdjax", "scipy"):
            cand = [r for r in ok if r["solver"] == solver]
            if cand:
                best = min(cand, key=lambda r: r["median_s"])
                headline[f"{kind}/{solver}"] = {k: best[k] for k in
                                                ("method", "n", "rtol", "median_s", "err_nm")}
    if "elastic/ehdjax" in headline and "elastic/scipy" in headline:
        headline["elastic ratio ehdjax/scipy"] = (headline["elastic/ehdjax"]["median_s"]
                                                  / headline["elastic/scipy"]["median_s"])
        headline["elastic interleaved"] = interleaved(headline, ts, 2 * repeats)
    print("fastest configuration reaching 0.1 nm (grid + time error):")
    print(json.dumps(headline, indent=1))

    info["load_average_at_end"] = os.getloadavg()
    result = dict(machine=info, quick=args.quick, repeats=repeats, target_nm=TARGET_NM,
                  scene="ehdjax.paper_scene(), 0-60 s every 0.5 s",
                  default=dict(n=default_n, rtol=default.rtol, method=default.method),
                  references=refs, rows=rows, headline=headline, gradient=gradient)
    os.makedirs(args.out, exist_ok=True)
    stem = "pareto_quick" if args.quick else "pareto"
    with open(os.path.join(args.out, f"{stem}.json"), "w") as f:
        json.dump(result, f, indent=1)
    plot(result, os.path.join(args.out, f"{stem}.png"))
    print(f"wrote {os.path.join(args.out, stem)}.json and .png")


if __name__ == "__main__":
    main()
