"""A Rosenbrock (linearly implicit) diffrax solver for ``M dy/dt = f(t, y)``: Rodas5P.

Why not diffrax's ESDIRK (Kvaerno) solvers here: they solve every implicit stage with
Newton iterations on this dense N ~ 200 system, and were 1.5-20x slower at equal accuracy
(``benchmarks/bench_forward.py``). A Rosenbrock method needs exactly one Jacobian, one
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

Stage solves are ``lax.custom_linear_solve``: the factorisation is never differentiated;
a tangent (or cotangent) of a stage is one more solve with the same factors, its right-hand
side built from the exact ``W`` as a matrix-free product (``M x / c`` minus a
forward-mode product of the vector field). Gradients are still those of the discrete
scheme (they agree with finite differences), but a tangent costs O(N^2) per stage instead
of the O(N^3) of differentiating an LU.

Dense output: Steinebach's continuous extension, order 4, built from the stages only
(no M^-1, so it stays consistent on the algebraic rows of a differential-algebraic
system; a Hermite interpolant, which needs dy/dt, does not), so save times need not be
step ends:

    y(t0 + theta h) = (1 - theta) y0 + theta (y1 + (1 - theta) (k1 + theta (k2 + theta k3))),
    k_j = sum_i H_ji u_i.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .linalg import dense_factor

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
# Square tables, row i the coefficients of stage i (zero beyond the diagonal).
_A_FULL = tuple((0.0,) * 8 if i == 0 else _A[i - 1] + (0.0,) * (8 - i) for i in range(8))
_C_FULL = tuple((0.0,) * 8 if i == 0 else _C[i - 1] + (0.0,) * (8 - i) for i in range(8))
# Continuous extension, k_j = sum_i H_ji u_i (Steinebach 2023, the same numbers as the
# Rodas5P tableau of Julia's OrdinaryDiffEq); checked to be fourth order in
# tests/test_solver.py.
_H = (
    (25.948786856663858, -2.5579724845846235, 10.433815404888879, -2.3679251022685204,
     0.524948541321073, 1.1241088310450404, 0.4272876194431874, -0.17202221070155493),
    (-9.91568850695171, -0.9689944594115154, 3.0438037242978453, -24.495224566215796,
     20.176138334709044, 15.98066361424651, -6.789040303419874, -6.710236069923372),
    (11.419903575922262, 2.8879645146136994, 72.92137995996029, 80.12511834622643,
     -52.072871366152654, -59.78993625266729, -0.15582684282751913, 4.883087185713722),
)


def _combine(base, coeffs, vectors):
    """``base + sum_j coeffs[j] vectors[j]`` over the nonzero coefficients (None if empty)."""
    out = base
    for coeff, vec in zip(coeffs, vectors):
        if coeff != 0.0:
            out = coeff * vec if out is None else out + coeff * vec
    return out


def _stage_solver(mass, mass_matvec, f, t, y, c, factor):
    """``b -> (M/c - J)^-1 b`` whose derivatives come from the exact operator, not from
    the factorisation (see the module docstring)."""
    solve, solve_t = factor(mass, f, t, y, c)

    def matvec(x):
        return mass_matvec(x) / c - jax.jvp(lambda yy: f(t, yy), (y,), (x,))[1]

    return lambda b: jax.lax.custom_linear_solve(
        matvec, b, solve=lambda _, rhs: solve(rhs),
        transpose_solve=lambda _, rhs: solve_t(rhs))


class Rodas5PInterpolation(diffrax.AbstractLocalInterpolation):
    """Rodas5P's continuous extension on one step (order 4); ``k`` has shape (3, n)."""

    t0: jax.Array
    t1: jax.Array
    y0: jax.Array
    y1: jax.Array
    k: jax.Array

    def _at(self, t):
        span = self.t1 - self.t0
        theta = jnp.where(span == 0, 0.0, (t - self.t0) / jnp.where(span == 0, 1.0, span))
        one = 1.0 - theta
        k1, k2, k3 = self.k
        return one * self.y0 + theta * (self.y1 + one * (k1 + theta * (k2 + theta * k3)))

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is None:
            return self._at(t0)
        return self._at(t1) - self._at(t0)


class Rodas5P(diffrax.AbstractAdaptiveSolver):
    """Rodas5P for ``M dy/dt = f(t, y)``: the ``ODETerm`` gives f, ``mass`` gives M.

    M may be singular (differential-algebraic systems); ``mass_matvec`` (default
    ``mass @ x``) applies it. ``factor(mass, f, t, y, c)``
    factors ``M/c - J`` (J = df/dy at (t, y)) and returns (solve, transpose solve): one
    dense LU by default, or a model's own structured factorisation. ``unroll_stages``
    writes the eight stages as straight-line code (faster steps) instead of a loop
    (faster compile); see ``SolverOptions.unroll_stages``.
    """

    mass: jax.Array  # (n, n)
    factor: object = dense_factor
    mass_matvec: object = None  # x -> M @ x, where M has structure worth using
    unroll_stages: bool = eqx.field(static=True, default=False)
    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = Rodas5PInterpolation

    def order(self, terms):
        return 5

    def error_order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        h = t1 - t0
        dtype = y0.dtype

        def f(t, y):
            return terms.vf(t, y, args)

        f_t = jax.jvp(lambda t: f(t, y0), (t0,), (jnp.ones_like(t0),))[1]
        mass = self.mass.astype(dtype)
        mass_matvec = self.mass_matvec or (lambda x: mass @ x)
        solve = _stage_solver(mass, mass_matvec, f, t0, y0, h * _GAMMA[0], self.factor)
        if self.unroll_stages:
            stages = self._stages_unrolled(f, mass_matvec, t0, h, y0, f_t, solve)
        else:
            stages = self._stages_scanned(f, mass_matvec, t0, h, y0, f_t, solve)
        y1 = _combine(y0, _M_SOL, stages)
        y_err = stages[-1]  # = sum (m - m^) u with m^ - m = e_8
        k = jnp.stack([_combine(None, row, stages) for row in _H])
        dense_info = dict(y0=y0, y1=y1, k=k)
        return y1, y_err, dense_info, None, diffrax.RESULTS.successful

    @staticmethod
    def _stages_unrolled(f, mass_matvec, t0, h, y0, f_t, solve):
        """The eight stages as straight-line code, each summing only the tableau's
        nonzero terms: the factors stay in the layout LAPACK gave them."""
        stages = []
        for i in range(len(_ALPHA)):
            rhs = f(t0 + _ALPHA[i] * h, _combine(y0, _A_FULL[i][:i], stages))
            c_i = _combine(None, _C_FULL[i][:i], stages)
            if c_i is not None:
                rhs = rhs + mass_matvec(c_i) / h
            if _GAMMA[i] != 0.0:
                rhs = rhs + (_GAMMA[i] * h) * f_t
            stages.append(solve(rhs))
        return stages

    @staticmethod
    def _stages_scanned(f, mass_matvec, t0, h, y0, f_t, solve):
        """The eight stages as a ``lax.scan``: an eighth of the code to compile, but
        the factors cross a loop boundary (XLA copies them into its default layout) and
        every stage does dense 8-row products."""
        dtype = y0.dtype
        a, c = jnp.asarray(_A_FULL, dtype), jnp.asarray(_C_FULL, dtype) / h
        alpha, gamma = jnp.asarray(_ALPHA, dtype), jnp.asarray(_GAMMA, dtype)

        def stage(stages, i):
            rhs = (f(t0 + alpha[i] * h, y0 + a[i] @ stages) + mass_matvec(c[i] @ stages)
                   + (gamma[i] * h) * f_t)
            return stages.at[i].set(solve(rhs)), None

        stages, _ = jax.lax.scan(stage, jnp.zeros((len(_ALPHA),) + y0.shape, dtype),
                                 jnp.arange(len(_ALPHA)))
        return list(stages)
