"""Optimisers behind one functional interface (see :mod:`jaxmorph.methods.core`)."""

from jaxmorph.methods.core import (
    Evals, Method, Result, canonicalize, from_ask_tell, optimize, solve, solve_seeds, sweep,
)
from jaxmorph.methods.registry import available, get_method, register

__all__ = [
    "Evals", "Method", "Result", "available", "canonicalize", "from_ask_tell", "get_method",
    "optimize", "register", "solve", "solve_seeds", "sweep",
]
