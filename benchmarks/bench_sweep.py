"""Sweep benchmark: a 16-velocity ``ehdjax.sweep`` against one forward solve.

Scene: ``ehdjax.paper_scene()`` (thick film, elastic half-space E = 1.08 MPa, nu = 0.5,
h00 = 2.5 um, spring 165.3 N/m), 0..60 s with 121 save times, velocities log-spaced from
50 to 400 nm/s (4 and 16 of them). Grids: ``ehdjax.sweep_grid(scene, 60, n)`` for n = 241
(the default node count; its uniform core is widened to cover the 400 nm/s rim,
r_core = 2.0) and n = 81 (smaller). Compared, each in the same process:

- ``one``:  one ``ehdjax.simulate`` at V = 137 nm/s on the same grid (the unit of the
  target: a 16-velocity sweep should take at most 8x one solve);
- ``vmap``: ``sweep(..., mode="vmap")``, lanes batched in lockstep;
- ``map``:  ``sweep(..., mode="map")``, lanes in sequence inside one ``lax.map``;
- ``loop``: a Python loop of ``ehdjax.simulate``, one call per velocity;
- ``map_2dev``/``vmap_2dev``: the sweep sharded over 2 CPU devices
  (``XLA_FLAGS=--xla_force_host_platform_device_count=2``, one per core, as
  ``ehdjax sweep`` does), measured in a subprocess because the flag must be set before
  JAX starts; its ratio is to the subprocess's own one solve. ``map`` programs run on
  both devices at once (vmapped ones one after another, see ``ehdjax._numerics.sweep``). These
  rows also record each device's total step count with the lanes dealt as the sweep
  deals them (``deal_lanes``) and as contiguous blocks would have split them.

Times are wall-clock seconds, median of the repeats after a first (compiling) call, which
is reported apart; the repeats are interleaved (each round times every configuration
once), so load from other processes falls on all of them alike. The sweep times include
the per-lane observables (numpy, ~1 ms/lane).

Run from the repository root::

    python benchmarks/bench_sweep.py            # about 5 minutes on 2 cores
    python benchmarks/bench_sweep.py --quick    # n = 81 only, 2 repeats

Writes ``benchmarks/results/sweep.json`` (``sweep_quick.json`` with ``--quick``).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._commands.environment


def _early_devices(argv) -> None:
    """``--devices N`` must reach XLA before JAX starts its CPU backend."""
    if "--devices" in argv:
        n = argv[argv.index("--devices") + 1]
        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


_early_devices(sys.argv)

_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(_HERE))
sys.path.insert(0, _HERE)

import jax  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)

import ehdjax  # noqa: E402
from ehdjax import ValidityWarning  # noqa: E402
from ehdjax._numerics.sweep import deal_lanes, sweep, sweep_grid  # noqa: E402

# The fast lanes exceed the small-strain bound (that is physics, not the benchmark's
# business): keep the timing table readable.
warnings.simplefilter("ignore", ValidityWarning)

T_END_S = 60.0
SAVE_COUNT = 121
V_MIN, V_MAX = 50e-9, 400e-9
V_ONE = 137e-9
TARGET_RATIO = 8.0


def velocities(lanes: int) -> np.ndarray:
    return np.geomspace(V_MIN, V_MAX, lanes)


def loop(scene, ts, vs, grid):
    sols = [ehdjax.simulate(ehdjax.paper_scene(velocity=v), ts, grid) for v in vs]
    return jax.block_until_ready(sols)


def _steps(out):
    if isinstance(out, list):
        return [int(s.num_steps) for s in out], [int(s.status) for s in out]
    if hasattr(out, "steps"):
        return out.steps.tolist(), out.status.tolist()
    return [int(out.num_steps)], [int(out.status)]


def device_loads(steps, values, n_dev):
    """Each device's total steps: lanes dealt by ``deal_lanes`` and in contiguous blocks."""
    steps = np.asarray(steps)
    k = -(-steps.size // n_dev)
    dealt = [int(steps[np.unique(lanes)].sum()) for lanes in deal_lanes(values, n_dev)]
    blocks = [int(steps[d * k:(d + 1) * k].sum()) for d in range(n_dev)]
    return dict(device_steps_dealt=dealt, device_steps_blocks=blocks)


def measure(n, lane_counts, modes, repeats, with_loop=True):
    """Rows for one grid size.

    Every configuration (the single solve included) is called once to compile, then the
    repeats are interleaved: each round times every configuration once, so that load
    from other processes falls on all of them alike.
    """
    scene = ehdjax.paper_scene()
    ts = np.linspace(0.0, T_END_S, SAVE_COUNT)
    grid = sweep_grid(ehdjax.paper_scene(velocity=V_MAX), T_END_S, n=n)
    configs = [(1, "one", lambda: jax.block_until_ready(
        ehdjax.simulate(ehdjax.paper_scene(velocity=V_ONE), ts, grid)))]
    for lanes in lane_counts:
        vs = velocities(lanes)
        for mode in modes:
            configs.append((lanes, mode, functools.partial(sweep, scene, ts, vs, grid=grid,
                                                           mode=mode)))
        if with_loop:
            configs.append((lanes, "loop", functools.partial(loop, scene, ts, vs, grid)))
    rows = []
    for lanes, mode, fn in configs:
        t0 = time.perf_counter()
        out = fn()
        first = time.perf_counter() - t0
        steps, status = _steps(out)
        extra = {}
        if hasattr(out, "n_devices") and out.n_devices > 1:
            mode = f"{mode}_{out.n_devices}dev"
            extra = device_loads(steps, out.values, out.n_devices)
        rows.append(dict(n=n, lanes=lanes, mode=mode, first_call_s=first, times_s=[],
                         steps=steps, status=status, **extra))
    for _ in range(repeats):
        for row, (_, _, fn) in zip(rows, configs):
            t0 = time.perf_counter()
            fn()
            row["times_s"].append(time.perf_counter() - t0)
    one = statistics.median(rows[0]["times_s"])
    for r in rows:
        r["median_s"] = statistics.median(r["times_s"])
        r["min_s"] = min(r["times_s"])
        r["ratio_to_one_solve"] = r["median_s"] / one
        r["grid"] = dict(n=grid.n, r_core=grid.r_core, r_max=grid.r_max)
        print_row(r)
    return rows


def print_header():
    print(f"{'N':>4}{'lanes':>6}  {'mode':<10}{'first':>9}{'median':>9}{'min':>9}"
          f"{'x one':>8}  steps (min-max, sum)", flush=True)


def print_row(r):
    s = r["steps"]
    loads = (f"; per device {r['device_steps_dealt']} (contiguous blocks: "
             f"{r['device_steps_blocks']})" if "device_steps_dealt" in r else "")
    print(f"{r['n']:>4}{r['lanes']:>6}  {r['mode']:<10}{r['first_call_s']:>9.2f}"
          f"{r['median_s']:>9.3f}{r['min_s']:>9.3f}{r['ratio_to_one_solve']:>8.2f}  "
          f"{min(s)}-{max(s)}, {sum(s)}{loads}", flush=True)


def machine_info() -> dict:
    from bench_forward import machine_info as info

    out = info()
    root = os.path.dirname(_HERE)
    try:  # the solver changes often: say which one was timed
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root,
                                           capture_output=True, text=True).stdout.strip()
        out["git_dirty_ehdjax"] = bool(subprocess.run(
            ["git", "status", "--porcelain", "ehdjax"], cwd=root, capture_output=True,
            text=True).stdout.strip())
    except OSError:
        pass
    out["solver_options"] = repr(ehdjax.SolverOptions())
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 81 only, 2 repeats")
    ap.add_argument("--repeats", type=int, default=None, help="timed rounds (default 3)")
    ap.add_argument("--out", default=os.path.join(_HERE, "results"), help="output folder")
    ap.add_argument("--devices", type=int, default=None,
                    help="(internal) run the sharded rows on this many CPU devices, print "
                         "them as JSON and exit")
    ap.add_argument("--grids", default=None, help="(internal) comma-separated node counts")
    args = ap.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 3)
    grids = [81] if args.quick else [241, 81]
    if args.grids:
        grids = [int(g) for g in args.grids.split(",")]

    if args.devices is not None:  # child: sharded rows only
        assert len(jax.devices()) == args.devices, jax.devices()
        rows = []
        print_header()
        for n in grids:
            rows += [r for r in measure(n, [16], ["map", "vmap"], repeats, with_loop=False)]
        print("JSON:" + json.dumps(rows), flush=True)
        return

    info = machine_info()
    print("machine:", json.dumps(info, indent=1), flush=True)
    print(f"\npaper scene, 0-{T_END_S:g} s, {SAVE_COUNT} save times, V log-spaced "
          f"{V_MIN * 1e9:g}-{V_MAX * 1e9:g} nm/s; {repeats} timed repeats; seconds\n")
    print_header()
    rows = []
    for n in grids:
        rows += measure(n, [4, 16], ["vmap", "map"], repeats)

    print("\nsharded over 2 CPU devices (subprocess):", flush=True)
    child = subprocess.run(
        [sys.executable, os.path.abspath(__file__), "--devices", "2", "--repeats",
         str(repeats), "--grids", ",".join(map(str, grids))],
        capture_output=True, text=True, env={**os.environ, "XLA_FLAGS": ""})
    sharded = []
    for line in child.stdout.splitlines():
        if line.startswith("JSON:"):
            sharded = json.loads(line[5:])
        else:
            print(line, flush=True)
    if child.returncode != 0:
        print(child.stderr[-3000:], file=sys.stderr)

    # Headline: the 16-velocity sweep at each grid against one solve.
    headline = []
    for n in grids:
        for r in rows + sharded:
            if r["n"] == n and r["lanes"] == 16:
                headline.append(dict(n=n, mode=r["mode"], median_s=r["median_s"],
                                     ratio_to_one_solve=r["ratio_to_one_solve"],
                                     meets_target=r["ratio_to_one_solve"] <= TARGET_RATIO))
    print(f"\n16 velocities against one solve (target <= {TARGET_RATIO:g}x):")
    for h in headline:
        print(f"  N = {h['n']:>3} {h['mode']:<10} {h['median_s']:8.3f} s = "
              f"{h['ratio_to_one_solve']:5.2f}x one solve "
              f"{'(meets)' if h['meets_target'] else '(misses)'}")

    info["load_average_at_end"] = os.getloadavg()
    print(f"load average at start {info['load_average_at_start']}, at end "
          f"{info['load_average_at_end']} (other processes on the machine skew timings)")
    os.makedirs(args.out, exist_ok=True)
    stem = "sweep_quick" if args.quick else "sweep"
    result = dict(
        machine=info, quick=args.quick, repeats=repeats,
        scene=dict(name="ehdjax.paper_scene()", t_end_s=T_END_S, save_count=SAVE_COUNT,
                   velocities_m_per_s=dict(min=V_MIN, max=V_MAX, spacing="geometric"),
                   one_solve_velocity_m_per_s=V_ONE,
                   grids=[f"sweep_grid(paper_scene(velocity={V_MAX}), {T_END_S}, n={n})"
                          for n in grids]),
        target_ratio=TARGET_RATIO, rows=rows, sharded_2_cpu_devices=sharded,
        headline=headline,
    )
    path = os.path.join(args.out, f"{stem}.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
