"""A scene is data: fluid, sphere, drive and solid, as an immutable pytree in SI units.

Every continuous parameter is a traced float64 array, so a new value never recompiles,
and ``jax.grad``/``jax.jvp`` of any output works with respect to any of them. Which parts
exist (a rigid or a soft solid, a motor that stops or not) is structure, fixed at trace
time.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .checks import as_parameter
from .checks import SceneError as SceneError
from .films import AbstractSolid


class Fluid(eqx.Module):
    """Newtonian fluid. ``viscosity``: eta in Pa s."""

    viscosity: jax.Array

    def __init__(self, viscosity):
        self.viscosity = as_parameter(viscosity, "Fluid.viscosity [Pa s]")


class Sphere(eqx.Module):
    """Rigid sphere (or crossed cylinders of geometric-mean radius). ``radius``: R in m."""

    radius: jax.Array

    def __init__(self, radius):
        self.radius = as_parameter(radius, "Sphere.radius [m]")


class Schedule(eqx.Module):
    """A motor program: segments of constant velocity, one after another, then at rest.

    Attributes:
        durations: shape (S,), each segment's duration in s (> 0).
        velocities: shape (S,), each segment's motor velocity in m/s (positive
            approaches, zero holds, negative retracts).

    Both are traced: a new program of the same length S never recompiles, and
    derivatives flow through every duration and velocity. Each segment end is an
    integrator step end, so a step change of velocity is never smeared.
    ``Schedule.of([[20.0, 137e-9], [5.0, 0.0], [20.0, -137e-9]])`` builds one from
    (duration s, velocity m/s) pairs.
    """

    durations: jax.Array
    velocities: jax.Array

    def __init__(self, durations, velocities):
        self.durations = as_parameter(durations, "Schedule.durations [s]")
        self.velocities = as_parameter(velocities, "Schedule.velocities [m/s]",
                                       positive=False)
        if self.durations.ndim != 1 or self.durations.shape != self.velocities.shape:
            raise SceneError(
                "Schedule: durations and velocities must be 1-D arrays of one length, got "
                f"shapes {self.durations.shape} and {self.velocities.shape}")
        if self.durations.shape[0] == 0:
            raise SceneError("Schedule: needs at least one segment")

    @staticmethod
    def of(pairs) -> "Schedule":
        """From a sequence of (duration s, velocity m/s) pairs."""
        arr = np.asarray(pairs, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2:
            raise SceneError("Schedule.of: give a list of (duration_s, velocity_m_per_s) "
                             f"pairs, got an array of shape {arr.shape}")
        return Schedule(arr[:, 0], arr[:, 1])

    @property
    def duration(self):
        """The program's total duration, s."""
        return jnp.sum(self.durations)

    def speed_scale(self):
        """The largest |velocity| (m/s): the solver's velocity unit."""
        return jnp.max(jnp.abs(self.velocities))


class Drive(eqx.Module):
    """Cantilever spring whose far end a motor drives toward the film.

    ``x0(t) = initial_gap - d(t) + F(t) / stiffness`` with the motor travel ``d(t)``:
    ``velocity * min(t, motor_stop)``, or the travel of a ``schedule`` of segments; plus
    ``oscillation_amplitude * sin(2 pi oscillation_frequency t)`` when given.

    Attributes:
        stiffness: k in N/m.
        velocity: motor velocity V in m/s (positive = approach). It also sets the
            solver's time unit h00 / V: for an oscillation about a held gap
            (``motor_stop=0``) choose about the oscillation's peak speed
            ``2 pi f A`` (see docs/response.md). With a ``schedule`` it is the
            schedule's largest |velocity| (its scale only).
        initial_gap: h00, the undeformed central gap at rest at t = 0, in m.
        motor_stop: time in s at which the motor stops (None: it never stops).
        schedule: a ``Schedule`` (or a list of (duration s, velocity m/s) pairs)
            instead of ``velocity`` and ``motor_stop``.
        oscillation_amplitude: A in m of a sinusoidal motor travel on top of the
            schedule (None, the default: no oscillation, the same program as without).
        oscillation_frequency: its frequency f in Hz (given together with the amplitude).
    """

    stiffness: jax.Array
    velocity: jax.Array
    initial_gap: jax.Array
    motor_stop: jax.Array | None
    oscillation_amplitude: jax.Array | None
    oscillation_frequency: jax.Array | None
    schedule: Schedule | None

    def __init__(self, stiffness, velocity=None, initial_gap=None, motor_stop=None, *,
                 schedule=None, oscillation_amplitude=None, oscillation_frequency=None):
        self.stiffness = as_parameter(stiffness, "Drive.stiffness [N/m]")
        if initial_gap is None:
            raise SceneError("Drive: initial_gap [m] is required")
        self.initial_gap = as_parameter(initial_gap, "Drive.initial_gap [m]")
        if schedule is not None:
            if velocity is not None or motor_stop is not None:
                raise SceneError("Drive: give a schedule, or velocity (and motor_stop), "
                                 "not both")
            self.schedule = schedule if isinstance(schedule, Schedule) else Schedule.of(
                schedule)
            self.velocity = self.schedule.speed_scale()
            self.motor_stop = None
            _check_moves(self.velocity)
        else:
            if velocity is None:
                raise SceneError("Drive: give velocity [m/s] or a schedule")
            self.schedule = None
            self.velocity = as_parameter(velocity, "Drive.velocity [m/s]")
            self.motor_stop = (
                None
                if motor_stop is None
                else as_parameter(motor_stop, "Drive.motor_stop [s]", allow_zero=True)
            )
        if (oscillation_amplitude is None) != (oscillation_frequency is None):
            raise SceneError("Drive: give oscillation_amplitude [m] and "
                             "oscillation_frequency [Hz] together, or neither")
        self.oscillation_amplitude = (
            None if oscillation_amplitude is None else as_parameter(
                oscillation_amplitude, "Drive.oscillation_amplitude [m]", allow_zero=True))
        self.oscillation_frequency = (
            None if oscillation_frequency is None else as_parameter(
                oscillation_frequency, "Drive.oscillation_frequency [Hz]"))


def _check_moves(speed) -> None:
    """A schedule that only holds has no velocity to scale time by."""
    try:
        concrete = float(speed)
    except Exception:  # traced
        return
    if concrete == 0.0:
        raise SceneError("Drive: every segment of the schedule holds (velocity 0); "
                         "give at least one moving segment")


class Contact(eqx.Module):
    """What the contact's linear response needs: fluid, sphere and solid film (no drive:
    the dynamic response G* does not depend on the spring; ``ehdjax.response``)."""

    fluid: Fluid
    sphere: Sphere
    solid: AbstractSolid


class Scene(eqx.Module):
    """One SFA / colloidal-probe experiment: fluid, sphere, drive and solid film."""

    fluid: Fluid
    sphere: Sphere
    drive: Drive
    solid: AbstractSolid

    def __check_init__(self):
        for name, cls in (("fluid", Fluid), ("sphere", Sphere), ("drive", Drive)):
            if not isinstance(getattr(self, name), cls):
                raise SceneError(f"Scene.{name} must be a {cls.__name__}")
        if not isinstance(self.solid, AbstractSolid):
            raise SceneError(
                "Scene.solid must be a solid model (Rigid, HalfSpace, KelvinVoigt, ...)"
            )

    @property
    def contact(self) -> Contact:
        """The scene without its drive: what ``ehdjax.response`` needs."""
        return Contact(self.fluid, self.sphere, self.solid)


def paper_scene(velocity=137e-9, solid=None, initial_gap=2.5e-6, motor_stop=None) -> Scene:
    """The thick-film scene of Wang, Dhong & Frechette (Table S1), in SI units.

    eta = 0.2 Pa s, R = 1.75 cm, k = 165.3 N/m, E = 1.08 MPa, nu = 0.5 (elastic
    half-space unless ``solid`` is given).
    """
    from .films import HalfSpace

    return Scene(
        fluid=Fluid(0.2),
        sphere=Sphere(0.0175),
        drive=Drive(165.3, velocity, initial_gap, motor_stop),
        solid=HalfSpace(1.08e6, 0.5) if solid is None else solid,
    )
