"""Layer 1, the physics: the scene and its parameters, scales, the grid, the half-space and
bonded-layer kernels, lubrication, the films, the drive, the dynamics they imply, the
rigid-sphere closed forms, the observables and the limits of validity.

Imports nothing from the layers above (numerics, experiment, commands). Importing this
package starts nothing: each module imports what it needs (some are numpy only).
"""
