"""Solid models of the film and the coupled sphere-fluid-film dynamics each one implies.

Every solid is a final ``eqx.Module``; its ``dynamics`` builds the nondimensional ODE
(state, right-hand side, and the fields h, p, w, x0, F of a state). Each model carries only
the state its physics needs:

- ``Rigid``: one scalar, the central gap x0 (Reynolds' theory, no grid, no matrix).
- ``HalfSpace`` (elastic): the pressure at the grid nodes. With the film compliance
  ``C = lam M`` (M the influence matrix) and spring compliance ``sigma``,
  ``h = x00 - v d(t) + g r^2 + B p`` with ``B = C + sigma 1 a^T`` a constant matrix, so
  ``B dp/dt = A(h) p + v V(t)``: an ODE with a constant mass matrix.
- ``KelvinVoigt``: the pressure and the deflection w (``w + tau dw/dt = C p``), a
  differential-algebraic system (see ``ViscoelasticDynamics``).

Each system is ``M dy/dt = f(t, y)`` with M constant per solve. Units inside: see
``_scales``; ``d(t)`` is the motor travel (``MotorTravel``: ``min(t, t_stop)``;
``ScheduleTravel``: segments of constant velocity) and ``V(t) = d'(t)``.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _lubrication as lub
from ._grid import RadialGrid
from ._scales import Groups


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

    def jump_times(self):
        """Times (nondimensional) where the velocity steps: integrator step ends."""
        return None if self.t_stop is None else jnp.reshape(self.t_stop, (1,))


class ScheduleTravel(eqx.Module):
    """A motor program of S segments of constant velocity, then at rest (nondimensional).

    ``ends`` (S,): the segments' end times, increasing; ``velocities`` (S,): each
    segment's velocity (approach positive). The travel is continuous and piecewise
    linear; each segment end is a jump of the velocity, so an integrator step end.
    """

    ends: jax.Array
    velocities: jax.Array

    def _starts(self):
        return jnp.concatenate([jnp.zeros(1, self.ends.dtype), self.ends[:-1]])

    def travel(self, t):
        starts = self._starts()
        return jnp.sum(self.velocities * jnp.clip(t - starts, 0.0, self.ends - starts))

    def velocity(self, t):
        # Each segment owns its end instant (left-continuous): diffrax steps to just
        # before a jump and on from just after it, so only a run that ends exactly at a
        # segment end evaluates there, and it must see the segment it was in.
        starts = self._starts().at[0].set(-jnp.inf)
        inside = (t > starts) & (t <= self.ends)
        return jnp.sum(jnp.where(inside, self.velocities, 0.0))

    def jump_times(self):
        return self.ends


class Oscillation(eqx.Module):
    """A sinusoidal motor travel ``a sin(omega t)`` (nondimensional: ``a`` in units of the
    gap scale H, ``omega`` in radians per time unit ``h00 / V``), added to the schedule."""

    amplitude: jax.Array
    omega: jax.Array

    def travel(self, t):
        return self.amplitude * jnp.sin(self.omega * t)

    def velocity(self, t):
        return self.amplitude * self.omega * jnp.cos(self.omega * t)


class Spring(eqx.Module):
    """``x0 = x00 - v d(t) - d_osc(t) + sigma F`` with ``sigma = P L^2 / (k H)``
    (nondimensional).

    ``x00`` and ``v`` are the initial gap and motor velocity groups (1 in value);
    ``oscillation`` (None: none, the same program as before it existed) adds a sinusoidal
    travel ``d_osc`` of the motor on top of the approach/stop schedule.
    """

    sigma: jax.Array
    motor: MotorTravel | ScheduleTravel
    x00: jax.Array
    v: jax.Array
    oscillation: Oscillation | None = None

    def travel(self, t):
        """The motor's travel in units of H (approach positive)."""
        d = self.v * self.motor.travel(t)
        return d if self.oscillation is None else d + self.oscillation.travel(t)

    def x0(self, t, force):
        return self.x00 - self.travel(t) + self.sigma * force

    def force(self, t, x0):
        return (x0 - self.x00 + self.travel(t)) / self.sigma

    def drive_velocity(self, t):
        u = self.v * self.motor.velocity(t)
        return u if self.oscillation is None else u + self.oscillation.velocity(t)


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

    def factor(self, mass, f, t, y, c):
        """Factor ``M/c - df/dy`` at (t, y): (solve, transpose solve). Dense by default."""
        from ._rosenbrock import dense_factor  # here: reading a scene needs no diffrax

        return dense_factor(mass, f, t, y, c)

    def mass_matvec(self, x):
        """``M @ x``; dense by default."""
        return self.mass_matrix() @ x


class AbstractSolid(eqx.Module):
    """A film model. ``dynamics(scales, groups, grid, spring)`` builds the coupled system;
    ``complex_compliance(scales, grid, omega)`` its linear response at a frequency."""

    @abc.abstractmethod
    def dynamics(self, scales, groups, grid: RadialGrid, spring: Spring) -> AbstractDynamics: ...

    # The linear response at a frequency, the interface of every linear (visco)elastic
    # film (``ehdjax.response``): w_hat = compliance_factor(omega) * compliance_matrix @
    # p_hat. The factor carries the frequency and the moduli (proportional to
    # 1 / E*(omega), the complex modulus); the matrix is the film's spatial response,
    # the same at every frequency, so the response factors it once per grid and gap. A
    # new viscoelastic model implements ``compliance_factor`` (and inherits its elastic
    # branch's matrix).

    def compliance_factor(self, scales, omega):
        """Complex scalar (traced) in front of ``compliance_matrix`` at angular frequency
        ``omega`` (nondimensional: radians per ``scales.time``)."""
        raise NotImplementedError(
            f"{type(self).__name__} has no complex compliance (ehdjax.response needs one)")

    def compliance_matrix(self, scales, grid: RadialGrid):
        """The real (N, N_free) spatial part of the complex compliance: numpy where it is
        a constant of the grid and the film's concrete shape parameters, a JAX array
        where it depends on a traced value; None for a film that does not deflect."""
        raise NotImplementedError(
            f"{type(self).__name__} has no complex compliance (ehdjax.response needs one)")

    def complex_compliance(self, scales, grid: RadialGrid, omega):
        """``C*(omega)``, complex (N, N_free): ``w_hat = C* @ p_hat`` (None: rigid)."""
        matrix = self.compliance_matrix(scales, grid)
        if matrix is None:
            return None
        return self.compliance_factor(scales, omega) * jnp.asarray(matrix)


class AbstractElastic(AbstractSolid):
    """A linear elastic film: deflection = compliance matrix @ pressure."""

    young_modulus: eqx.AbstractVar[jax.Array]
    poisson_ratio: eqx.AbstractVar[jax.Array]

    @abc.abstractmethod
    def compliance(self, scales, grid: RadialGrid) -> jax.Array:
        """Nondimensional compliance matrix C, shape (N, N_free): w = C @ p_free."""

    def compliance_factor(self, scales, omega):
        """Elastic: 1 (``compliance`` is the matrix); frequency-independent."""
        del scales, omega
        return jnp.asarray(1.0 + 0.0j)

    def compliance_matrix(self, scales, grid):
        return self.compliance(scales, grid)

    def dynamics(self, scales, groups, grid, spring):
        compliance = self.compliance(scales, grid)
        return ElasticDynamics(grid=grid, spring=spring, groups=groups, compliance=compliance,
                               padded_compliance=lub.pad_rows(compliance, grid.n_free))


# --------------------------------------------------------------------------- models


class Rigid(AbstractSolid):
    """Rigid surfaces: Reynolds' ``F = 6 pi eta R^2 (-dx0/dt) / x0`` with the spring law."""

    def dynamics(self, scales, groups, grid, spring):
        return RigidDynamics(grid=grid, spring=spring, groups=groups)

    def compliance_factor(self, scales, omega):
        del scales, omega
        return jnp.asarray(0.0 + 0.0j)

    def compliance_matrix(self, scales, grid):
        """None: no deflection (the grid's rigid Reynolds response)."""
        return None


class HalfSpace(AbstractElastic):
    """Elastic half-space. ``young_modulus`` E in Pa, ``poisson_ratio`` nu in [0, 0.5]."""

    young_modulus: jax.Array
    poisson_ratio: jax.Array

    def __init__(self, young_modulus, poisson_ratio=0.5):
        from ._scene import as_parameter, check_poisson

        self.young_modulus = as_parameter(young_modulus, "HalfSpace.young_modulus [Pa]")
        self.poisson_ratio = check_poisson(poisson_ratio, "HalfSpace.poisson_ratio")

    def compliance(self, scales, grid):
        from ._kernel import influence_operand

        return half_space_factor(self, scales) * influence_operand(grid)

    def compliance_factor(self, scales, omega):
        """``lam = half_space_factor`` (carries E and nu), real."""
        del omega
        return half_space_factor(self, scales) + 0.0j

    def compliance_matrix(self, scales, grid):
        """The grid's influence matrix (numpy)."""
        from ._kernel import influence_matrix

        return influence_matrix(grid)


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
        # eta_s = 0 is the elastic film (a physical value a fit must be able to reach).
        self.solid_viscosity = as_parameter(
            solid_viscosity, "KelvinVoigt.solid_viscosity [Pa s]", allow_zero=True
        )

    @property
    def young_modulus(self):
        return self.elastic.young_modulus

    @property
    def poisson_ratio(self):
        return self.elastic.poisson_ratio

    def compliance_factor(self, scales, omega):
        """The elastic branch's factor over ``1 + i omega tau``: the complex modulus
        ``E + i omega eta_s`` in place of E (``omega`` in radians per ``scales.time``)."""
        tau = self.solid_viscosity / (self.elastic.young_modulus * scales.time)
        return self.elastic.compliance_factor(scales, omega) / (1.0 + 1j * omega * tau)

    def compliance_matrix(self, scales, grid):
        return self.elastic.compliance_matrix(scales, grid)

    def dynamics(self, scales, groups, grid, spring):
        tau = self.solid_viscosity / (self.elastic.young_modulus * scales.time)
        compliance = self.elastic.compliance(scales, grid)
        return ViscoelasticDynamics(
            grid=grid, spring=spring, groups=groups, compliance=compliance,
            padded_compliance=lub.pad_rows(compliance, grid.n_free), tau=tau,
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
    return groups.reynolds * lub.gap_rate(grid, h, _full(grid, p), groups.geometry)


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
        return Fields(h=h, p=_full(self.grid, p), w=w, x0=x0, force=force)

    def factor(self, mass, f, t, p, c):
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
        bands = kappa * lub.gap_rate_bands(grid, h, _full(grid, p), g)
        a = jnp.asarray(force_weights(grid))
        cp = self.padded_compliance
        w = ((cp[1: m + 1] + sigma * a[None, :]) / c
             - kappa * lub.operator_matrix(grid, h, g)
             - lub.band_matmul_padded(bands, cp)
             - sigma * jnp.outer(lub.band_matmul(bands, jnp.ones(grid.n)), a))
        from ._rosenbrock import LUFactors

        lu = LUFactors.of(w)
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
        return Fields(h=h, p=_full(self.grid, p), w=w, x0=x0, force=force)

    def factor(self, mass, f, t, y, c):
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
        bands = kappa * lub.gap_rate_bands(grid, h, _full(grid, p), g)
        beta = self.tau / c + 1.0
        comp = self.compliance

        def w12(x):  # (n, ...) -> (m, ...)
            return x[:m] / c - lub.band_matmul(bands, x)

        cp = self.padded_compliance
        w12_comp = cp[1: m + 1] / c - lub.band_matmul_padded(bands, cp)  # w12(comp)

        def w12_t(u):  # (m,) -> (n,)
            return _full(grid, u) / c - lub.band_rmatmul(bands, u, n)

        s = (sigma * jnp.outer(jnp.ones(m) / c - lub.band_matmul(bands, jnp.ones(n)), a)
             - kappa * lub.operator_matrix(grid, h, g) + w12_comp / beta)
        from ._rosenbrock import LUFactors

        lu = LUFactors.of(s)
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
