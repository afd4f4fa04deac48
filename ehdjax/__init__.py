"""ehdjax: a differentiable JAX solver for soft elastohydrodynamics.

A rigid sphere driven through a spring toward a soft (visco)elastic film in a viscous
fluid (Wang, Dhong & Frechette). SI units at the API; float64 required (turn it on with
``jax.config.update("jax_enable_x64", True)``).

The public names load on first use (PEP 562): ``import ehdjax`` alone imports neither
JAX nor diffrax, so the command-line programs can set their environment (threads,
``EQX_ON_ERROR``) before those start, and a command that needs only numpy (reading an
experiment, a warm cached solve) does not pay for them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

# public name -> the submodule that defines it
_EXPORTS = {
    "Float32Error": "_config", "configure_for_cli": "_config", "require_x64": "_config",
    "RadialGrid": "_grid", "make_grid": "_grid",
    "Solution": "_integrate", "SolverOptions": "_integrate", "default_grid": "_integrate",
    "simulate": "_integrate",
    "MAX_STRAIN": "_validity", "ValidityWarning": "_validity",
    "peak_strain": "_observables",
    "influence_matrix": "_kernel",
    "BondedLayer": "_layer", "layer_correction_matrix": "_layer", "layer_grid": "_layer",
    "layer_transfer": "_layer",
    "ResponseModel": "_response", "ResponseResult": "_response", "response": "_response",
    "response_model": "_response",
    "Scales": "_scales",
    "Drive": "_scene", "Fluid": "_scene", "Schedule": "_scene", "Scene": "_scene",
    "SceneError": "_scene", "Sphere": "_scene", "paper_scene": "_scene",
    "SweepResult": "_sweep", "sweep": "_sweep", "sweep_grid": "_sweep",
    "AbstractElastic": "_solids", "AbstractSolid": "_solids", "HalfSpace": "_solids",
    "KelvinVoigt": "_solids", "Rigid": "_solids",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ehdjax' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # static analysers see the names as plain imports
    from ._config import Float32Error, configure_for_cli, require_x64  # noqa: F401
    from ._grid import RadialGrid, make_grid  # noqa: F401
    from ._integrate import Solution, SolverOptions, default_grid, simulate  # noqa: F401
    from ._kernel import influence_matrix  # noqa: F401
    from ._layer import (BondedLayer, layer_correction_matrix, layer_grid,  # noqa: F401
                         layer_transfer)
    from ._observables import peak_strain  # noqa: F401
    from ._response import (ResponseModel, ResponseResult, response,  # noqa: F401
                            response_model)
    from ._scales import Scales  # noqa: F401
    from ._scene import (Drive, Fluid, Schedule, Scene, SceneError,  # noqa: F401
                         Sphere, paper_scene)
    from ._solids import (AbstractElastic, AbstractSolid, HalfSpace,  # noqa: F401
                          KelvinVoigt, Rigid)
    from ._sweep import SweepResult, sweep, sweep_grid  # noqa: F401
    from ._validity import MAX_STRAIN, ValidityWarning  # noqa: F401
