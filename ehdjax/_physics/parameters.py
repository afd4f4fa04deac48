"""The one way from numbers to the solver's objects: a film's structure, a run's
parameters as one row, and the film and scene they make.

Every caller that turns an experiment into something the solver runs goes through here:
the commands (``ehdjax._experiment.scenes``), the programs that solve many runs at once
(``ehdjax._numerics.batch``: rows in, scenes built inside the traced program), the fit's
residuals and the dynamic response. A new film model or drive is added here once.

numpy only at import: the commands that find their program on disk build rows, not
scenes, and never import the scene classes (equinox).
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class FilmSpec:
    """The film model as static structure: a bonded layer or a half-space, elastic or
    Kelvin-Voigt. Its parameters (E Pa, nu, T m, eta_s Pa s) travel as traced values."""

    layer: bool
    kelvin_voigt: bool

    @staticmethod
    def of(thickness, solid_viscosity) -> "FilmSpec":
        """The structure a thickness (m, None: a half-space) and a solid viscosity
        (Pa s, None: elastic) give."""
        return FilmSpec(layer=thickness is not None, kelvin_voigt=solid_viscosity is not None)


def film(spec: FilmSpec, young_modulus, poisson_ratio, thickness=None, solid_viscosity=None):
    """The film of ``spec`` (SI units; values may be traced): ``HalfSpace`` or
    ``BondedLayer``, inside ``KelvinVoigt`` when ``spec.kelvin_voigt``."""
    from .films import HalfSpace, KelvinVoigt
    from .layer import BondedLayer

    elastic = (BondedLayer(young_modulus, poisson_ratio, thickness) if spec.layer
               else HalfSpace(young_modulus, poisson_ratio))
    return KelvinVoigt(elastic, solid_viscosity) if spec.kelvin_voigt else elastic


def run_parameters(viscosity, radius, stiffness, segments, initial_gap, young_modulus,
                   poisson_ratio, thickness=None, solid_viscosity=None):
    """One run's parameters (SI units): ``(row, segments)``, the row in the order
    ``scene_of`` reads it (viscosity, radius, stiffness, h00, E, nu, then T for a layer
    and eta_s for a Kelvin-Voigt film) and ``segments`` the motor program (durations s,
    velocities m/s; ``Run.segments``)."""
    row = [viscosity, radius, stiffness, initial_gap, young_modulus, poisson_ratio]
    if thickness is not None:
        row.append(thickness)
    if solid_viscosity is not None:
        row.append(solid_viscosity)
    durations, velocities = (np.asarray(x, dtype=np.float64).reshape(-1) for x in segments)
    return row, (durations, velocities)


def scene_of(spec: FilmSpec, row, schedule):
    """The ``Scene`` of a ``run_parameters`` row (numbers or traced values) and its motor
    program ``schedule`` (durations (S,) s, velocities (S,) m/s)."""
    from .scene import Drive, Fluid, Schedule, Scene, Sphere

    solid = film(spec, row[4], row[5], row[6] if spec.layer else None,
                 row[-1] if spec.kelvin_voigt else None)
    drive = Drive(row[2], initial_gap=row[3], schedule=Schedule(schedule[0], schedule[1]))
    return Scene(Fluid(row[0]), Sphere(row[1]), drive, solid)
