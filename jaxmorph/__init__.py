"""jaxmorph: task-aware morphology optimisation of planar arms in JAX.

Public API:

* tasks: :class:`Circle`, :class:`Ellipse`, :class:`Rectangle`, :class:`Points`; areas and paths
  (:mod:`jaxmorph.regions`): :class:`DiscRegion`, :class:`AnnulusRegion`, :class:`RectangleRegion`,
  :class:`PolygonRegion`, :class:`Polyline`, :class:`Spline`;
* the reward: :func:`reward`, :func:`reward_terms`, :func:`reward_checked`, :class:`Weights`;
* kinematics: :mod:`jaxmorph.kinematics`;
* design spaces: :class:`BoxSpace`, :class:`PhiSpace`; problems: :class:`Problem`,
  :mod:`jaxmorph.problems`;
* methods: :func:`optimize`, :func:`sweep`, :func:`available`, :func:`get_method`, :class:`Result`;
* n-link planar arms (kinematics, DLS IK, reward, :class:`NLinkSpace`): :mod:`jaxmorph.arms`;
* an arm in a work cell (joint limits, elbow branch, base placement, obstacles; for n >= 3 links
  self-collision and tool orientation, :mod:`jaxmorph.nlink_cell`): :class:`ArmSpace`
  (:mod:`jaxmorph.cell`), :class:`Scene` of :class:`Disc`, :class:`Polygon`,
  :class:`HalfPlane` (:mod:`jaxmorph.scene`);
* design criteria beyond Yoshikawa (1/kappa, sigma_min, task-direction speed and force; mean, min,
  smooth minimum, CVaR) and composed rewards: :class:`Criterion` (:mod:`jaxmorph.criteria`);
  joint torques, speeds and energy along a timed path: :class:`Dynamics`, :class:`MassModel`
  (:mod:`jaxmorph.dynamics`);
* problem files (a work-cell problem in TOML, no Python needed): :mod:`jaxmorph.problem_file`
  (``load``, ``loads``);
* the CPU thread layout (call before JAX starts): :func:`configure_cpu`, :func:`cpu_runtime_info`;
* a designer network trained through the reward over a family of tasks (loaded on first use):
  :func:`amortize`, :class:`EllipseFamily`, :class:`RectangleFamily`, :class:`CircleFamily`,
  :class:`OrderedSpace`, :class:`Designer` (:mod:`jaxmorph.designer`);
* JAX's persistent compilation cache: :func:`enable_cache`, :func:`disable_cache`, :func:`cache_info`;
* pytree dataclasses for a space, task or problem of your own: :mod:`jaxmorph.struct`
  (``@jm.struct.dataclass``; the library's own classes are made with it).
"""

from jaxmorph import _struct as struct
from jaxmorph import kinematics
from jaxmorph import problem as problems
from jaxmorph.problem import Problem
from jaxmorph.reward import REWARD_KINDS, Terms, Weights, reward, reward_checked, reward_terms
from jaxmorph.spaces import BoxSpace, PhiSpace
from jaxmorph.tasks import DEFAULT_N_POINTS, Circle, Ellipse, Points, Rectangle, Task
from jaxmorph import regions
from jaxmorph.regions import AnnulusRegion, DiscRegion, PolygonRegion, Polyline, RectangleRegion, Spline

__version__ = "0.1.0"

__all__ = [
    "AnnulusRegion",
    "BoxSpace",
    "Circle",
    "DEFAULT_N_POINTS",
    "DiscRegion",
    "Ellipse",
    "PhiSpace",
    "Points",
    "PolygonRegion",
    "Polyline",
    "Problem",
    "REWARD_KINDS",
    "Rectangle",
    "RectangleRegion",
    "Spline",
    "Task",
    "Terms",
    "Weights",
    "kinematics",
    "problems",
    "regions",
    "reward",
    "reward_checked",
    "reward_terms",
    "struct",
]

from jaxmorph.methods import Result, available, get_method, optimize, sweep  # noqa: E402

__all__ += ["Result", "available", "get_method", "optimize", "sweep"]

from jaxmorph import arms  # noqa: E402
from jaxmorph.arms import NLinkSpace  # noqa: E402

__all__ += ["NLinkSpace", "arms"]

from jaxmorph import cell, nlink_cell, scene  # noqa: E402
from jaxmorph.cell import ArmSpace  # noqa: E402
from jaxmorph.scene import Disc, HalfPlane, Polygon, Scene  # noqa: E402

__all__ += ["ArmSpace", "Disc", "HalfPlane", "Polygon", "Scene", "cell", "nlink_cell", "scene"]

from jaxmorph import criteria, dynamics  # noqa: E402
from jaxmorph.criteria import Criterion  # noqa: E402
from jaxmorph.dynamics import Dynamics, MassModel  # noqa: E402

__all__ += ["Criterion", "Dynamics", "MassModel", "criteria", "dynamics"]

from jaxmorph import problem_file  # noqa: E402

__all__ += ["problem_file"]

from jaxmorph.runtime import configure_cpu, cpu_runtime_info  # noqa: E402

__all__ += ["configure_cpu", "cpu_runtime_info"]

from jaxmorph.cache import cache_info, disable_cache, enable_cache  # noqa: E402

__all__ += ["cache_info", "disable_cache", "enable_cache"]

__all__ += ["LoadedArm", "export", "load_mjcf", "load_urdf"]  # loaded on first use (see __getattr__)


def optimize_front(method, problem, seeds=(0,), budget=None, reference=None, **overrides):
    """The Pareto front of ``problem``'s objectives: :func:`jaxmorph.methods.front.optimize_front`
    (imported on first use, like every method)."""
    from jaxmorph.methods.front import optimize_front as run

    return run(method, problem, seeds=seeds, budget=budget, reference=reference, **overrides)


__all__ += ["optimize_front", "pareto"]
__all__ += ["RobustProblem", "Tolerances", "robust", "robust_terms", "sensitivity"]  # loaded on first use
__all__ += ["amortize", "CircleFamily", "Designer", "EllipseFamily", "OrderedSpace", "RectangleFamily"]  # first use

# Modules that a first run does not need are imported on first use of one of their names, so that
# `import jaxmorph` stays close to `import jax` (PEP 562).
_LAZY = {
    "export": ("jaxmorph.export", None), "LoadedArm": ("jaxmorph.export", "LoadedArm"),
    "load_mjcf": ("jaxmorph.export", "load_mjcf"), "load_urdf": ("jaxmorph.export", "load_urdf"),
    "pareto": ("jaxmorph.pareto", None),
    "robust": ("jaxmorph.robust", None), "RobustProblem": ("jaxmorph.robust", "RobustProblem"),
    "Tolerances": ("jaxmorph.robust", "Tolerances"), "robust_terms": ("jaxmorph.robust", "robust_terms"),
    "sensitivity": ("jaxmorph.robust", "sensitivity"),
    "amortize": ("jaxmorph.designer", "amortize"), "Designer": ("jaxmorph.designer", "Designer"),
    "EllipseFamily": ("jaxmorph.designer", "EllipseFamily"), "RectangleFamily": ("jaxmorph.designer", "RectangleFamily"),
    "CircleFamily": ("jaxmorph.designer", "CircleFamily"), "OrderedSpace": ("jaxmorph.designer", "OrderedSpace"),
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = importlib.import_module(module)
        value = value if attr is None else getattr(value, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'jaxmorph' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
