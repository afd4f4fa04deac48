"""The drive: the motor's travel d(t) and the spring that couples it to the sphere.

Nondimensional (units of ``ehdjax._physics.scales``): ``MotorTravel`` is an approach with
an optional stop, ``ScheduleTravel`` a program of constant-velocity segments,
``Oscillation`` a sinusoidal travel on top, and ``Spring`` turns the travel and the fluid
force into the undeformed central gap, ``x0 = x00 - v d(t) + sigma F``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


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
