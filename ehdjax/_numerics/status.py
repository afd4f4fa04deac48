"""Run status codes and their messages (numpy only: the commands read them without JAX)."""

from __future__ import annotations

import numpy as np

STATUS_MESSAGES = {
    0: "finished",
    1: "stopped: the minimum gap fell below the floor (min_gap)",
    2: "stopped: the step limit (max_steps) was reached",
    3: "stopped: the implicit solver failed (step size fell too small or Newton diverged)",
}


def status_message(status, t_final) -> str:
    """Human-readable status; arrays of lanes give one line per lane (t_final in s)."""
    status = np.asarray(status)
    t_final = np.asarray(t_final)
    if status.ndim == 0:
        text = STATUS_MESSAGES[int(status)]
        return text if int(status) == 0 else f"{text} at t = {float(t_final):.6g} s"
    return "\n".join(status_message(s, t) for s, t in zip(status, t_final))
