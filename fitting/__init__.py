"""Fitting the film's modulus and viscosity to measured gap profiles and force curves,
through ehdjax.

``fit(load_experiment(path), FitSettings(...))`` returns a ``FitResult``: the headline
model's parameters with standard errors, both models' chi^2 and the likelihood-ratio
test between them, the numerical shift and its error, and ``valid``, the flag to check
first. The pieces are public too: the bounded Levenberg-Marquardt step (an optax
transformation), the model-free noise estimate and the boundary likelihood-ratio test.

Names load on first use (PEP 562), so that ``fit-modulus`` can set up JAX and equinox
(``ehdjax.configure_for_cli``) before either is imported.
"""

from importlib import import_module as _import_module
from pathlib import Path as _Path

EXAMPLE = _Path(__file__).parent / "example" / "experiment.toml"

# Public name -> the module that defines it.
_EXPORTS = {
    "Experiment": "ehdjax.internal",
    "ExperimentError": "ehdjax.internal",
    "load_experiment": "ehdjax.internal",
    "FitResult": "fitting._procedure.result",
    "FitSettings": "fitting._procedure.settings",
    "fit": "fitting._procedure.fit",
    "fit_map": "fitting._maps.fit_map",
    "MapResult": "fitting._maps.fit_map",
    "MapError": "fitting._maps.fit_map",
    "predict": "fitting._procedure.prediction",
    "fitted_experiment": "fitting._procedure.force_cuts",
    "bounded_levenberg_marquardt": "fitting._statistics.optimizer",
    "summary": "fitting._output.report",
    "likelihood_ratio": "fitting._statistics.uncertainty",
    "model_free_noise": "fitting._statistics.uncertainty",
}
__all__ = ["EXAMPLE", *_EXPORTS]


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(_import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'fitting' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
