"""The trace helper: a second Python process that traces programs for a cold fit.

A fit's first run on a machine spends most of its time tracing its programs in Python,
which one process does on one core at a time (the GIL). ``ehdjax._exported`` starts this
process when three or more queued programs have no artifact yet, and sends it their
recipes (``program(..., recipe=(fn, args))``, pickled: ``fn(*args)`` gives the arguments
of ``exported_lower``). It traces the recipe of lowest rank first (the latest sent among
equals): the caller ranks first what the main process's tracing thread, which takes the
queue from the front, would reach last. It writes each artifact to the cache
(``export_artifact``) under the artifact's lock, and skips one that is on disk or locked
(the main process is tracing it). It compiles nothing and writes nothing else.

It ignores Ctrl-C (the main process handles it and exits, which closes this process's
input) and stops when its input closes. Its output goes nowhere: a recipe that fails
here is simply traced by the main process.
"""

from __future__ import annotations

import itertools
import pickle
import signal
import sys
import threading


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pending: list = []  # (rank, -arrival, recipe, path): the smallest is traced next
    arrivals = itertools.count()
    cond = threading.Condition()
    closed = [False]

    def read() -> None:
        source = sys.stdin.buffer
        while True:
            try:
                message = pickle.load(source)
            except Exception:  # end of input (the main process exited), or garbage
                break
            with cond:
                if message[0] == "trace":
                    _, recipe, path, rank = message
                    pending.append((rank, -next(arrivals), recipe, path))
                elif message[0] == "drop":
                    pending[:] = [item for item in pending if item[3] not in message[1]]
                cond.notify()
        with cond:
            closed[0] = True
            cond.notify()

    threading.Thread(target=read, name="ehdjax-helper-read", daemon=True).start()

    import jax

    jax.config.update("jax_enable_x64", True)
    from ehdjax._exported import export_artifact

    while True:
        with cond:
            while not pending and not closed[0]:
                cond.wait()
            if closed[0]:
                return
            item = min(pending, key=lambda i: i[:2])
            pending.remove(item)
            fn, args = item[2]
        try:
            export_artifact(**fn(*args))
        except Exception:  # the main process traces it itself
            pass


if __name__ == "__main__":
    main()
