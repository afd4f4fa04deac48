"""Solid models of the film and the coupled sphere-fluid-film dynamics each one implies.

Every solid is a final ``eqx.Module``; its ``dynamics`` builds the nondimensional ODE
(state, right-hand side, and the fields h, p, w, x0, F of a state). Each model carries only
the state its physics needs:

- ``Rigid``: one scalar, the central gap x0 (Reynolds' theory, no grid, no matrix).
- ``HalfSpace`` (elastic): the pressure at the grid nodes. With the film compliance
  ``C = lam M`` (M the influence matrix) and spring compliance ``sigma``,
  ``h = 1 - d(t) + r^2 + B p`` with ``B = C + sigma 1 a^T`` a constant matrix, so
  ``dp/dt = B^{-1} (A(h) p + V(t))``: B is inverted once per solve, never per step.
- ``KelvinVoigt``: the deflection w at the nodes and x0 (``w + tau dw/dt = C p``). The
  pressure is then algebraic: it solves ``(A(h) - C/tau) p - dx0/dt = -w/tau`` together with
  the spring law ``a . p = F(x0, t)``, one dense (N+1) solve per evaluation.

Units inside: see ``_scales``. Here ``d(t) = min(t, t_stop)`` is the motor travel and
``V(t) = d'(t)``.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _lubrication as lub
from ._grid import RadialGrid


class Fields(eqx.Module):
    """Nondimensional fields of one state: h, p, w of shape (N,), x0 and F scalars."""

    h: jax.Array
    p: jax.Array
    w: jax.Array
    x0: jax.Array
    force: jax.Array


class MotorTravel(eqx.Module):
    """Nondimensional motor travel d(t) = min(t, t_stop) and velocity V(t) = d'(t)."""

    t_stop: jax.Array | None

    def travel(self, t):
        return t if self.t_stop is None else jnp.minimum(t, self.t_stop)

    def velocity(self, t):
        return 1.0 if self.t_stop is None else jnp.where(t < self.t_stop, 1.0, 0.0)


class Spring(eqx.Module):
    """``x0 = 1 - d(t) + sigma F`` with ``sigma = P L^2 / (k H)`` (nondimensional)."""

    sigma: jax.Array
    motor: MotorTravel

    def x0(self, t, force):
        return 1.0 - self.motor.travel(t) + self.sigma * force

    def force(self, t, x0):
        return (x0 - 1.0 + self.motor.travel(t)) / self.sigma


class AbstractDynamics(eqx.Module):
    """A nondimensional ODE ``dy/dt = rate(t, y)`` with the fields of each state."""

    grid: eqx.AbstractVar[RadialGrid]

    @abc.abstractmethod
    def initial_state(self) -> jax.Array: ...

    @abc.abstractmethod
    def rate(self, t, y) -> jax.Array: ...

    @abc.abstractmethod
    def fields(self, t, y) -> Fields: ...

    def min_gap(self, t, y):
        return jnp.min(self.fields(t, y).h)


class AbstractSolid(eqx.Module):
    """A film model. ``dynamics(scales, grid, spring)`` builds the coupled ODE."""

    @abc.abstractmethod
    def dynamics(self, scales, grid: RadialGrid, spring: Spring) -> AbstractDynamics: ...


class AbstractElastic(AbstractSolid):
    """A linear elastic film: deflection = compliance matrix @ pressure."""

    young_modulus: eqx.AbstractVar[jax.Array]
    poisson_ratio: eqx.AbstractVar[jax.Array]

    @abc.abstractmethod
    def compliance(self, scales, grid: RadialGrid) -> jax.Array:
        """Nondimensional compliance matrix C, shape (N, N_free): w = C @ p_free."""

    def dynamics(self, scales, grid, spring):
        return ElasticDynamics.build(grid, spring, self.compliance(scales, grid))


# --------------------------------------------------------------------------- models


class Rigid(AbstractSolid):
    """Rigid surfaces: Reynolds' ``F = 6 pi eta R^2 (-dx0/dt) / x0`` with the spring law."""

    def dynamics(self, scales, grid, spring):
        return RigidDynamics(grid=grid, spring=spring)


class HalfSpace(AbstractElastic):
    """Elastic half-space. ``young_modulus`` E in Pa, ``poisson_ratio`` nu in [0, 0.5]."""

    young_modulus: jax.Array
    poisson_ratio: jax.Array

    def __init__(self, young_modulus, poisson_ratio=0.5):
        from ._scene import as_parameter, check_poisson

        self.young_modulus = as_parameter(young_modulus, "HalfSpace.young_modulus [Pa]")
        self.poisson_ratio = check_poisson(poisson_ratio, "HalfSpace.poisson_ratio")

    def compliance(self, scales, grid):
        from ._kernel import influence_matrix

        return half_space_factor(self, scales) * jnp.asarray(influence_matrix(grid))


class KelvinVoigt(AbstractSolid):
    """Kelvin-Voigt film: ``w + tau dw/dt = C p`` with ``tau = eta_s / E``.

    ``elastic`` is the film's elastic branch (e.g. ``HalfSpace(E, nu)``) and
    ``solid_viscosity`` eta_s in Pa s (the paper's eta_PDMS).
    """

    elastic: AbstractElastic
    solid_viscosity: jax.Array

    def __init__(self, elastic, solid_viscosity):
        from ._scene import SceneError, as_parameter

        if not isinstance(elastic, AbstractElastic):
            raise SceneError(
                "KelvinVoigt.elastic must be an elastic film such as HalfSpace(E, nu), "
                f"got {type(elastic).__name__}"
            )
        self.elastic = elastic
        self.solid_viscosity = as_parameter(
            solid_viscosity, "KelvinVoigt.solid_viscosity [Pa s]"
        )

    @property
    def young_modulus(self):
        return self.elastic.young_modulus

    @property
    def poisson_ratio(self):
        return self.elastic.poisson_ratio

    def dynamics(self, scales, grid, spring):
        tau = self.solid_viscosity / (self.elastic.young_modulus * scales.time)
        return ViscoelasticDynamics(
            grid=grid, spring=spring, compliance=self.elastic.compliance(scales, grid), tau=tau
        )


def half_space_factor(elastic, scales):
    """``lam = 4 (1 - nu^2) P L / (pi E H)``: the kernel's prefactor in solver units."""
    nu = elastic.poisson_ratio
    return (
        4.0 * (1.0 - nu**2) * scales.pressure * scales.radius
        / (jnp.pi * elastic.young_modulus * scales.gap)
    )


# --------------------------------------------------------------------------- dynamics


def force_weights(grid: RadialGrid) -> np.ndarray:
    """``F = a . p_free``; with the matched far field the outer tail adds ``pi r_max^2 p_N``."""
    a = grid.force_weights.copy()
    if grid.far_field == "matched":
        a[-1] += np.pi * grid.r[-1] ** 2
    return a[: grid.n_free]


def _full(grid: RadialGrid, p_free):
    """Pressure at all N nodes (the pinned outer node is zero for zero_pressure)."""
    if grid.n_free == grid.n:
        return p_free
    return jnp.concatenate([p_free, jnp.zeros((grid.n - grid.n_free,))])


class RigidDynamics(AbstractDynamics):
    grid: RadialGrid = eqx.field(static=True)
    spring: Spring

    def initial_state(self):
        return jnp.ones((1,))

    def rate(self, t, y):
        x0 = y[0]
        force = self.spring.force(t, x0)
        # F = (pi/8) (-dx0/dt) / x0 in solver units.
        return jnp.reshape(-(8.0 / jnp.pi) * force * x0, (1,))

    def fields(self, t, y):
        x0 = y[0]
        r2 = jnp.asarray(self.grid.r) ** 2
        h = x0 + r2
        v = -self.rate(t, y)[0]
        return Fields(h=h, p=v / (8.0 * h**2), w=jnp.zeros_like(h), x0=x0,
                      force=self.spring.force(t, x0))


class ElasticDynamics(AbstractDynamics):
    grid: RadialGrid = eqx.field(static=True)
    spring: Spring
    compliance: jax.Array  # (N, N_free)
    b_inverse: jax.Array  # (N_free, N_free)

    @staticmethod
    def build(grid, spring, compliance):
        a = jnp.asarray(force_weights(grid))
        b = compliance[: grid.n_free] + spring.sigma * jnp.outer(jnp.ones(grid.n_free), a)
        return ElasticDynamics(grid=grid, spring=spring, compliance=compliance,
                               b_inverse=jnp.linalg.inv(b))

    def initial_state(self):
        return jnp.zeros((self.grid.n_free,))

    def _gap(self, t, p):
        force = jnp.dot(jnp.asarray(force_weights(self.grid)), p)
        x0 = self.spring.x0(t, force)
        return x0 + jnp.asarray(self.grid.r) ** 2 + self.compliance @ p, x0, force

    def rate(self, t, p):
        h, _, _ = self._gap(t, p)
        dhdt = lub.gap_rate(self.grid, h, _full(self.grid, p))
        return self.b_inverse @ (dhdt + self.spring.motor.velocity(t))

    def fields(self, t, p):
        h, x0, force = self._gap(t, p)
        return Fields(h=h, p=_full(self.grid, p), w=self.compliance @ p, x0=x0, force=force)


class ViscoelasticDynamics(AbstractDynamics):
    grid: RadialGrid = eqx.field(static=True)
    spring: Spring
    compliance: jax.Array  # (N, N_free)
    tau: jax.Array

    def initial_state(self):
        return jnp.concatenate([jnp.zeros((self.grid.n,)), jnp.ones((1,))])

    def _pressure(self, t, y):
        """Solve for (p, dx0/dt) given (w, x0): one dense (N_free + 1) linear system

            (A(h) - C/tau) p - dx0/dt = -w/tau,    a . p = F(x0, t).

        ``lax.custom_linear_solve`` gives the derivative through the solve from the
        O(N) matrix-free product and the same LU, instead of differentiating a dense
        matrix entry by entry (30x slower for the N-column Jacobian of the integrator).
        """
        grid = self.grid
        w, x0 = y[:-1], y[-1]
        h = x0 + jnp.asarray(grid.r) ** 2 + w
        m = grid.n_free
        a = jnp.asarray(force_weights(grid))
        c_free = self.compliance[:m]

        def matvec(z):
            p, dx0 = z[:m], z[m]
            rows = lub.gap_rate(grid, h, _full(grid, p)) - c_free @ p / self.tau - dx0
            return jnp.concatenate([rows, jnp.reshape(jnp.dot(a, p), (1,))])

        top = jnp.concatenate(
            [lub.operator_matrix(grid, h) - c_free / self.tau, -jnp.ones((m, 1))], axis=1)
        bottom = jnp.concatenate([a, jnp.zeros((1,))])[None, :]
        lu = jax.scipy.linalg.lu_factor(
            jax.lax.stop_gradient(jnp.concatenate([top, bottom], axis=0)))

        def solve(_, rhs):
            return jax.scipy.linalg.lu_solve(lu, rhs)

        def transpose_solve(_, rhs):
            return jax.scipy.linalg.lu_solve(lu, rhs, trans=1)

        rhs = jnp.concatenate([-w[:m] / self.tau, jnp.reshape(self.spring.force(t, x0), (1,))])
        sol = jax.lax.custom_linear_solve(matvec, rhs, solve, transpose_solve)
        return h, sol[:m], sol[m]

    def rate(self, t, y):
        w = y[:-1]
        _, p, dx0 = self._pressure(t, y)
        dw = (self.compliance @ p - w) / self.tau
        return jnp.concatenate([dw, jnp.reshape(dx0, (1,))])

    def fields(self, t, y):
        h, p, _ = self._pressure(t, y)
        x0 = y[-1]
        return Fields(h=h, p=_full(self.grid, p), w=y[:-1], x0=x0,
                      force=self.spring.force(t, x0))
