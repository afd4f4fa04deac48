"""A Ctrl-C that Python swallows on its way (inside a garbage-collection callback, where
JAX registers one) is remembered and raised again at the next safe point, so a command
never runs on to write its result after the user interrupted it."""

from __future__ import annotations

import argparse
import gc
import signal

import pytest

from ehdjax._commands import environment, output


@pytest.fixture
def remembered(monkeypatch):
    """Our handler installed, the flag clear; both restored after the test."""
    monkeypatch.setattr(environment, "_INTERRUPTED", type(environment._INTERRUPTED)())
    old = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    environment.remember_interrupts()
    yield
    signal.signal(signal.SIGINT, old)


# Python reports the swallowed exception as unraisable: that is the loss this guards.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_swallowed_by_a_gc_callback_is_raised_at_the_next_progress_line(
        remembered):
    assert signal.getsignal(signal.SIGINT) is environment._on_interrupt
    args = argparse.Namespace(quiet=True)
    output.progress(args, "before")  # nothing pending: no exception

    def callback(phase, info):  # as if SIGINT's handler ran inside JAX's gc callback
        if phase == "start":
            environment._on_interrupt(signal.SIGINT, None)

    gc.callbacks.append(callback)
    try:
        gc.collect()  # Python prints "Exception ignored in ..." and goes on
    finally:
        gc.callbacks.remove(callback)
    with pytest.raises(KeyboardInterrupt):
        output.progress(args, "after")  # quiet or not, the interrupt comes back


def test_a_pending_ctrl_c_puts_no_result_in_place(remembered, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with output.atomic_output(out, force=True) as tmp:
            (tmp / "new.txt").write_text("new")
            environment._INTERRUPTED.set()  # swallowed somewhere while writing
    assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
    assert not any(p.name.startswith(".out.partial-") for p in tmp_path.iterdir())


def test_an_ignored_sigint_stays_ignored(monkeypatch):
    # A shell's background job ignores SIGINT; the commands must not turn it back on.
    old = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        environment.remember_interrupts()
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
