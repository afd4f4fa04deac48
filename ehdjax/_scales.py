"""One scales object and the paired conversions between SI and the solver's units.

Davis, Serayssol & Hinch (1986) scales, from the scene itself:

    gap           H = h00                       (m)
    radius        L = sqrt(2 R h00)             (m)
    time          T = h00 / V                   (s)
    pressure      P = 12 eta L^2 V / H^3 = 24 eta R V / h00^2   (Pa)
    force         P L^2                          (N)

With these, Reynolds' equation reads ``dh/dt = (1/r) d/dr (r h^3 dp/dr)`` with unit
coefficient, the undeformed sphere is ``x0 + r^2``, and nanometre gaps and
hundred-micron radii are both of order one inside the solver.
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
        h00 = scene.drive.initial_gap
        v = scene.drive.velocity
        big_r = scene.sphere.radius
        eta = scene.fluid.viscosity
        L = jnp.sqrt(2.0 * big_r * h00)
        return Scales(
            gap=h00,
            radius=L,
            time=h00 / v,
            pressure=12.0 * eta * L**2 * v / h00**3,
        )
