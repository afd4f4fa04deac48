"""The trace helper (``ehdjax._trace_helper``) and the artifact locks it relies on.

A cold fit hands its numerical-check programs to a second process, which traces them
and writes their artifacts while this process traces the rest; a lock file per artifact
keeps two tracers off the same program. What must hold: a program the helper traced is
the one this process then uses (it does not trace it again) and computes the right
numbers; a tracer that finds a program locked waits for its artifact instead of tracing
it too; and the tracing thread does not sit behind a locked program while others wait.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap
import threading
import time

import jax
import numpy as np

from ehdjax import _exported

TRACED_HERE: list = []  # the programs this process traced (``_make``)


def _make(k):
    TRACED_HERE.append(k)
    return lambda x: x * k + 1.0


def inputs(k, cache):
    """``exported_lower``'s arguments of a small program (module level: picklable)."""
    return dict(make_fn=functools.partial(_make, k), example_args=(np.ones(3),),
                key=("test_trace_helper", k), cache=cache)


def test_the_helper_traces_queued_programs_and_this_process_uses_them(tmp_path):
    # A child process with the commands' settings: the tracing thread is held by a
    # blocker, so the three queued programs can only be traced by the helper; once all
    # three artifacts are on disk the blocker is released and each program must come
    # from its artifact (traced here: none) and compute x * k + 1.
    script = textwrap.dedent(f"""
        import os, sys, threading, time
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        import jax
        jax.config.update("jax_enable_x64", True)
        import numpy as np
        from ehdjax import _exported
        import test_trace_helper as t

        cache = {str(tmp_path)!r}
        release = threading.Event()
        def hold():
            release.wait(120)
            return jax.jit(lambda x: x).lower(np.ones(1))
        _exported.program("blocker", hold, background=True)
        ks = (2.0, 3.0, 5.0)
        def lower(k):
            return lambda: _exported.exported_lower(**t.inputs(k, cache))
        for k in ks:
            _exported.program(("p", k), lower(k), background=True,
                              recipe=(t.inputs, (k, cache)))
        paths = [_exported.artifact_path(**{{n: v for n, v in t.inputs(k, cache).items()
                                           if n != "make_fn"}}) for k in ks]
        deadline = time.monotonic() + 120
        while not all(p.is_file() for p in paths) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(p.is_file() for p in paths), "the helper wrote no artifacts"
        release.set()
        for k in ks:
            out = np.asarray(_exported.program(("p", k), lower(k))(np.arange(3.0)))
            assert np.array_equal(out, np.arange(3.0) * k + 1.0), out
        print("traced here:", t.TRACED_HERE)
    """)
    env = dict(os.environ, EQX_ON_ERROR="nan", EHDJAX_TRACE_HELPER="1")
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "traced here: []" in done.stdout, done.stdout


def test_a_locked_program_is_waited_for_and_read_not_traced_again(tmp_path):
    # Another tracer (here a thread; a process alike: flock locks are per open file)
    # holds the artifact's lock while it traces and writes it. exported_lower started
    # meanwhile must wait, then read that artifact: this process's make_fn never runs.
    args = inputs(7.0, tmp_path)
    path = _exported.artifact_path(args["key"], args["example_args"], tmp_path)
    held, finish = threading.Event(), threading.Event()

    def other_tracer():
        with _exported._tracing_lock(path) as got:
            assert got
            held.set()
            finish.wait(60)
            _exported._export_and_write(jax.jit(lambda x: x * 7.0 + 1.0), (np.ones(3),), path)

    thread = threading.Thread(target=other_tracer)
    thread.start()
    assert held.wait(60)
    assert _exported._being_traced(path)
    result = {}
    waiter = threading.Thread(target=lambda: result.update(
        lowered=_exported.exported_lower(**args)))
    before = len(TRACED_HERE)
    waiter.start()
    time.sleep(0.3)
    assert waiter.is_alive(), "exported_lower did not wait for the lock's holder"
    finish.set()
    thread.join(60)
    waiter.join(60)
    assert len(TRACED_HERE) == before, "the locked program was traced a second time"
    out = np.asarray(_exported.compile_lowered(result["lowered"])(np.arange(3.0)))
    assert np.array_equal(out, np.arange(3.0) * 7.0 + 1.0)
    assert not _exported._being_traced(path)


def test_the_tracing_thread_goes_past_a_locked_program(tmp_path, monkeypatch):
    # A is locked by another tracer; B, queued after it, must be built while A waits,
    # and A is built (from the artifact the other tracer wrote) once the lock is free.
    monkeypatch.setattr(_exported, "can_build_in_background", lambda: True)
    monkeypatch.setenv("EHDJAX_TRACE_HELPER", "0")
    a = inputs(11.0, tmp_path)
    path_a = _exported.artifact_path(a["key"], a["example_args"], tmp_path)
    held, finish = threading.Event(), threading.Event()

    def other_tracer():
        with _exported._tracing_lock(path_a):
            held.set()
            finish.wait(60)
            _exported._export_and_write(jax.jit(lambda x: x * 11.0 + 1.0), (np.ones(3),),
                                        path_a)

    thread = threading.Thread(target=other_tracer)
    thread.start()
    assert held.wait(60)
    key_a, key_b = ("deferred", time.monotonic()), ("next", time.monotonic())
    for key, k in ((key_a, 11.0), (key_b, 13.0)):
        _exported.program(key, lambda k=k: _exported.exported_lower(**inputs(k, tmp_path)),
                          background=True, recipe=(inputs, (k, tmp_path)))
    future_b = _exported._PROGRAMS[key_b]
    future_b.result(timeout=120)  # built although A, ahead of it, is still locked
    assert not _exported._PROGRAMS[key_a].done()
    before = len(TRACED_HERE)
    finish.set()
    thread.join(60)
    out = np.asarray(_exported._PROGRAMS[key_a].result(timeout=120)(np.arange(3.0)))
    assert np.array_equal(out, np.arange(3.0) * 11.0 + 1.0)
    assert len(TRACED_HERE) == before, "A was traced here instead of read"
