"""Independent plain-Python implementations of the built-in plants and of the bicycle's goal, crash and reward
tests, written from the paper's equations (semantics §1-2, §7) with libm, for the tests to cross-check the plant
path against. Nothing in ``src`` imports them."""
