"""Many fits at once: each curve's fit runs in its own thread, and their evaluations are
gathered into one compiled call over lanes.

A force map is many small fits of the same model on the same grid and shapes (``Lanes``
pads every curve's batch to the map's shapes). Each curve keeps the whole single-curve
fit (``fitting.fit``: start scan, bounded Levenberg-Marquardt with its own damping and
stopping, numerical check, Kelvin-Voigt fit, model choice, force cuts), so a curve fitted
in a map is fitted as it would be alone. What the lanes share is the expensive part: an
evaluation (``Model._call``) waits until every running fit is waiting too, and then all
waiting evaluations of one program go in one call of the *lane program*, compiled once
per map and width:

- on a CPU, ``lax.map`` over the lanes with each lane under a ``lax.cond`` (a padding
  lane, or a lane whose fit has finished, costs nothing): one after the other, because
  on this machine ``vmap`` of the stiff solver was slower than a loop (16 lanes at 81
  nodes: 16.9x one solve vmapped, 14.5x mapped; ``benchmarks/bench_sweep.py``);
- on an accelerator, ``vmap`` over the lanes (every lane computed; padding discarded).

A lane whose evaluation fails gets +inf, as alone; a fit that raises ends its own thread
only (``run`` returns the exception in its place).
"""

from __future__ import annotations

import threading
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np


class Lanes:
    """Up to ``width`` fits in threads, their evaluations gathered per program.

    ``shapes``: the least padded lengths (T save times, P profile points, Q force
    points, S schedule segments) of every batch (``make_batch``), so that all curves of a
    map share one program. ``calls`` counts the lane calls made, ``lanes_used`` the lanes
    those calls filled (their ratio over ``width`` is the batching's efficiency).
    """

    def __init__(self, width: int, shapes: tuple = (0, 0, 0, 0)):
        if width < 1:
            raise ValueError(f"width must be >= 1, got {width}")
        self.width, self.shapes = int(width), tuple(int(s) for s in shapes)
        self.calls, self.lanes_used = 0, 0
        self._lock = threading.Condition()
        self._live = 0
        self._pending: list[_Request] = []
        # Held by a lane for work it does outside the lane calls that must not run in two
        # threads at once (tracing a program of its own: ``fitting._procedure.fit._passes``).
        self.serial = threading.Lock()

    def run(self, jobs: Sequence[Callable[[], object]]) -> list:
        """Run every job (a fit) with up to ``width`` at once; each job's result, or
        the exception it raised, in the jobs' order."""
        results: list = [None] * len(jobs)
        queue = list(enumerate(jobs))[::-1]
        take = threading.Lock()

        def worker():
            while True:
                with take:
                    if not queue:
                        return
                    k, job = queue.pop()
                with self._lock:
                    self._live += 1
                try:
                    results[k] = job()
                except Exception as err:  # this curve's failure, not the map's
                    results[k] = err
                finally:
                    with self._lock:
                        self._live -= 1
                        ready = self._ready()
                    if ready:
                        self._flush(ready)

        threads = [threading.Thread(target=worker, daemon=True)
                   for _ in range(min(self.width, len(jobs)))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        return results

    def call(self, inputs: dict, args: tuple):
        """The single-lane program ``inputs`` (``_program_inputs``) at ``args`` (theta,
        batch, apparatus, fixed, resp), evaluated in a lane call with every other
        waiting evaluation of the same program."""
        request = _Request(inputs, args)
        with self._lock:
            self._pending.append(request)
            ready = self._ready()
        if ready:
            self._flush(ready)
        request.done.wait()
        if request.error is not None:
            raise request.error
        return request.out

    def _ready(self) -> list:
        """The waiting requests, taken, once every running fit waits (lock held)."""
        if self._pending and len(self._pending) >= self._live:
            ready, self._pending = self._pending, []
            return ready
        return []

    def _flush(self, requests: list) -> None:
        groups: dict = {}
        for r in requests:
            groups.setdefault(r.inputs["key"], []).append(r)
        for group in groups.values():
            for start in range(0, len(group), self.width):
                chunk = group[start:start + self.width]
                try:
                    outs = self._evaluate(chunk)
                except Exception as err:
                    for r in chunk:
                        r.error = err
                else:
                    for r, out in zip(chunk, outs):
                        r.out = out
                for r in chunk:
                    r.done.set()

    def _evaluate(self, chunk: list) -> list:
        from ehdjax.internal import checks_without_callbacks, exported_lower, program

        first = chunk[0]
        resp = first.args[4]
        padded = chunk + [first] * (self.width - len(chunk))
        active = np.arange(self.width) < len(chunk)
        stacked = jax.tree_util.tree_map(lambda *xs: np.stack(xs),
                                         *[r.args[:4] for r in padded])
        args = (active,) + tuple(stacked) + (resp,)
        inputs = first.inputs
        vectorise = jax.default_backend() != "cpu"

        def make():
            return _lane_program(inputs["make_fn"](), vectorise)

        def lower():
            with checks_without_callbacks():
                return exported_lower(make, args, inputs["key"] + ("lanes", self.width,
                                                                   vectorise),
                                      inputs["cache"], inputs["sources"])

        key = ("fitting-lanes",) + inputs["key"] + (self.width, vectorise, inputs["cache"])
        out = jax.block_until_ready(program(key, lower)(*args))
        self.calls += 1
        self.lanes_used += len(chunk)
        out = jax.tree_util.tree_map(np.asarray, out)
        return [jax.tree_util.tree_map(lambda x: x[i], out) for i in range(len(chunk))]


class _Request:
    def __init__(self, inputs, args):
        self.inputs, self.args = inputs, args
        self.done = threading.Event()
        self.out, self.error = None, None


def _lane_program(single: Callable, vectorise: bool) -> Callable:
    """``single(theta, batch, app, fixed, resp)`` over a leading lane axis of the first
    four: ``lanes(active (W,), thetas, batches, apps, fixeds, resp)``."""

    def lanes(active, thetas, batches, apps, fixeds, resp):
        if vectorise:
            return jax.vmap(lambda *a: single(*a, resp))(thetas, batches, apps, fixeds)

        def one(args):
            on, lane = args[0], args[1:]
            shapes = jax.eval_shape(lambda *a: single(*a, resp), *lane)
            return jax.lax.cond(
                on, lambda a: single(*a, resp),
                lambda a: jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype),
                                                 shapes), lane)

        return jax.lax.map(one, (active, thetas, batches, apps, fixeds))

    return lanes
