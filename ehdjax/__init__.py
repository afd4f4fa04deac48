"""ehdjax: a differentiable JAX solver for soft elastohydrodynamics.

A rigid sphere driven through a spring toward a soft (visco)elastic film in a viscous
fluid (Wang, Dhong & Frechette). SI units at the API; float64 required (turn it on with
``jax.config.update("jax_enable_x64", True)``).
"""

from ._config import Float32Error as Float32Error
from ._config import configure_for_cli as configure_for_cli
from ._config import require_x64 as require_x64
from ._grid import RadialGrid as RadialGrid
from ._grid import make_grid as make_grid
from ._integrate import Solution as Solution
from ._integrate import SolverOptions as SolverOptions
from ._integrate import MAX_STRAIN as MAX_STRAIN
from ._integrate import ValidityWarning as ValidityWarning
from ._integrate import default_grid as default_grid
from ._integrate import simulate as simulate
from ._kernel import influence_matrix as influence_matrix
from ._layer import BondedLayer as BondedLayer
from ._layer import layer_correction_matrix as layer_correction_matrix
from ._layer import layer_grid as layer_grid
from ._layer import layer_transfer as layer_transfer
from ._scales import Scales as Scales
from ._scene import Drive as Drive
from ._scene import Fluid as Fluid
from ._scene import Scene as Scene
from ._scene import SceneError as SceneError
from ._scene import Sphere as Sphere
from ._scene import paper_scene as paper_scene
from ._solids import AbstractElastic as AbstractElastic
from ._sweep import SweepResult as SweepResult
from ._sweep import sweep as sweep
from ._sweep import sweep_grid as sweep_grid
from ._solids import AbstractSolid as AbstractSolid
from ._solids import HalfSpace as HalfSpace
from ._solids import KelvinVoigt as KelvinVoigt
from ._solids import Rigid as Rigid

__version__ = "0.1.0"
