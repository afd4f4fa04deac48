"""Pieces shared by several test modules. Pure standard library: importing it pulls in
neither jax nor ehdjax (tests/test_experiment.py runs without jax)."""

#: The apparatus tables of the paper's experiment (docs/data-format.md's example): the
#: fluid, sphere, spring and film, the film last so a test may append film keys
#: (``thickness_um``) before its ``[[run]]`` tables.
APPARATUS_TOML = """\
[fluid]
viscosity_Pa_s = 0.2
[sphere]
radius_m = 0.0175
[spring]
stiffness_N_per_m = 165.3
[film]
poisson_ratio = 0.5
"""
