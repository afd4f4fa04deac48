"""``ehdjax sweep``: one run's apparatus at several drive velocities, compiled once.

    ehdjax sweep EXPERIMENT.toml --velocities-nm-per-s 50,100,200,400 \
        [--young-modulus-Pa 1.08e6] [--solid-viscosity-Pa-s ...] [--run N] \
        [--duration-s ...] --out DIR [--force] [--quiet]

It runs the run's h00 and motor stop (the first run unless ``--run``) at each velocity
(``ehdjax._numerics.sweep.sweep``) and writes ``DIR/sweep.csv`` (velocity_nm_per_s,
dimple_time_s, h_inf_nm, final_force_N, status, t_final_s, steps; ``nan`` where there is
no dimple or no long-time gap) and ``DIR/sweep.png`` (central gap against time at every
velocity; h_inf and the dimple time against velocity). Exit codes: 0 every velocity
finished, 1 one stopped early, 2 bad input.
"""

from __future__ import annotations

from pathlib import Path

from .args import UsageError
from .output import progress as _log
from .plotting import figure as _figure


SWEEP_FILES = ("sweep.csv", "sweep.png")


def run(args) -> int:
    """The command; its exit code (0 finished, 1 a velocity stopped early)."""
    import time

    import numpy as np

    from .._experiment.load import ExperimentError, load_experiment
    from .output import atomic_output, check_output_folder
    from .._experiment.scenes import scene_for
    from .._physics.scene import SceneError
    from .._numerics.sweep import sweep, sweep_grid

    if args.grid_n < 8:
        raise UsageError(f"--grid-n must be at least 8, got {args.grid_n}")
    if args.save_count < 3:
        raise UsageError(f"--save-count must be at least 3, got {args.save_count}")
    try:
        experiment = load_experiment(args.experiment)
        if args.run > len(experiment.runs):
            raise UsageError(f"--run {args.run}: {args.experiment} has "
                             f"{len(experiment.runs)} run(s)")
        run = experiment.runs[args.run - 1]
        if run.has_response:
            raise UsageError(f"--run {args.run}: run {run.name} is a measured response "
                             "G*(f, D) with no drive to sweep; use ehdjax response")
        scene = scene_for(experiment, run, args.E, args.eta_s)
        duration = run.t_end_s if args.duration is None else args.duration
        velocities = np.asarray(args.velocities) * 1e-9
        ts = np.linspace(0.0, duration, args.save_count)
        import equinox as eqx

        fastest = eqx.tree_at(lambda s: s.drive.velocity, scene, float(velocities.max()))
        grid = sweep_grid(fastest, duration, n=args.grid_n)
    except (ExperimentError, SceneError, ValueError) as err:
        raise UsageError(str(err)) from None
    check_output_folder(args.out, args.force)  # before any work

    import jax

    n_dev = min(len(jax.devices()), len(velocities)) if args.mode != "vmap" else 1
    _log(args, f"sweep: run {run.index} ({run.name}) of {args.experiment}, h00 = "
               f"{run.initial_gap_m * 1e9:.6g} nm, {len(velocities)} velocities in "
               f"{n_dev} batch(es), 0-{duration:g} s, grid n = {grid.n} "
               f"(core {grid.r_core:g})")
    start = time.perf_counter()
    try:
        result = sweep(scene, ts, velocities, "velocity", grid=grid, mode=args.mode)
    except SceneError as err:
        raise UsageError(str(err)) from None
    _log(args, f"sweep ({result.mode}, {result.n_devices} device(s)): "
               f"{time.perf_counter() - start:.2f} s including compile")
    for v, steps, message in zip(args.velocities, result.steps, result.messages):
        _log(args, f"  V = {v:g} nm/s: {message}; {int(steps)} steps")

    with atomic_output(args.out, args.force) as tmp:
        result.write_csv(tmp / "sweep.csv")
        _plot_sweep(tmp / "sweep.png", run, result)
    for v, td, h_inf, message in zip(args.velocities, result.dimple_time, result.h_inf,
                                     result.messages):
        dimple = f"dimple at {td:.4g} s" if td == td else "no dimple"  # NaN: none
        long_gap = f"h_inf {h_inf * 1e9:.4g} nm" if h_inf == h_inf else "no h_inf"
        print(f"V = {v:g} nm/s: {message}; {dimple}, {long_gap}")
    print(f"wrote {len(SWEEP_FILES)} files to {args.out}")
    return 0 if bool(np.all(result.finished)) else 1


def _plot_sweep(path: Path, run, result) -> None:
    import matplotlib
    import matplotlib.ticker
    import numpy as np

    sol = result.solution
    ts = np.asarray(sol.ts)[0]
    h0 = np.asarray(sol.h)[:, :, 0] * 1e9
    valid = np.asarray(sol.valid)
    v_nm = result.values * 1e9
    fig = _figure(15, 4.4)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    cmap = matplotlib.colormaps["viridis"]
    for i, v in enumerate(v_nm):
        color = cmap(i / max(1, len(v_nm) - 1))
        style = "-" if result.status[i] == 0 else "--"
        ax1.plot(ts[valid[i]], h0[i, valid[i]], style, color=color,
                 label=f"{v:g} nm/s" + ("" if result.status[i] == 0 else " (stopped)"))
        td = result.dimple_time[i]
        if np.isfinite(td):
            ax1.plot(td, np.interp(td, ts[valid[i]], h0[i, valid[i]]), "o", color=color, ms=4)
    ax1.set_xlabel("t (s)")
    ax1.set_ylabel("central gap h(0, t) (nm)")
    ax1.set_title(f"{run.name}: central gap (dots: dimple forms)")
    ax1.legend(fontsize=7)

    def against_v(ax, y, ylabel, title):
        ok = np.isfinite(y)
        ax.plot(v_nm[ok], y[ok], "o-")
        missing = v_nm[~ok]
        if missing.size:
            ax.text(0.02, 0.02, "none at " + ", ".join(f"{v:g}" for v in missing) + " nm/s",
                    transform=ax.transAxes, fontsize=7)
        ax.set_xscale("log")
        ax.set_xlim(v_nm.min() / 1.25, v_nm.max() * 1.25)
        ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("V (nm/s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)

    against_v(ax2, result.h_inf * 1e9, "h_inf (nm)", "long-time gap (|dh0/dt| < 1% V)")
    against_v(ax3, result.dimple_time, "dimple time (s)", "dimple formation time")
    fig.subplots_adjust(left=0.05, right=0.985, bottom=0.12, top=0.91, wspace=0.25)
    fig.savefig(path, dpi=110)
