"""Programs built ahead of their use, in the background (``Model.prepare``).

A fit queues the programs it will need next so that they compile on another core while
its solves run; the first call of a prepared kind must then use that very program (not
build its own), give the same numbers as one built in the foreground, and a queued build
that is cancelled must leave nothing behind that a later call could trip on. The
commands' processes (``tests/test_fit_cli.py``) run whole fits this way.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import fitting
from ehdjax._numerics import programs as _exported
from fitting._procedure.context import _Context
from fitting._procedure.settings import FitSettings
from fitting._residuals.parameters import Layout

GRIDS = (21, 31, 41)  # small: each is its own program (a few seconds to build)


@pytest.fixture(scope="module")
def context():
    experiment = fitting.load_experiment(fitting.EXAMPLE)
    return _Context(experiment, list(experiment.runs), [], FitSettings(), lambda _: None,
                    None)


def _model_on(ctx, n):
    layout = Layout(True, False, "fixed_tau", (), len(ctx.runs))
    return ctx.model(layout, (math.log(1.08e6), 0.0), n, track=False)


def _entries(model):
    """The process's residual programs (futures) of this model's grid, by key."""
    return {key: future for key, future in _exported._PROGRAMS.items()
            if key[0] == "fitting" and key[1] == "residuals" and key[4] == model.grid}


def _blocker():
    """Queue a build that holds the tracing thread until released: (release, key)."""
    import threading

    import jax

    release = threading.Event()

    def lower():
        release.wait(60)
        return jax.jit(lambda x: x + 1.0).lower(np.ones(1))

    key = ("test-blocker", time.monotonic())
    _exported.program(key, lower, background=True)
    deadline = time.monotonic() + 60
    while not _exported._PROGRAMS[key].running() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _exported._PROGRAMS[key].running(), "the tracing thread never started"
    return release, key


def test_prepared_program_is_used_and_a_cancelled_one_is_rebuilt(context, monkeypatch):
    # Forced on in this process (which did not set EQX_ON_ERROR=nan): the tracing
    # thread then patches equinox's globals while it traces, and nothing else traces
    # meanwhile here.
    monkeypatch.setattr(_exported, "can_build_in_background", lambda: True)
    models = [_model_on(context, n) for n in GRIDS]
    theta = np.array([math.log(1.08e6)])
    # One thread traces the queued builds in turn: while it is held, these wait, and
    # cancelling drops them (and nothing that had started).
    release, blocker = _blocker()
    for model in models[1:]:
        model.prepare("residuals")
    _exported.cancel_pending()
    assert _entries(models[1]) == {} and _entries(models[2]) == {}, \
        "a queued build was neither cancelled nor dropped"
    assert _exported._PROGRAMS[blocker].running()
    release.set()
    _exported.program(blocker, None)  # waits for it
    _exported._PROGRAMS.pop(blocker)

    models[0].prepare("residuals")
    (first,) = _entries(models[0]).values()
    loss, res = models[0].residuals(theta)
    (used,) = _entries(models[0]).values()  # one program: the call built none of its own
    assert used is first and first.done() and not first.cancelled()
    assert math.isfinite(loss) and res.shape[0] > 0

    # A cancelled one builds in the foreground on its first call.
    loss_c, _ = models[2].residuals(theta)
    assert math.isfinite(loss_c)

    # Built again in the foreground, the same program gives the same residuals: the
    # background changed where it compiled, not what.
    _exported._PROGRAMS.pop(next(iter(_entries(models[0]))))
    monkeypatch.setattr(_exported, "can_build_in_background", lambda: False)
    again = _model_on(context, GRIDS[0])
    again.prepare("residuals")  # refused: nothing queued
    assert _entries(again) == {}
    loss_f, res_f = again.residuals(theta)
    np.testing.assert_array_equal(res_f, res)
    assert loss_f == loss


def test_a_fit_and_its_prediction_use_only_programs_it_prepared(monkeypatch):
    # Every program a fit calls, the numerical check's included, must be the one queued
    # at the start: a prepared program that differed in any key (grid, tolerance,
    # shapes, film) would be built a second time, here, in the foreground. The plots'
    # prediction needs no program of its own: it comes from the fit's Jacobian program.
    monkeypatch.setattr(_exported, "can_build_in_background", lambda: True)
    built_here = []
    original = _exported._build_here
    monkeypatch.setattr(_exported, "_build_here",
                        lambda future, lower: (built_here.append(1), original(future, lower)))
    experiment = fitting.load_experiment(fitting.EXAMPLE)
    # 41 nodes pass the numerical check as they are (a finer grid's Jacobian would be
    # built when the check asks for it, in the foreground).
    result = fitting.fit(experiment, FitSettings(grid_n=41, model="elastic"),
                         keep_prediction=True)
    assert result.grid_n == 41
    assert result.converged and result.numerical_check_passed is not None
    assert built_here == [], f"{len(built_here)} program(s) built outside the background"
    assert set(result.prediction) == {run.name for run in experiment.runs}

    # The same model by the independent route (``predict``: its own program, the same
    # grid and tolerance): the two solve the same discretised equations, so they part
    # only where roundoff moves an adaptive step, by at most the time integration's
    # error at rtol 1e-6 (5e-4 nm measured on the paper scene, docs/numerics.md); 5e-3 nm
    # is ten times that, and 1000 times below the 5 nm the model gap moves over a run.
    fitted = fitting.fitted_experiment(experiment, result)
    again = fitting.predict(fitted, result.young_modulus_Pa, None, result.initial_gap_nm,
                            result.grid_n)
    for name, kept in result.prediction.items():
        sampling, sol, gaps = again[name]
        np.testing.assert_array_equal(kept.sampling.times, sampling.times)
        assert kept.valid.all() and np.all(sol.valid)
        assert np.ptp(kept.central_gap) > 5e-9  # the gap moves: a real comparison
        np.testing.assert_allclose(kept.central_gap, sol.h[:, 0], rtol=0, atol=5e-12)
        np.testing.assert_allclose(kept.gaps, gaps, rtol=0, atol=5e-12)
        np.testing.assert_allclose(kept.force, sol.force, rtol=1e-6, atol=1e-15)  # 1 fN


def test_queued_builds_trace_in_the_order_queued():
    # The fit queues its programs in the order it needs them (the start scan's first),
    # so the tracing thread must take them in that order, not, say, the latest first.
    import threading

    import jax

    release, order = threading.Event(), []

    def lower_as(name, wait=False):
        def lower():
            if wait:
                release.wait(60)
            order.append(name)
            return jax.jit(lambda x: x * 2.0).lower(np.ones(2))
        return lower

    names = ("block", "first", "second", "third")
    keys = [("test-order", name, time.monotonic()) for name in names]
    _exported.program(keys[0], lower_as("block", wait=True), background=True)
    deadline = time.monotonic() + 60
    while not _exported._PROGRAMS[keys[0]].running() and time.monotonic() < deadline:
        time.sleep(0.01)
    for key, name in zip(keys[1:], names[1:]):
        _exported.program(key, lower_as(name), background=True)
    release.set()
    compiled = [_exported.program(key, None) for key in reversed(keys)]  # waits for each
    assert order == list(names)
    assert all(np.allclose(c(np.ones(2)), 2.0) for c in compiled)
    for key in keys:
        _exported._PROGRAMS.pop(key)
