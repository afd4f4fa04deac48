"""The internal surface that sibling packages (``fitting``) build on, beside the public API.

As ``optimistix.internal`` is for diffrax: names that are not for end users but that a
package built on ehdjax needs (the experiment reader's data model, the one builder from
an experiment to parameter rows and scenes, the programs that solve many runs at once,
the compiled-program cache, the commands' shared pieces). ``fitting`` imports
``ehdjax`` and this module only, never a private module. Names load on first use, so
that importing this starts neither JAX nor equinox.
"""

from __future__ import annotations

from ._lazy import lazy_names

# name -> the private module that defines it
_EXPORTS = {
    # experiments as files record them (numpy only)
    "Experiment": "_experiment.model", "ExperimentError": "_experiment.model",
    "MODEL_GAP_FLOOR_M": "_experiment.model",
    "load_experiment": "_experiment.load",
    "load_map": "_experiment.maps",
    "cut_force": "_experiment.force_cut",
    "baseline_basis": "_experiment.baseline", "baseline_columns": "_experiment.baseline",
    "identifiable_terms": "_experiment.baseline", "BASELINE_UNITS": "_experiment.baseline",
    "experiment_grid": "_experiment.layout", "run_sampling": "_experiment.layout",
    "film_spec": "_experiment.scenes", "run_row": "_experiment.scenes",
    # the one builder, and closed forms
    "FilmSpec": "_physics.parameters", "film": "_physics.parameters",
    "scene_of": "_physics.parameters",
    "gap_at_points": "_physics.sampling", "gap_at_squared": "_physics.sampling",
    "rigid_gap": "_physics.reynolds", "rigid_forces": "_physics.reynolds",
    # many runs in one program, and the compiled-program cache
    "simulate_runs": "_numerics.batch", "bucket_length": "_numerics.batch",
    "pad_times": "_numerics.batch", "pad_segments": "_numerics.batch",
    "segment_length": "_numerics.batch",
    "default_response_grid": "_numerics.response",
    "checks_without_callbacks": "_numerics.callbacks",
    "program": "_numerics.programs", "exported_lower": "_numerics.programs",
    "cancel_pending": "_numerics.programs",
    "can_build_in_background": "_numerics.programs",
    # the commands' shared pieces
    "cache_dir": "_commands.environment",
    "UsageError": "_commands.args", "add_output_arguments": "_commands.args",
    "positive_number": "_commands.args", "OutputExistsError": "_commands.output",
    "atomic_output": "_commands.output", "check_output_folder": "_commands.output",
    "exit_code": "_commands.output", "progress": "_commands.output",
    "figure": "_commands.plotting",
}

__all__ = sorted(_EXPORTS)


# Not cached: the defining module stays the one place a name is looked up.
__getattr__, __dir__ = lazy_names(__name__, _EXPORTS, cache=False)
