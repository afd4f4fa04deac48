"""Layer 3, experiments as files record them (numpy and the standard library only): the data
model, the TOML experiment file, the CSV columns, AFM files and measured drives, and where
each run is solved and compared (its grid and save times).

Imports only numpy modules of the physics (the rigid-sphere closed forms, the grid),
never JAX: reading a file must not start it.
"""
