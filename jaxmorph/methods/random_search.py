"""Uniform random search over the action box: the simplest method, and a template for the others.

It keeps no state and makes no recommendation of its own: GREEDY is the driver's BEST.
"""

from __future__ import annotations

from jaxmorph import _struct as struct

from jaxmorph import _checks, _random
from jaxmorph.methods.core import Method, from_ask_tell
from jaxmorph.methods.registry import register


@struct.dataclass
class RandomSearchConfig:
    """Args (static): batch: actions drawn per step; budget: default evaluations per seed."""

    batch: int = struct.field(pytree_node=False, default=32)
    budget: int = struct.field(pytree_node=False, default=1024)

    def __post_init__(self):
        _checks.check_int("batch", self.batch)
        _checks.check_int("budget", self.budget)


def build(config: RandomSearchConfig) -> Method:
    def init(key, problem):
        return ()

    def ask(state, key, problem):
        return _random.uniform(key, (config.batch, problem.dim), minval=-1.0, maxval=1.0), state

    def tell(state, actions, rewards, key, problem):
        return state

    return from_ask_tell("random", init, ask, tell, None, config.batch, config.budget, config)


register("random", RandomSearchConfig, build)
