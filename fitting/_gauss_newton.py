"""A Levenberg-Marquardt step as an optax gradient transformation.

With two to a handful of parameters and thousands of residuals, the Jacobian costs a few
forward solves in forward mode, and a Gauss-Newton step on it converges in a few
iterations where plain gradient descent needs hundreds. The step

    delta = -(J^T J + mu diag(J^T J))^{-1} J^T r

is an ``optax.GradientTransformationExtraArgs``: ``update(grads, state, params,
jacobian=J, residuals=r)``; the fit loop raises ``mu`` on a rejected step and lowers it on
an accepted one (``adjust_damping``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax


class LevenbergMarquardtState(NamedTuple):
    damping: jax.Array  # mu, dimensionless


def levenberg_marquardt(initial_damping: float = 1e-3) -> optax.GradientTransformationExtraArgs:
    """The LM step (in the units of the parameters) from the residuals and Jacobian."""

    def init_fn(params):
        del params
        return LevenbergMarquardtState(damping=jnp.asarray(initial_damping))

    def update_fn(updates, state, params=None, *, jacobian, residuals, **extra):
        del updates, params, extra
        jtj = jacobian.T @ jacobian
        scale = jnp.diag(jtj)
        lhs = jtj + state.damping * jnp.diag(jnp.where(scale > 0, scale, 1.0))
        step = -jnp.linalg.solve(lhs, jacobian.T @ residuals)
        return step, state

    return optax.GradientTransformationExtraArgs(init_fn, update_fn)


def adjust_damping(state: LevenbergMarquardtState, accepted: bool) -> LevenbergMarquardtState:
    """Lower mu after an accepted step (toward Gauss-Newton), raise it after a rejected one."""
    factor = 0.3 if accepted else 10.0
    return LevenbergMarquardtState(damping=jnp.clip(state.damping * factor, 1e-9, 1e9))
