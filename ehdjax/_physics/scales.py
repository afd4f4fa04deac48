"""One scales object and the paired conversions between SI and the solver's units.

Davis, Serayssol & Hinch (1986) scales, from the scene itself:

    gap           H = h00                       (m)
    radius        L = sqrt(2 R h00)             (m)
    time          T = h00 / V                   (s)
    pressure      P = 12 eta L^2 V / H^3 = 24 eta R V / h00^2   (Pa)
    force         P L^2                          (N)

With these, Reynolds' equation reads ``dh/dt = kappa (1/r) d/dr (r h^3 dp/dr)``, the
undeformed sphere is ``x0 + g r^2``, and nanometre gaps and hundred-micron radii are both
of order one inside the solver.

The scales are constants of a solve: they are formed from the parameter values with
``stop_gradient``, and every parameter reaches the equations through the dimensionless
groups of ``Groups`` (kappa, g, ... all equal to 1 in value). So the grid, the save
times and the step ends in solver units never move with a parameter, and derivatives
with respect to h00 or V are those of the equations, not of a moving discretisation.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


class Scales(eqx.Module):
    """Characteristic scales of a scene (all traced float64 scalars, SI units)."""

    gap: jax.Array
    radius: jax.Array
    time: jax.Array
    pressure: jax.Array

    @property
    def force(self):
        """Force scale P L^2 in N."""
        return self.pressure * self.radius**2

    @staticmethod
    def of(scene) -> "Scales":
        h00 = jax.lax.stop_gradient(scene.drive.initial_gap)
        v = jax.lax.stop_gradient(scene.drive.velocity)
        big_r = jax.lax.stop_gradient(scene.sphere.radius)
        eta = jax.lax.stop_gradient(scene.fluid.viscosity)
        L = jnp.sqrt(2.0 * big_r * h00)
        return Scales(
            gap=h00,
            radius=L,
            time=h00 / v,
            pressure=12.0 * eta * L**2 * v / h00**3,
        )


class Groups(eqx.Module):
    """Dimensionless groups of a scene in the units of ``scales`` (each 1 in value).

    Attributes:
        geometry: g = L^2 / (2 R H); the sphere is ``x0 + g r^2``.
        reynolds: kappa = H^2 P T / (12 eta L^2); Reynolds' coefficient.
        initial_gap: h00 / H.
        velocity: V T / H, the motor velocity.
        rigid_drag: 6 pi eta R^2 / (T P L^2); rigid ``F = c (-dx0/dt) / x0``.
        rigid_pressure: 3 eta R / (T P H); rigid ``p = c (-dx0/dt) / h^2``.
    """

    geometry: jax.Array
    reynolds: jax.Array
    initial_gap: jax.Array
    velocity: jax.Array
    rigid_drag: jax.Array
    rigid_pressure: jax.Array

    @staticmethod
    def of(scene, s: Scales) -> "Groups":
        big_r = scene.sphere.radius
        eta = scene.fluid.viscosity
        return Groups(
            geometry=s.radius**2 / (2.0 * big_r * s.gap),
            reynolds=s.gap**2 * s.pressure * s.time / (12.0 * eta * s.radius**2),
            initial_gap=scene.drive.initial_gap / s.gap,
            velocity=scene.drive.velocity * s.time / s.gap,
            rigid_drag=6.0 * jnp.pi * eta * big_r**2 / (s.time * s.force),
            rigid_pressure=3.0 * eta * big_r / (s.time * s.pressure * s.gap),
        )
