"""From an experiment's runs to what the solver needs, through the one builder
(``ehdjax._physics.parameters``): the film's structure, each run's parameter row, and the
film or scene they make. The commands, the fit and the benchmarks all build runs here, so
that a simulated run and a fitted run are the same run.

numpy at import: ``film_spec`` and ``run_row`` are numbers only (what a command whose
program is on disk needs); ``solid_for``, ``scene_for`` and ``contact_for`` build the JAX
objects.
"""

from __future__ import annotations

from .._physics.parameters import FilmSpec, film, run_parameters, scene_of
from .model import Experiment, Run


def film_spec(experiment: Experiment, solid_viscosity=None) -> FilmSpec:
    """The film's structure: a bonded layer where ``[film] thickness_um`` is given,
    Kelvin-Voigt where a solid viscosity is."""
    return FilmSpec.of(experiment.thickness_m, solid_viscosity)


def run_row(experiment: Experiment, run: Run, young_modulus, solid_viscosity=None,
            initial_gap=None):
    """The run's ``run_parameters`` row and motor program (SI). ``initial_gap``
    overrides the run's h00."""
    gap = run.initial_gap_m if initial_gap is None else initial_gap
    return run_parameters(experiment.viscosity_Pa_s, experiment.radius_m,
                          experiment.stiffness_N_per_m, run.segments, gap, young_modulus,
                          experiment.poisson_ratio, experiment.thickness_m, solid_viscosity)


def solid_for(experiment: Experiment, young_modulus, solid_viscosity=None):
    """The film of an experiment: a half-space, or a bonded layer when ``[film]
    thickness_um`` is given; Kelvin-Voigt when eta_s is given."""
    return film(film_spec(experiment, solid_viscosity), young_modulus,
                experiment.poisson_ratio, experiment.thickness_m, solid_viscosity)


def scene_for(experiment: Experiment, run: Run, young_modulus, solid_viscosity=None,
              initial_gap=None):
    """The scene of one run (SI units). ``initial_gap`` overrides the run's h00."""
    return scene_of(film_spec(experiment, solid_viscosity),
                    *run_row(experiment, run, young_modulus, solid_viscosity, initial_gap))


def contact_for(experiment: Experiment, young_modulus, solid_viscosity=None):
    """The experiment's fluid, sphere and film (``Contact``): what its dynamic response
    needs, no drive."""
    from .._physics.scene import Contact, Fluid, Sphere

    return Contact(Fluid(experiment.viscosity_Pa_s), Sphere(experiment.radius_m),
                   solid_for(experiment, young_modulus, solid_viscosity))
