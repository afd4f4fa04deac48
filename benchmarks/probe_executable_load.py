"""Probe: would keeping XLA's compiled executable on disk make a warm command faster?

    python benchmarks/probe_executable_load.py [--repeats 3]

A warm ``ehdjax simulate`` reads its exported program, lowers it (``jax.jit(exported.
call).lower``) and compiles it, which JAX's persistent cache answers by loading the
executable it stored. The alternative probed here skips the lowering: the compiled
executable itself, written with ``jax.experimental.serialize_executable`` right after a
fresh compile, loaded with ``deserialize_and_load`` (after JAX's LAPACK set-up, which
lowering otherwise does and the LU needs). Each repeat runs the bundled experiment's
``ehdjax simulate --no-plots`` in two fresh processes, one per route, and prints the time
from the call to a ready program, and the whole ``simulate_runs``.

Also shown: serialising an executable that JAX's cache had loaded, rather than compiled,
gives one that loads but fails when run (``Function ... not found``), so this route needs
a fresh compile, out of JAX's cache, for every program it keeps.
"""

from __future__ import annotations

import argparse
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
EXPERIMENT = os.path.join(os.path.dirname(_HERE), "fitting", "example", "experiment.toml")


def child(route: str, payload: str) -> None:
    """One simulate in this process, by ``route`` ("lower", "save" or "load")."""
    from ehdjax._commands.environment import configure_for_cli

    configure_for_cli("ehdjax")
    import ehdjax._numerics.batch as batch
    from ehdjax import cli

    stamps = {}
    compiled_call = batch._compiled_call

    def timed_call(film, grid, options, args, cache):
        t = time.perf_counter()
        if route == "load":
            from jax._src.lax import linalg  # what lowering would have initialised
            from jax.experimental import serialize_executable

            linalg.initialize_lapack()
            with open(payload, "rb") as fh:
                call = serialize_executable.deserialize_and_load(*pickle.load(fh))
        else:
            call = compiled_call(film, grid, options, args, cache)
            if route == "save":
                from jax.experimental import serialize_executable

                with open(payload, "wb") as fh:
                    pickle.dump(serialize_executable.serialize(call), fh)
        stamps["ready"] = time.perf_counter() - t
        return call

    simulate_runs = batch.simulate_runs

    def timed_runs(*a, **k):
        t = time.perf_counter()
        out = simulate_runs(*a, **k)
        stamps["simulate_runs"] = time.perf_counter() - t
        return out

    batch._compiled_call = timed_call
    batch.simulate_runs = timed_runs
    out = tempfile.mkdtemp()
    shutil.rmtree(out)
    try:
        cli.main(["simulate", EXPERIMENT, "--young-modulus-Pa", "1.08e6", "--out", out,
                  "--quiet", "--no-plots"])
    finally:
        shutil.rmtree(out, ignore_errors=True)
    print(f"{route}: program ready {stamps['ready']:.3f} s, simulate_runs "
          f"{stamps['simulate_runs']:.3f} s", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    work = tempfile.mkdtemp()
    payload = os.path.join(work, "executable.pkl")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PJRT_NPROC="1")

    def run(route, cache):
        r = subprocess.run([sys.executable, __file__, "--child", route, payload],
                           env=dict(env, EHDJAX_CACHE_DIR=cache), capture_output=True,
                           text=True)
        lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
        print(lines[-1] if r.returncode == 0 else f"{route}: failed: {lines[-1]}")

    try:
        fresh, warm = os.path.join(work, "fresh"), os.path.join(work, "warm")
        run("save", warm)  # a fresh compile (empty cache), serialised; fills `warm`
        for _ in range(args.repeats):
            run("lower", warm)
            run("load", warm)
        print("serialised after a load from JAX's cache:")
        run("save", warm)
        run("load", fresh)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3])
    else:
        sys.exit(main())
