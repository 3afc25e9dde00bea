"""Compiled programs that several test modules run, defined once.

The suite shares one persistent compile cache between its workers (tests/conftest.py); a program
defined here, called with the same inputs' structure from two modules, is compiled by the first and
read from the cache by the other (the objective's value + gradient: ~5 s of XLA on 2 cores).
"""

import jax

from jaxpitch.objective import objective

#: E(y) and dE/dy of eq. (4) for ``ObjectiveArgs`` ``args`` (the default arm pass: the hand-written adjoint).
objective_value_and_grad = jax.jit(jax.value_and_grad(lambda y, args: objective(y, args)[0]))
