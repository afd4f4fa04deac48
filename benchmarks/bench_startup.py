"""Start-up cost: cold compile of the forward solve, and a second process on a warm cache.

    python benchmarks/bench_startup.py

Each measurement is a fresh Python process (``subprocess``) that imports ehdjax, turns on
the settings of the command-line programs (``ehdjax._commands.environment.configure_for_cli``: float64,
one BLAS thread, the persistent compilation cache in ``EHDJAX_CACHE_DIR``) and solves the
paper scene (default grid and options, 0-60 s every 0.5 s) twice:

- ``first_call_s``: the first ``simulate`` (grid and influence matrix, tracing, compiling
  or loading the compiled program, and the solve itself);
- ``run_s``: the second call (the solve alone);
- ``before_first_step_s`` = first - run: what a user waits for before the solver starts.

Process 1 starts with an empty cache directory (cold compile), process 2 with the cache
process 1 left (what every later ``ehdjax`` / ``fit-modulus`` command sees). Each pair
is repeated ``--repeats`` times with a new empty cache; medians are reported. Targets
(issue 4): cold compile under 10 s, second process under 2 s before the first step.

Writes ``benchmarks/results/startup.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

_HERE = os.path.dirname(os.path.abspath(__file__))
_ROOT = os.path.dirname(_HERE)

_CHILD = r"""
import json, sys, time, warnings
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
from ehdjax._commands.environment import configure_for_cli
configure_for_cli()
import numpy as np
import jax
import ehdjax
warnings.simplefilter("ignore", ehdjax.ValidityWarning)
t_import = time.perf_counter() - t0
ts = np.arange(0.0, 60.0 + 1e-9, 0.5)
scene = ehdjax.paper_scene()
t1 = time.perf_counter()
jax.block_until_ready(ehdjax.simulate(scene, ts))
first = time.perf_counter() - t1
t2 = time.perf_counter()
sol = jax.block_until_ready(ehdjax.simulate(scene, ts))
run = time.perf_counter() - t2
print(json.dumps(dict(import_s=t_import, first_call_s=first, run_s=run,
                      before_first_step_s=first - run, status=sol.message)))
"""


def child(cache_dir: str) -> dict:
    env = dict(os.environ, EHDJAX_CACHE_DIR=cache_dir, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", _CHILD.format(root=_ROOT)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(_HERE, "results"))
    args = ap.parse_args(argv)
    sys.path.insert(0, _HERE)
    from bench_forward import machine_info

    cold, warm = [], []
    for i in range(args.repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(child(cache))
            warm.append(child(cache))
        print(f"round {i + 1}: cold {cold[-1]['before_first_step_s']:.2f} s before the first "
              f"step (import {cold[-1]['import_s']:.2f} s), warm "
              f"{warm[-1]['before_first_step_s']:.2f} s; solve {warm[-1]['run_s']:.3f} s",
              flush=True)

    def med(rows, key):
        return statistics.median(r[key] for r in rows)

    result = dict(
        machine=machine_info(), repeats=args.repeats,
        what="ehdjax.simulate(ehdjax.paper_scene(), 0-60 s every 0.5 s), default grid and "
             "options, in a fresh process with configure_for_cli()",
        cold=dict(rows=cold, before_first_step_s=med(cold, "before_first_step_s"),
                  import_s=med(cold, "import_s")),
        warm_cache=dict(rows=warm, before_first_step_s=med(warm, "before_first_step_s"),
                        import_s=med(warm, "import_s")),
        targets=dict(cold_compile_s=10.0, warm_before_first_step_s=2.0),
    )
    print(f"median: cold {result['cold']['before_first_step_s']:.2f} s (target < 10 s), "
          f"warm cache {result['warm_cache']['before_first_step_s']:.2f} s (target < 2 s); "
          f"import {result['warm_cache']['import_s']:.2f} s")
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "startup.json")
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
