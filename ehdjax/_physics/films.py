"""Film models: what the film is (rigid, elastic half-space, Kelvin-Voigt; the bonded
layer is in ``layer``) and which dynamics it implies.

Every film is a final ``eqx.Module`` of traced parameters; ``dynamics`` builds the
nondimensional system (``dynamics``) and ``complex_compliance`` its linear response at a
frequency (``ehdjax.response``). Each model carries only the state its physics needs: a
rigid film builds no influence matrix, an elastic one carries no viscoelastic state.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp

from . import lubrication as lub
from .dynamics import AbstractDynamics, ElasticDynamics, RigidDynamics, ViscoelasticDynamics
from .grid import RadialGrid
from .motion import Spring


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
        from .checks import as_parameter, check_poisson

        self.young_modulus = as_parameter(young_modulus, "HalfSpace.young_modulus [Pa]")
        self.poisson_ratio = check_poisson(poisson_ratio, "HalfSpace.poisson_ratio")

    def compliance(self, scales, grid):
        from .kernel import influence_operand

        return half_space_factor(self, scales) * influence_operand(grid)

    def compliance_factor(self, scales, omega):
        """``lam = half_space_factor`` (carries E and nu), real."""
        del omega
        return half_space_factor(self, scales) + 0.0j

    def compliance_matrix(self, scales, grid):
        """The grid's influence matrix (numpy)."""
        from .kernel import influence_matrix

        return influence_matrix(grid)


class KelvinVoigt(AbstractSolid):
    """Kelvin-Voigt film: ``w + tau dw/dt = C p`` with ``tau = eta_s / E``.

    ``elastic`` is the film's elastic branch (e.g. ``HalfSpace(E, nu)``) and
    ``solid_viscosity`` eta_s in Pa s (the paper's eta_PDMS).
    """

    elastic: AbstractElastic
    solid_viscosity: jax.Array

    def __init__(self, elastic, solid_viscosity):
        from .checks import SceneError, as_parameter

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
