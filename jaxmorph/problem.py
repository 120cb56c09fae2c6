"""A :class:`Problem` is a task, a design space and a reward: one function from actions to rewards.

Every optimiser in :mod:`jaxmorph.methods` sees only this: actions in ``[-1, 1]^dim`` go in,
rewards come out. The reward is evaluated here and nowhere else, so swapping the reward (its kind,
weights, sample count, or a smooth relaxation) changes every method at once.
"""

from __future__ import annotations

from typing import Any

from jaxmorph import _struct as struct
import jax
import numpy as np

from jaxmorph import _checks
from jaxmorph.cell import free_arm_terms
from jaxmorph.criteria import check_criteria, compose, composition
from jaxmorph.reward import REWARD_KINDS, Weights, check_relative, reward_from_terms
from jaxmorph.spaces import BoxSpace, PhiSpace, Space
from jaxmorph.tasks import Circle, Ellipse, Rectangle, Task, default_n_points

__all__ = ["Problem", "paper", "PAPER_PROBLEMS"]


@struct.dataclass(eq=False)
class Problem:
    """Task + design space + reward.

    Args:
      task: the path to track.
      space: the action -> design map (default :class:`~jaxmorph.spaces.BoxSpace`).
      kind: reward kind, one of :data:`~jaxmorph.reward.REWARD_KINDS`, or a composed reward: a
        mapping ``{term name: weight}`` over the problem's terms (its space's reward terms and its
        criteria), the reward being ``sum weight * term`` (:mod:`jaxmorph.criteria`).
      n_points: path samples (default 720; all points for ``Points``).
      weights: reward weights (default: the paper's).
      temperature: optional smooth reachability (see :func:`~jaxmorph.reward.terms_from_radii`).
      name: a label used in reports.
      criteria: :class:`~jaxmorph.criteria.Criterion` objects (or one): more named terms, each a
        per-posture measure aggregated over the feasible samples; they appear in
        ``terms(action).criteria`` and may be used in a composed ``kind``.
      dynamics: optional :class:`~jaxmorph.dynamics.Dynamics`: the path timed at a constant tip
        speed, with the joint torques, speeds and energy as more terms (in ``terms.criteria``; a
        closed path task is needed).
      objectives: optional vector objectives for :func:`jaxmorph.optimize_front`: a sequence of
        ``(name, sense)`` with ``sense`` ``"max"`` or ``"min"`` and ``name`` a term of the problem,
        or ``(name, sense, {term: weight})``, an objective composed from terms like a reward.
        :meth:`objective_values` evaluates them.

    Calling the problem on actions of shape ``(..., dim)`` returns rewards of shape ``(...)``.

    A pytree (a pytree dataclass, :mod:`jaxmorph._struct`): task, space, weights and temperature are data; kind,
    n_points and name are static structure. ``replace(**fields)`` returns a validated copy of the
    same class. A subclass (one that overrides ``__call__``, say) is made a dataclass and a pytree
    the same way when it is defined.
    """

    task: Task
    space: Space | None = None
    kind: str = struct.field(pytree_node=False, default="hybrid")
    n_points: int | None = struct.field(pytree_node=False, default=None)
    weights: Weights | None = None
    temperature: Any = None
    name: str | None = struct.field(pytree_node=False, default=None)
    criteria: tuple = struct.field(pytree_node=False, default=())
    dynamics: Any = None
    objectives: tuple = struct.field(pytree_node=False, default=())

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        struct.dataclass(cls, eq=False)

    def __post_init__(self):
        if not isinstance(self.task, Task):
            raise TypeError(f"task must be a jaxmorph task, got {type(self.task).__name__}")
        space = BoxSpace() if self.space is None else self.space
        if not isinstance(space, Space):
            raise TypeError(f"space must be a jaxmorph Space (BoxSpace, PhiSpace), got {space!r}")
        criteria = check_criteria(self.criteria)
        if criteria and not space.supports_criteria:
            raise ValueError(f"criteria need a space whose postures are solved ({type(space).__name__} has none): use "
                             "BoxSpace, ArmSpace or NLinkSpace")
        names = space.term_names + tuple(c.name for c in criteria)
        if self.dynamics is not None:
            names = names + _check_dynamics(self.dynamics, space, self.task)
        clash = sorted(set(space.term_names) & {c.name for c in criteria})
        if clash:
            raise ValueError(f"criteria: the names {clash} are already reward terms; give each criterion another name")
        if isinstance(self.kind, str):
            _checks.check_choice("reward kind", self.kind, REWARD_KINDS)
            check_relative(self.task, self.kind)
        object.__setattr__(self, "kind", composition(self.kind, names))
        object.__setattr__(self, "objectives", _check_objectives(self.objectives, names))
        object.__setattr__(self, "criteria", criteria)
        weights = Weights() if self.weights is None else self.weights
        if not isinstance(weights, Weights):
            raise TypeError(f"weights must be a jaxmorph.Weights or None, got {weights!r}")
        if self.temperature is not None:
            _checks.check_positive_finite("temperature", self.temperature)
        object.__setattr__(self, "space", space)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "n_points", default_n_points(self.task, self.n_points))
        object.__setattr__(self, "name", self.name or type(self.task).__name__.lower())

    def __repr__(self):
        return (
            f"Problem(name={self.name!r}, task={self.task!r}, space={type(self.space).__name__}, "
            f"kind={self.kind!r}, n_points={self.n_points})"
        )

    @property
    def dim(self) -> int:
        """Dimension of the action space."""
        return self.space.dim

    def design(self, action: jax.Array) -> jax.Array:
        """Designs for actions ``(..., dim)``: ``(..., 3)`` for the 2R spaces."""
        return self.space.to_design(action)

    def terms(self, action: jax.Array):
        """Named reward terms of actions ``(..., dim)`` (a NaN action gives NaN terms)."""
        design = self.design(action)
        if isinstance(self.space, BoxSpace) and (self.criteria or self.dynamics is not None):
            return free_arm_terms(design, self)  # the paper's designs through the general 2R pipeline
        return self.space.problem_terms(design, self)

    def __call__(self, action: jax.Array) -> jax.Array:
        """Rewards of actions ``(..., dim)`` -> ``(...)``."""
        return reward_from_terms(self.terms(action), self.kind)

    def objective_values(self, action: jax.Array) -> jax.Array:
        """The vector objectives of actions ``(..., dim)`` -> ``(..., m)``, in their own units and
        senses (see ``objectives``)."""
        if not self.objectives:
            raise ValueError("this problem has no objectives: give Problem(..., objectives=[(name, 'max' | 'min'), ...])")
        terms = self.terms(action)
        return jax.numpy.stack([compose(terms, pairs) for _, _, pairs in self.objectives], -1)

    @property
    def objective_signs(self) -> tuple[float, ...]:
        """+1 for an objective to maximise, -1 for one to minimise."""
        return tuple(1.0 if sense == "max" else -1.0 for _, sense, _ in self.objectives)


def _check_objectives(objectives, names) -> tuple:
    """``objectives`` as a tuple of ``(name, sense, pairs)``, each checked against the term ``names``."""
    if isinstance(objectives, dict):
        objectives = list(objectives.items())
        objectives = [(k, *v) if isinstance(v, tuple) else (k, v) for k, v in objectives]
    out, seen = [], set()
    for item in objectives:
        if not isinstance(item, (tuple, list)) or len(item) not in (2, 3) or not isinstance(item[0], str):
            raise ValueError(f"objectives: each entry must be (name, 'max' | 'min') or (name, sense, {{term: weight}}), "
                             f"got {item!r}")
        name, sense = item[0], item[1]
        _checks.check_choice(f"objectives[{name!r}] sense", sense, ("max", "min"))
        pairs = composition({name: 1.0} if len(item) == 2 else item[2], names)
        if name in seen:
            raise ValueError(f"objectives: the name {name!r} appears more than once")
        seen.add(name)
        out.append((name, sense, pairs))
    if len(out) == 1:
        raise ValueError("objectives: a front needs at least two objectives, got one (optimise it as the reward)")
    return tuple(out)


def _check_dynamics(dynamics, space, task) -> tuple[str, ...]:
    """Validate a problem's :class:`~jaxmorph.dynamics.Dynamics`; return the names of its terms."""
    from jaxmorph.dynamics import Dynamics
    from jaxmorph.regions import Polyline, Spline
    from jaxmorph.tasks import Points

    if not isinstance(dynamics, Dynamics):
        raise TypeError(f"dynamics must be a jaxmorph.dynamics.Dynamics or None, got {dynamics!r}")
    if not space.supports_criteria:
        raise ValueError(f"dynamics need a space whose postures are solved ({type(space).__name__} has none): use "
                         "BoxSpace, ArmSpace or NLinkSpace")
    closed = isinstance(task, (Circle, Ellipse, Rectangle, Points)) or (isinstance(task, (Polyline, Spline)) and task.closed)
    if not closed:
        raise ValueError(f"dynamics time a closed path (Circle, Ellipse, Rectangle, Points, a closed Polyline or Spline), got a "
                         f"{type(task).__name__}")
    n = space.n_links
    for name in ("torque_limit", "speed_limit"):
        value = getattr(dynamics, name)
        if value is not None and _checks.is_checkable(value) and np.size(value) not in (1, n):
            raise ValueError(f"dynamics.{name} must be one number or one per joint ({n}), got {value!r}")
    return dynamics.names(n)


#: The paper's three problems: (task, space, reward kind).
PAPER_PROBLEMS = ("circle", "ellipse", "rectangle")


def check_single_task(problem: Problem, who: str) -> None:
    """Raise a ValueError, with advice, unless ``problem`` holds one task (batch shape ``()``)."""
    shape = tuple(problem.task.batch_shape)
    if shape:
        raise ValueError(
            f"{who} optimises one design for one task, but problem.task is a batch of tasks (batch shape "
            f"{shape}); run it once per task (problem.replace(task=jaxmorph.contextual.task_at(tasks, i))), or "
            "train one policy for the whole pool with an RL agent ('sac', 'ddpg', 'ppo')"
        )


def paper(name: str, **overrides: Any) -> Problem:
    """The paper's problems (Tables 6 and 7).

    * ``"circle"``: R = 0.40 m, the phi space, reward ``w_bar / (R^2/2) = sin(2 phi)``;
    * ``"ellipse"``: a = 0.40 m, b = 0.25 m, the 3-D tanh box, ``r_hyb``, N = 720;
    * ``"rectangle"``: w = 0.70 m, h = 0.40 m, the 3-D tanh box, ``r_hyb``, N = 720.

    ``overrides`` are passed to :meth:`Problem.replace` (e.g. ``kind="norm"``).
    """
    _checks.check_choice("paper problem", name, PAPER_PROBLEMS)
    if name == "circle":
        prob = Problem(Circle(0.40), PhiSpace(0.40, 1e-3), kind="relative", name="circle")
    elif name == "ellipse":
        prob = Problem(Ellipse(0.40, 0.25), BoxSpace(), kind="hybrid", n_points=720, name="ellipse")
    else:
        prob = Problem(Rectangle(0.70, 0.40), BoxSpace(), kind="hybrid", n_points=720, name="rectangle")
    return prob.replace(**overrides) if overrides else prob
