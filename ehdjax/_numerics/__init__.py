"""Layer 2, the numerics: dense linear algebra, the Rosenbrock solver, the integration of a
scene, sweeps, the dynamic response, every run of an experiment in one program, and the
compiled programs kept on disk.

Imports the physics and nothing above it.
"""
