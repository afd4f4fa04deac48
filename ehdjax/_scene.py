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

from ._config import require_x64
from ._solids import AbstractSolid


class SceneError(ValueError):
    """A physically impossible scene parameter (message names the part and the value)."""


def as_parameter(value, where: str, *, positive: bool = True, allow_zero: bool = False):
    """Convert to a float64 array; check the value when it is concrete (not traced)."""
    require_x64()
    if isinstance(value, jax.core.Tracer):
        return value
    try:
        arr = jnp.asarray(value, dtype=jnp.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{where} must be a number, got {value!r}") from None
    try:
        concrete = np.asarray(arr)
    except Exception:  # traced inside a transformation: cannot check here
        return arr
    if not np.all(np.isfinite(concrete)):
        raise SceneError(f"{where} must be finite, got {value!r}")
    if positive:
        bad = concrete < 0 if allow_zero else concrete <= 0
        if np.any(bad):
            kind = "non-negative" if allow_zero else "positive"
            raise SceneError(f"{where} must be {kind}, got {value!r}")
    return arr


def check_poisson(value, where: str):
    """Poisson ratio as a float64 array, checked to lie in [0, 0.5] when concrete."""
    arr = as_parameter(value, where, positive=False)
    try:
        concrete = np.asarray(arr)
    except Exception:
        return arr
    if np.any((concrete < 0) | (concrete > 0.5)):
        raise SceneError(f"{where} must lie in [0, 0.5], got {value!r}")
    return arr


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


class Drive(eqx.Module):
    """Cantilever spring whose far end a motor drives toward the film.

    ``x0(t) = initial_gap - d(t) + F(t) / stiffness`` with the motor travel
    ``d(t) = velocity * min(t, motor_stop) + oscillation_amplitude * sin(2 pi
    oscillation_frequency t)``.

    Attributes:
        stiffness: k in N/m.
        velocity: motor velocity V in m/s (positive = approach). It also sets the
            solver's time unit h00 / V: for an oscillation about a held gap
            (``motor_stop=0``) choose about the oscillation's peak speed
            ``2 pi f A`` (see docs/response.md).
        initial_gap: h00, the undeformed central gap at rest at t = 0, in m.
        motor_stop: time in s at which the motor stops (None: it never stops).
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

    def __init__(self, stiffness, velocity, initial_gap, motor_stop=None, *,
                 oscillation_amplitude=None, oscillation_frequency=None):
        self.stiffness = as_parameter(stiffness, "Drive.stiffness [N/m]")
        self.velocity = as_parameter(velocity, "Drive.velocity [m/s]")
        self.initial_gap = as_parameter(initial_gap, "Drive.initial_gap [m]")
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


def paper_scene(velocity=137e-9, solid=None, initial_gap=2.5e-6, motor_stop=None) -> Scene:
    """The thick-film scene of Wang, Dhong & Frechette (Table S1), in SI units.

    eta = 0.2 Pa s, R = 1.75 cm, k = 165.3 N/m, E = 1.08 MPa, nu = 0.5 (elastic
    half-space unless ``solid`` is given).
    """
    from ._solids import HalfSpace

    return Scene(
        fluid=Fluid(0.2),
        sphere=Sphere(0.0175),
        drive=Drive(165.3, velocity, initial_gap, motor_stop),
        solid=HalfSpace(1.08e6, 0.5) if solid is None else solid,
    )
