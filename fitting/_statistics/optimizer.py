"""A bounded Levenberg-Marquardt step as an optax transformation, and the loop around it.

With a handful of parameters and thousands of residuals, the Jacobian costs a few forward
solves in forward mode, and a Gauss-Newton step on it converges in a few iterations where
plain gradient descent needs hundreds. The step, on the free set F,

    delta_F = -(J_F^T J_F + mu diag(J_F^T J_F))^{-1} J_F^T r,

is then limited per component by each parameter's own trust radius and projected onto
the bounds, so a bound (tau = 0) is reached exactly. A parameter on a bound whose gradient
points outward is held there (the active set) and the others are solved without it, as in
scipy's bounded least squares. ``mu`` falls after an accepted step and rises after a
rejected one (``adjust_damping``).

The transformation works on numpy arrays: its linear algebra is a few parameters wide,
and as eager JAX operations it compiled dozens of tiny programs per process (a warm
`fit-modulus --example` compiled 93 programs, 87 of them such, with its bookkeeping),
against microseconds in numpy. The Jacobian it consumes comes from the compiled
forward-mode program (``fitting._residuals.model``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import numpy as np
import optax


# nm: the smallest noise the convergence test assumes.
SIGMA_FLOOR_NM = 1e-3
# Converged also when the loss fell by less than FLAT_CHI2 sigma^2 over this many steps.
FLAT_CHI2, STALL_ITERATIONS = 1e-3, 4


class LevenbergMarquardtState(NamedTuple):
    damping: np.ndarray  # mu, dimensionless


def active_set(params, grad, lower, upper, tol: float = 0.0):
    """Parameters held on a bound: on it (within ``tol``) with the gradient pointing out."""
    params, grad = np.asarray(params), np.asarray(grad)
    return ((params <= lower + tol) & (grad > 0)) | ((params >= upper - tol) & (grad < 0))


def reduced_solve(matrix, rhs, free):
    """Solve ``matrix x = rhs`` on the free components; the others are 0."""
    both = free[:, None] & free[None, :]
    a = np.where(both, matrix, 0.0) + np.diag(np.where(free, 0.0, 1.0))
    return np.linalg.solve(a, np.where(free, rhs, 0.0))


def bounded_levenberg_marquardt(lower, upper, trust_radius: Callable | None = None,
                                initial_damping: float = 1e-3
                                ) -> optax.GradientTransformationExtraArgs:
    """The bounded LM step: ``update(grads, state, params, jacobian=J, residuals=r)``.

    ``grads`` is ``J^T r`` (half the gradient of the sum of squares); ``trust_radius``
    maps params to the largest allowed |step| of each component (None: unlimited).
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)

    def init_fn(params):
        del params
        return LevenbergMarquardtState(damping=np.asarray(initial_damping))

    def update_fn(updates, state, params=None, *, jacobian, residuals, **extra):
        del extra
        grad, jacobian = np.asarray(updates), np.asarray(jacobian)
        params = np.asarray(params)
        jtj = jacobian.T @ jacobian
        scale = np.diag(jtj)
        lhs = jtj + state.damping * np.diag(np.where(scale > 0, scale, 1.0))
        free = ~active_set(params, grad, lower, upper)
        step = reduced_solve(lhs, -grad, free)
        if trust_radius is not None:
            limit = np.asarray(trust_radius(params))
            step = np.clip(step, -limit, limit)
        step = np.clip(params + step, lower, upper) - params
        return step, state

    return optax.GradientTransformationExtraArgs(init_fn, update_fn)


def adjust_damping(state: LevenbergMarquardtState, accepted: bool) -> LevenbergMarquardtState:
    """Lower mu after an accepted step (toward Gauss-Newton), raise it after a rejected one."""
    factor = 0.3 if accepted else 10.0
    return LevenbergMarquardtState(damping=np.clip(state.damping * factor, 1e-9, 1e9))


@dataclasses.dataclass
class Minimum:
    """Where the loop stopped, and how."""

    theta: np.ndarray
    loss: float  # nm^2
    residuals: np.ndarray  # (R*P,) nm, padding included (zero)
    jacobian: np.ndarray  # (R*P, n_theta)
    iterations: int
    converged: bool
    reason: str
    history: list


def with_offset(evaluate, offset):
    """``evaluate`` with the fixed vector ``offset`` (R*P,) added to every residual vector
    (a defect correction); a failed evaluation stays failed."""

    def evaluated(theta):
        loss, res, jac = evaluate(theta)
        if not math.isfinite(loss):
            return loss, res, jac
        res = res + offset
        return float(res @ res), res, jac

    return evaluated


def gauss_newton_step(jac, res, lower, upper, theta):
    """The undamped bounded Gauss-Newton step and the free set (numpy)."""
    grad = jac.T @ res
    free = ~np.asarray(active_set(theta, grad, lower, upper))
    jtj = jac.T @ jac
    step = np.zeros_like(theta)
    if np.any(free):
        try:
            step[free] = -np.linalg.solve(jtj[np.ix_(free, free)], grad[free])
        except np.linalg.LinAlgError:
            step[free] = np.nan
    return step, free


def standard_errors(jac, sigma2, free):
    """Gauss-Newton standard errors of the free parameters (those held on a bound: 0)."""
    se = np.zeros(jac.shape[1])
    if np.any(free):
        jf = jac[:, free]
        try:
            cov = sigma2 * np.linalg.inv(jf.T @ jf)
            se[free] = np.sqrt(np.clip(np.diag(cov), 0.0, np.inf))
        except np.linalg.LinAlgError:
            se[free] = np.inf
    return se


def minimise(evaluate, theta, lower, upper, trust_radius, *, dof: int, step_tolerance: float,
             max_iterations: int, say, describe, offset=None, noise_nm=None) -> Minimum:
    """Bounded LM from ``theta`` until the Gauss-Newton step of every free parameter is
    below ``step_tolerance`` of its standard error (the data's own resolution).

    ``evaluate(theta) -> (loss, r, J)``; ``offset`` (R*P,) is added to every residual
    vector (a fixed defect correction); ``noise_nm``, when known, sets the standard errors
    of that test (else the residuals do).
    """
    evaluated = evaluate if offset is None else with_offset(evaluate, offset)

    theta = np.clip(np.asarray(theta, dtype=float), lower, upper)
    optimizer = bounded_levenberg_marquardt(lower, upper, trust_radius)
    state = optimizer.init(theta)
    loss, res, jac = evaluated(theta)
    if not math.isfinite(loss):
        return Minimum(theta, loss, res, jac, 0, False,
                       "the forward model failed at the start values", [loss])
    history = [loss]
    say(f"iter   0  {describe(theta, loss)}")
    converged, reason = False, f"stopped after max_iterations = {max_iterations}"
    iterations, rejected_in_row = 0, 0
    while iterations < max_iterations:
        step, free = gauss_newton_step(jac, res, lower, upper, theta)
        # Noise-free data would make every standard error (and so the tolerance) zero:
        # the floor is far below any interferometer's resolution.
        sigma2 = max(noise_nm**2 if noise_nm is not None else loss / max(dof, 1),
                     SIGMA_FLOOR_NM**2)
        se = standard_errors(jac, sigma2, free)
        if np.all(np.isfinite(step)) and np.all(np.abs(step) <= step_tolerance * se):
            converged, reason = True, (f"Gauss-Newton step below {step_tolerance:g} of every "
                                       "standard error")
            break
        # A direction the data barely constrain can leave the Gauss-Newton step large
        # while the loss no longer moves beyond the solver's noise. Within FLAT_CHI2 of
        # the lowest loss, every parameter is within sqrt(FLAT_CHI2) ~ 0.03 standard
        # errors of it (quadratic model): as converged as the data can tell.
        if len(history) > STALL_ITERATIONS and (
                history[-STALL_ITERATIONS - 1] - loss < FLAT_CHI2 * sigma2):
            converged, reason = True, (f"the loss fell by less than {FLAT_CHI2:g} chi^2 over "
                                       f"{STALL_ITERATIONS} steps: flat to within the solver's "
                                       "noise")
            break
        iterations += 1
        update, state = optimizer.update(jac.T @ res, state, theta, jacobian=jac,
                                         residuals=res)
        trial = theta + update
        t_loss, t_res, t_jac = evaluated(trial)
        accepted = math.isfinite(t_loss) and t_loss <= loss
        state = adjust_damping(state, accepted)
        history.append(min(loss, t_loss) if math.isfinite(t_loss) else loss)
        if accepted:
            theta, loss, res, jac = trial, t_loss, t_res, t_jac
            rejected_in_row = 0
            say(f"iter {iterations:3d}  {describe(theta, loss)}")
        else:
            rejected_in_row += 1
            why = "solver failed" if not math.isfinite(t_loss) else "loss rose"
            say(f"iter {iterations:3d}  step rejected ({why}); damping "
                f"{float(state.damping):.1e}")
            if rejected_in_row >= 8:
                reason = ("eight rejected steps in a row: the loss is flatter than the "
                          "solver's noise here; tighten the solver tolerance (rtol)")
                break
    return Minimum(theta, loss, res, jac, iterations, converged, reason, history)
