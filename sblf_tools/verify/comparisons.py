"""Comparisons in a claim's tape: which inputs each one reads, and a ball arithmetic that forces their outcomes.

A comparison (lt, le, eq, ne, sign) makes the residual piecewise: where a box leaves its outcome open, the residual
may jump although its derivative is zero. :func:`comparison_flags` marks the comparisons that read the variables
taken at one point, and :class:`FlaggedComparisons` evaluates each piece (:func:`pieces`) with forced outcomes.
"""

from __future__ import annotations

import itertools

from flint import arb

from .tape import run

__all__ = ["FlaggedComparisons", "comparison_flags", "comparison_reads", "jump_variables", "pieces"]

_UNIT = arb(0).union(arb(1))  # the undecided boolean
_COMPARISONS = frozenset({"lt", "le", "eq", "ne", "sign"})


class _Dependencies:
    """Which variables every value of a tape depends on; ``compares`` lists, per comparison in tape order, the
    variables it reads (where the residual may jump although its derivative is zero)."""

    def __init__(self):
        self.compares: list = []

    def const(self, x):
        return frozenset()

    def __getattr__(self, name):
        def op(a, b=frozenset()):
            d = a | b
            if name in _COMPARISONS:
                self.compares.append((name, d))
            return d
        return op


def comparison_reads(tape, n: int) -> list:
    """Per comparison of ``tape`` (a function of one input vector of length n), in tape order: the inputs it
    reads."""
    deps = _Dependencies()
    run(tape, [[frozenset({j}) for j in range(n)]], deps)
    return deps.compares


def jump_variables(tape, n: int) -> set:
    """Indices of the inputs that reach a comparison of ``tape``."""
    return set().union(*(d for _, d in comparison_reads(tape, n)))


def comparison_flags(tape, n: int, variables) -> tuple:
    """Per comparison of ``tape`` in tape order: 0 if it reads none of ``variables``, else 1 (its outcome is
    enumerated, :func:`pieces`) or 2 for ``sign`` (three outcomes: left undecided)."""
    return tuple(0 if not d & set(variables) else 2 if name == "sign" else 1 for name, d in comparison_reads(tape, n))


class FlaggedComparisons:
    """A ball arithmetic whose flagged comparisons (in tape order) have forced outcomes: a piecewise-constant
    variable taken at one point must leave every piece it could select open, one run per piece
    (:func:`pieces`). One run per object."""

    def __init__(self, base, flags, forced):
        self.base = base
        self.flags = flags
        self.forced = forced
        self.i = self.f = 0

    def __getattr__(self, name):
        return getattr(self.base, name)

    def _compare(self, name, *args):
        i = self.i
        self.i += 1
        if not self.flags[i]:
            return getattr(self.base, name)(*args)
        if self.flags[i] == 2:
            return arb(-1).union(arb(1))
        if self.forced is None:  # too many pieces to enumerate: every outcome at once
            return _UNIT
        self.f += 1
        return arb(self.forced[self.f - 1])

    def lt(self, a, b):
        return self._compare("lt", a, b)

    def le(self, a, b):
        return self._compare("le", a, b)

    def eq(self, a, b):
        return self._compare("eq", a, b)

    def ne(self, a, b):
        return self._compare("ne", a, b)

    def sign(self, a):
        return self._compare("sign", a)


def pieces(flags, limit: int = 8) -> list:
    """Every assignment of outcomes (0/1) to the flagged comparisons (sign excluded: left undecided); [None]
    (all undecided at once) beyond ``limit`` pieces."""
    n = sum(f == 1 for f in flags)
    return list(itertools.product((0, 1), repeat=n)) if 2**n <= limit else [None]
