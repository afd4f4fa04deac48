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

from typing import TYPE_CHECKING

from ._lazy import lazy_names

__version__ = "0.1.0"

# public name -> the submodule that defines it (layers: docs/architecture.md)
_EXPORTS = {
    "Float32Error": "_physics.precision", "require_x64": "_physics.precision",
    "configure_for_cli": "_commands.environment",
    "RadialGrid": "_physics.grid", "make_grid": "_physics.grid",
    "Solution": "_numerics.integrate", "SolverOptions": "_numerics.integrate",
    "default_grid": "_numerics.integrate", "simulate": "_numerics.integrate",
    "MAX_STRAIN": "_physics.validity", "ValidityWarning": "_physics.validity",
    "peak_strain": "_physics.observables",
    "influence_matrix": "_physics.kernel",
    "BondedLayer": "_physics.layer", "layer_correction_matrix": "_physics.layer",
    "layer_grid": "_physics.grid", "layer_transfer": "_physics.layer",
    "ResponseModel": "_numerics.response", "ResponseResult": "_numerics.response",
    "response": "_numerics.response", "response_model": "_numerics.response",
    "Scales": "_physics.scales",
    "Drive": "_physics.scene", "Fluid": "_physics.scene", "Schedule": "_physics.scene",
    "Scene": "_physics.scene", "Contact": "_physics.scene", "Sphere": "_physics.scene", "paper_scene": "_physics.scene",
    "SceneError": "_physics.checks",
    "SweepResult": "_numerics.sweep", "sweep": "_numerics.sweep",
    "sweep_grid": "_numerics.sweep",
    "AbstractElastic": "_physics.films", "AbstractSolid": "_physics.films",
    "HalfSpace": "_physics.films", "KelvinVoigt": "_physics.films", "Rigid": "_physics.films",
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_names(__name__, _EXPORTS, cache=True)


if TYPE_CHECKING:  # static analysers see the names as plain imports
    from ._commands.environment import configure_for_cli  # noqa: F401
    from ._numerics.integrate import Solution, SolverOptions, default_grid, simulate  # noqa: F401
    from ._numerics.response import (ResponseModel, ResponseResult, response,  # noqa: F401
                                     response_model)
    from ._numerics.sweep import SweepResult, sweep, sweep_grid  # noqa: F401
    from ._physics.checks import SceneError  # noqa: F401
    from ._physics.films import (AbstractElastic, AbstractSolid, HalfSpace,  # noqa: F401
                                 KelvinVoigt, Rigid)
    from ._physics.grid import RadialGrid, layer_grid, make_grid  # noqa: F401
    from ._physics.kernel import influence_matrix  # noqa: F401
    from ._physics.layer import BondedLayer, layer_correction_matrix, layer_transfer  # noqa: F401
    from ._physics.observables import peak_strain  # noqa: F401
    from ._physics.precision import Float32Error, require_x64  # noqa: F401
    from ._physics.scales import Scales  # noqa: F401
    from ._physics.scene import (Contact, Drive, Fluid, Schedule, Scene, Sphere,  # noqa: F401
                                 paper_scene)
    from ._physics.validity import MAX_STRAIN, ValidityWarning  # noqa: F401
