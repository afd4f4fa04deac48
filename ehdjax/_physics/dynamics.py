"""The coupled sphere-fluid-film dynamics each film model implies: ``M dy/dt = f(t, y)``.

Each system carries only the state its physics needs (nondimensional, see ``scales``):

- ``RigidDynamics``: one scalar, the central gap x0 (Reynolds' theory, no matrix).
- ``ElasticDynamics``: the pressure at the grid nodes. With the film compliance
  ``C = lam M`` (M the influence matrix) and spring compliance ``sigma``,
  ``h = x00 - v d(t) + g r^2 + B p`` with ``B = C + sigma 1 a^T`` a constant matrix, so
  ``B dp/dt = A(h) p + v V(t)``: an ODE with a constant mass matrix.
- ``ViscoelasticDynamics`` (Kelvin-Voigt): the pressure and the deflection w
  (``w + tau dw/dt = C p``), a differential-algebraic system.

M is constant per solve; ``d(t)`` is the motor travel (``motion``). ``factor`` gives the
integrator the structured factorisation of ``M/c - J``, with the integrator's own LU
(``lu_of``) handed in.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import lubrication as lub
from .grid import RadialGrid
from .motion import Spring
from .scales import Groups


class Fields(eqx.Module):
    """Nondimensional fields of one state: h, p, w of shape (N,), x0 and F scalars."""

    h: jax.Array
    p: jax.Array
    w: jax.Array
    x0: jax.Array
    force: jax.Array


class AbstractDynamics(eqx.Module):
    """A nondimensional system ``M dy/dt = f(t, y)`` with the fields of each state.

    M (``mass_matrix``) is constant during a solve. Where it is singular
    (``algebraic = True``: some unknowns are fixed by constraints, not by rates), only
    a method for differential-algebraic systems (Rodas5P) can integrate it.
    """

    grid: eqx.AbstractVar[RadialGrid]
    algebraic: eqx.AbstractClassVar[bool]

    @abc.abstractmethod
    def initial_state(self) -> jax.Array: ...

    @abc.abstractmethod
    def mass_matrix(self) -> jax.Array: ...

    @abc.abstractmethod
    def implicit_rhs(self, t, y) -> jax.Array: ...

    @abc.abstractmethod
    def fields(self, t, y) -> Fields: ...

    def min_gap(self, t, y):
        return jnp.min(self.fields(t, y).h)

    def factor(self, mass, f, t, y, c, lu_of):
        """Factor ``M/c - df/dy`` at (t, y): (solve, transpose solve). ``lu_of`` is the
        integrator's factorisation (a square matrix -> an object with ``solve`` and
        ``solve_t``), handed in so that the physics imports no solver. Dense by default:
        one LU of the forward-mode Jacobian; models with structure supply their own."""
        jac = jax.jacfwd(lambda yy: f(t, yy))(y)
        lu = lu_of(mass / c - jac)
        return lu.solve, lu.solve_t

    def mass_matvec(self, x):
        """``M @ x``; dense by default."""
        return self.mass_matrix() @ x


def force_weights(grid: RadialGrid) -> np.ndarray:
    """``F = a . p_free``; with the matched far field the outer tail adds ``pi r_max^2 p_N``."""
    a = grid.force_weights.copy()
    if grid.far_field == "matched":
        a[-1] += np.pi * grid.r[-1] ** 2
    return a[: grid.n_free]


def full_pressure(grid: RadialGrid, p_free):
    """Pressure at all N nodes (the pinned outer node is zero for zero_pressure)."""
    if grid.n_free == grid.n:
        return p_free
    return jnp.concatenate([p_free, jnp.zeros((grid.n - grid.n_free,))])


class RigidDynamics(AbstractDynamics):
    """State: the central gap x0 (one scalar). ``dx0/dt = -(8/pi) F x0``."""

    grid: RadialGrid = eqx.field(static=True)
    spring: Spring
    groups: Groups
    algebraic: ClassVar[bool] = False

    def initial_state(self):
        return jnp.reshape(self.spring.x00, (1,))

    def mass_matrix(self):
        return jnp.eye(1)

    def implicit_rhs(self, t, y):
        x0 = y[0]
        force = self.spring.force(t, x0)
        # F = c (-dx0/dt) / x0, c = pi/8 in value (Groups.rigid_drag).
        return jnp.reshape(-force * x0 / self.groups.rigid_drag, (1,))

    def fields(self, t, y):
        x0 = y[0]
        h = x0 + self.groups.geometry * jnp.asarray(self.grid.r) ** 2
        v = -self.implicit_rhs(t, y)[0]
        return Fields(h=h, p=self.groups.rigid_pressure * v / h**2, w=jnp.zeros_like(h),
                      x0=x0, force=self.spring.force(t, x0))


def _spring_gap(grid, spring, groups, t, p, w):
    """``h = x0 + g r^2 + w`` with ``x0 = x00 - v d(t) + sigma a . p``; also x0 and F."""
    force = jnp.dot(jnp.asarray(force_weights(grid)), p)
    x0 = spring.x0(t, force)
    return x0 + groups.geometry * jnp.asarray(grid.r) ** 2 + w, x0, force


def _volume_rate(grid, groups, h, p):
    """kappa times the Reynolds operator at the free nodes."""
    return groups.reynolds * lub.gap_rate(grid, h, full_pressure(grid, p), groups.geometry)


class ElasticDynamics(AbstractDynamics):
    """State: the pressure at the free nodes. ``B dp/dt = A(h) p + V(t)``.

    ``B = C + sigma 1 a^T`` (film plus spring compliance) is constant, so this is an ODE
    with a constant mass matrix; B tends to the rank-one spring term as E -> infinity,
    where Rodas5P treats it as the algebraic (Reynolds) limit it becomes.
    """

    grid: RadialGrid = eqx.field(static=True)
    spring: Spring
    groups: Groups
    compliance: jax.Array  # (N, N_free)
    # ``lub.pad_rows(compliance, N_free)``, shape (N_free + 2, N_free): built once per
    # solve for the band products of every step's factorisation.
    padded_compliance: jax.Array
    algebraic: ClassVar[bool] = False

    def initial_state(self):
        return jnp.zeros((self.grid.n_free,))

    def mass_matrix(self):
        a = jnp.asarray(force_weights(self.grid))
        m = self.grid.n_free
        return self.compliance[:m] + self.spring.sigma * jnp.outer(jnp.ones(m), a)

    def mass_matvec(self, x):
        """``B @ x = C x + sigma (a . x) 1`` (C's rows at the free nodes)."""
        a = jnp.asarray(force_weights(self.grid))
        return (self.compliance @ x)[: self.grid.n_free] + self.spring.sigma * jnp.dot(a, x)

    def implicit_rhs(self, t, p):
        h, _, _ = _spring_gap(self.grid, self.spring, self.groups, t, p, self.compliance @ p)
        return _volume_rate(self.grid, self.groups, h, p) + self.spring.drive_velocity(t)

    def fields(self, t, p):
        w = self.compliance @ p
        h, x0, force = _spring_gap(self.grid, self.spring, self.groups, t, p, w)
        return Fields(h=h, p=full_pressure(self.grid, p), w=w, x0=x0, force=force)

    def factor(self, mass, f, t, p, c, lu_of):
        """LU of ``W = M/c - J`` with J assembled from its structure, not by N tangents:

            J = kappa (A(h) + D (C + sigma 1 a^T)),   D = d(gap rate)/dh (tridiagonal),

        since dh/dp = C + sigma 1 a^T = M. Costs O(N^2) besides the LU. M and D C are
        read from the padded compliance, not from ``mass`` and C: XLA gives each array
        one layout for a whole solve, and C's products in the stages want it row-major
        while this sum, written in LAPACK's column-major order, wanted it transposed
        (a transposing copy of C every step, measured in XLA's profile of a solve).
        """
        del mass, f
        grid, sigma = self.grid, self.spring.sigma
        m = grid.n_free
        h, _, _ = _spring_gap(grid, self.spring, self.groups, t, p, self.compliance @ p)
        kappa, g = self.groups.reynolds, self.groups.geometry
        bands = kappa * lub.gap_rate_bands(grid, h, full_pressure(grid, p), g)
        a = jnp.asarray(force_weights(grid))
        cp = self.padded_compliance
        w = ((cp[1: m + 1] + sigma * a[None, :]) / c
             - kappa * lub.operator_matrix(grid, h, g)
             - lub.band_matmul_padded(bands, cp)
             - sigma * jnp.outer(lub.band_matmul(bands, jnp.ones(grid.n)), a))
        lu = lu_of(w)
        return lu.solve, lu.solve_t


class ViscoelasticDynamics(AbstractDynamics):
    """State: (p at the free nodes, w at all nodes). A differential-algebraic system:

        sigma 1 (a . dp/dt) + dw/dt = A(h) p + V(t)     (volume balance, free nodes)
        tau dw/dt = C p - w                              (Kelvin-Voigt film)

    with ``h = 1 - d(t) + sigma a . p + r^2 + w``. The pressure is algebraic except for
    the one direction the spring gives it; as tau -> 0 the film rows become the
    constraint w = C p (the elastic film), which Rodas5P handles without a stiff limit.
    """

    grid: RadialGrid = eqx.field(static=True)
    spring: Spring
    groups: Groups
    compliance: jax.Array  # (N, N_free)
    padded_compliance: jax.Array  # lub.pad_rows(compliance, N_free), see ElasticDynamics
    tau: jax.Array
    algebraic: ClassVar[bool] = True

    def initial_state(self):
        return jnp.zeros((self.grid.n_free + self.grid.n,))

    def mass_matrix(self):
        grid = self.grid
        m, n = grid.n_free, grid.n
        a = jnp.asarray(force_weights(grid))
        top = jnp.concatenate(
            [self.spring.sigma * jnp.outer(jnp.ones(m), a), jnp.eye(m, n)], axis=1)
        bottom = jnp.concatenate([jnp.zeros((n, m)), self.tau * jnp.eye(n)], axis=1)
        return jnp.concatenate([top, bottom], axis=0)

    def mass_matvec(self, x):
        """``M @ [u; v] = [sigma (a . u) 1 + v_free; tau v]``: O(N), not a dense product."""
        m = self.grid.n_free
        u, v = x[:m], x[m:]
        a = jnp.asarray(force_weights(self.grid))
        return jnp.concatenate([self.spring.sigma * jnp.dot(a, u) + v[:m], self.tau * v])

    def implicit_rhs(self, t, y):
        m = self.grid.n_free
        p, w = y[:m], y[m:]
        h, _, _ = _spring_gap(self.grid, self.spring, self.groups, t, p, w)
        volume = _volume_rate(self.grid, self.groups, h, p) + self.spring.drive_velocity(t)
        return jnp.concatenate([volume, self.compliance @ p - w])

    def fields(self, t, y):
        m = self.grid.n_free
        p, w = y[:m], y[m:]
        h, x0, force = _spring_gap(self.grid, self.spring, self.groups, t, p, w)
        return Fields(h=h, p=full_pressure(self.grid, p), w=w, x0=x0, force=force)

    def factor(self, mass, f, t, y, c, lu_of):
        """Factor ``M/c - J`` through the Schur complement of the diagonal film block:
        one (N_free x N_free) LU instead of one of twice the size.

        Blocks of W: W11 = sigma 1 a^T / c - kappa (A + sigma (D 1) a^T),
        W12 = E/c - kappa D (D = d(gap rate)/dh, tridiagonal; E the free-node selector),
        W21 = -C, W22 = beta I with beta = tau/c + 1. So v = (r2 + C u) / beta and
        S u = r1 - W12 r2 / beta with S = W11 + W12 C / beta; transposed,
        S^T u = r1 + C^T r2 / beta and v = (r2 - W12^T u) / beta.
        """
        del mass, f
        grid, sigma = self.grid, self.spring.sigma
        m, n = grid.n_free, grid.n
        p, w = y[:m], y[m:]
        a = jnp.asarray(force_weights(grid))
        h, _, _ = _spring_gap(grid, self.spring, self.groups, t, p, w)
        kappa, g = self.groups.reynolds, self.groups.geometry
        bands = kappa * lub.gap_rate_bands(grid, h, full_pressure(grid, p), g)
        beta = self.tau / c + 1.0
        comp = self.compliance

        def w12(x):  # (n, ...) -> (m, ...)
            return x[:m] / c - lub.band_matmul(bands, x)

        cp = self.padded_compliance
        w12_comp = cp[1: m + 1] / c - lub.band_matmul_padded(bands, cp)  # w12(comp)

        def w12_t(u):  # (m,) -> (n,)
            return full_pressure(grid, u) / c - lub.band_rmatmul(bands, u, n)

        s = (sigma * jnp.outer(jnp.ones(m) / c - lub.band_matmul(bands, jnp.ones(n)), a)
             - kappa * lub.operator_matrix(grid, h, g) + w12_comp / beta)
        lu = lu_of(s)
        beta, comp = jax.lax.stop_gradient(beta), jax.lax.stop_gradient(comp)
        bands = jax.lax.stop_gradient(bands)

        def solve(rhs):
            r1, r2 = rhs[:m], rhs[m:]
            u = lu.solve(r1 - w12(r2) / beta)
            return jnp.concatenate([u, (r2 + comp @ u) / beta])

        def solve_t(rhs):
            r1, r2 = rhs[:m], rhs[m:]
            u = lu.solve_t(r1 + comp.T @ r2 / beta)
            return jnp.concatenate([u, (r2 - w12_t(u)) / beta])

        return solve, solve_t
