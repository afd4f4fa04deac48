"""A Rosenbrock (linearly implicit) diffrax solver for ``M dy/dt = f(t, y)``: Rodas5P.

Why not diffrax's ESDIRK (Kvaerno) solvers here: they solve every implicit stage with
Newton iterations, and on this dense N ~ 200 system a step cost ~3 ms against the 0.6 ms
that one Jacobian and one LU take. A Rosenbrock method needs exactly one Jacobian, one
LU factorisation and one triangular solve per stage per step, no iterations, and Rodas5P
is stiffly accurate and L-stable (order 5, embedded order 4), suited to the singular-
perturbation character of the EHD system near the rigid limit.

The mass matrix M is constant (per solve) and may be singular: Rodas methods are built
for index-1 differential-algebraic systems, which is what the EHD system becomes near the
rigid limit (and what the Kelvin-Voigt film is, its pressure being algebraic).
Transformed form (Hairer & Wanner II, IV.7 and VI.4), with W = M/(h gamma) - J:

    W u_i = f(t0 + alpha_i h, y0 + sum_j a_ij u_j) + M sum_j (c_ij / h) u_j
            + gamma_i h f_t,
    y1 = y0 + sum_i m_i u_i,   error = sum_i (m_i - m^_i) u_i.

Coefficients: G. Steinebach, "Construction of Rosenbrock-Wanner method Rodas5P and
numerical benchmarks within the Julia Differential Equations package", BIT 63, 27 (2023).

The Jacobian is differentiated like everything else, so gradients (forward or reverse)
are those of the discrete scheme and agree with finite differences.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx

import diffrax
import jax

_A = (
    (3.0,),
    (2.849394379747939, 0.45842242204463923),
    (-6.954028509809101, 2.489845061869568, -10.358996098473584),
    (2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641),
    (-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
     0.030198172008377946),
    (-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
     0.030198172008377946, 1.0),
    (-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256,
     0.030198172008377946, 1.0, 1.0),
)
_C = (
    (-14.155112264123755,),
    (-17.97296035885952, -2.859693295451294),
    (147.12150275711716, -1.41221402718213, 71.68940251302358),
    (165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306),
    (24.854864614690072, -3.0009227002832186, 47.4931110020768, 5.5814197821558125,
     -0.6610691825249471),
    (30.91273214028599, -3.1208243349937974, 77.79954646070892, 34.28646028294783,
     -19.097331116725623, -28.087943162872662),
    (37.80277123390563, -3.2571969029072276, 112.26918849496327, 66.9347231244047,
     -40.06618937091002, -54.66780262877968, -9.48861652309627),
)
_ALPHA = (0.0, 0.6358126895828704, 0.4095798393397535, 0.9769306725060716,
          0.4288403609558664, 1.0, 1.0, 1.0)
_GAMMA = (0.21193756319429014, -0.42387512638858027, -0.3384627126235924,
          1.8046452872882734, 2.325825639765069, 0.0, 0.0, 0.0)
# Rodas5P is stiffly accurate: y1 is the last internal stage value plus u_7, and the
# embedded solution adds u_8, so the error estimate is u_8 itself.
_M_SOL = (*_A[-1], 0.0)
_M_ERR = (*_A[-1], 1.0)


def dense_stage_solver(mass, f, t, y, c):
    """Solve with ``W = M/c - df/dy`` by one dense LU (the generic choice)."""
    jac = jax.jacfwd(lambda yy: f(t, yy))(y)
    lu = jax.scipy.linalg.lu_factor(mass / c - jac)
    return lambda rhs: jax.scipy.linalg.lu_solve(lu, rhs)


class _AbstractRodas5P(diffrax.AbstractAdaptiveSolver):
    """Rodas5P for ``M dy/dt = f(t, y)``: the ``ODETerm`` gives f, ``mass`` gives M.

    ``_stage_solve(mass, f, t, y, c)`` returns a function solving ``(M/c - J) x = b``
    with J = df/dy at (t, y): one dense LU, or a model's own structured solve.
    """

    mass: eqx.AbstractVar[jax.Array]  # (n, n)

    @abc.abstractmethod
    def _stage_solve(self, mass, f, t, y, c): ...
    term_structure: ClassVar = diffrax.AbstractTerm

    def order(self, terms):
        return 5

    def error_order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    @abc.abstractmethod
    def _dense_info(self, f, t1, y0, y1, f0, h) -> dict: ...

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        h = t1 - t0
        dtype = y0.dtype

        def f(t, y):
            return terms.vf(t, y, args)

        f0 = f(t0, y0)
        f_t = jax.jacfwd(lambda t: f(t, y0))(t0)
        mass = self.mass.astype(dtype)
        solve = self._stage_solve(mass, f, t0, y0, h * _GAMMA[0])
        stages = []
        for i in range(len(_ALPHA)):
            if i == 0:
                rhs = f0 + (_GAMMA[0] * h) * f_t
            else:
                y_i = y0 + sum(a * u for a, u in zip(_A[i - 1], stages))
                rhs = (f(t0 + _ALPHA[i] * h, y_i)
                       + mass @ sum((c / h) * u for c, u in zip(_C[i - 1], stages))
                       + (_GAMMA[i] * h) * f_t)
            stages.append(solve(rhs))
        y1 = y0 + sum(m * u for m, u in zip(_M_SOL, stages) if m != 0.0)
        y_err = stages[-1]  # = sum (m - m^) u with m^ - m = e_8
        dense_info = self._dense_info(f, t1, y0, y1, f0, h)
        return y1, y_err, dense_info, None, diffrax.RESULTS.successful


class Rodas5P(_AbstractRodas5P):
    """Rodas5P for a possibly singular M (differential-algebraic systems).

    Dense output is linear between steps, so save times must be step ends (a Hermite
    interpolant needs dy/dt = M^-1 f, singular or ill-conditioned here: see
    ``_integrate._solver_for``): pass them as the step
    controller's ``step_ts``.
    """

    mass: jax.Array
    stage_solver: object = dense_stage_solver  # (mass, f, t, y, c) -> solve
    interpolation_cls: ClassVar = diffrax.LocalLinearInterpolation

    def _stage_solve(self, mass, f, t, y, c):
        return self.stage_solver(mass, f, t, y, c)

    def _dense_info(self, f, t1, y0, y1, f0, h):
        return dict(y0=y0, y1=y1)
