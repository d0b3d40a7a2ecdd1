"""The period of a reference eta_d(t), read off its expression graph, so that a certificate over one period
covers all times.

eta_d is periodic with period P when t enters only through sin/cos of affine arguments w_k t + c_k whose
frequencies are rational multiples of one another: P = 2 pi / gcd(w_k). The walk over the tape tracks which
work values are affine in t (t, c t, t + c, ...) and which are free of t; a t-affine value that feeds anything
but sin/cos (or an affine operation) makes eta_d non-periodic as far as this test can tell (None). Each
frequency must be the double nearest a fraction p/q with q <= 1000 (0.5, 1.1 = 11/10, ...), so P is exact up
to the representation of the doubles w_k themselves, which the certificate records.
"""

from __future__ import annotations

import math
from fractions import Fraction

import casadi as ca

from ..verify.tape import tape_of

__all__ = ["reference_period"]

_MAX_DENOMINATOR = 1000


def _fraction(w: float) -> Fraction | None:
    f = Fraction(w).limit_denominator(_MAX_DENOMINATOR)
    return f if float(f) == w and f != 0 else None


def reference_period(eta_d: ca.SX, t: ca.SX) -> dict:
    """{"period": P or None, "frequencies": [w_k], "reason": ...} for the expression ``eta_d`` of the scalar t."""
    tape = tape_of(ca.Function("eta_d", [t], [eta_d]))
    affine: dict[int, float] = {}  # work index -> slope in t (value = slope t + const)
    const: dict[int, float | None] = {}  # work index -> value (None: free of t, value not tracked)
    freqs: list[float] = []
    for name, o, a, b, extra in tape.code:
        if name == "input":
            affine[o] = 1.0
            const.pop(o, None)
            continue
        if name == "const":
            const[o] = extra
            affine.pop(o, None)
            continue
        if name == "output":
            if a in affine and affine[a] != 0.0:
                return {"period": None, "frequencies": [], "reason": "eta_d grows affinely in t"}
            continue
        args = [a] if name not in _BINARY else [a, b]
        in_aff = [x for x in args if x in affine]
        if not in_aff:
            affine.pop(o, None)
            const[o] = None
            continue
        slope = _affine_result(name, args, affine, const)
        if slope is not None:
            affine[o] = slope
            const.pop(o, None)
        elif name in ("sin", "cos"):
            w = abs(affine[a])
            if w != 0.0:
                freqs.append(w)
            affine.pop(o, None)
            const[o] = None
        else:
            return {"period": None, "frequencies": [],
                    "reason": f"t enters eta_d through '{name}', not only sin/cos of w t + c"}
    if not freqs:
        return {"period": None, "frequencies": [], "reason": "eta_d has no periodic part in t"}
    fracs = [_fraction(w) for w in freqs]
    if any(f is None for f in fracs):
        return {"period": None, "frequencies": sorted(set(freqs)),
                "reason": "a frequency is not a fraction p/q with q <= 1000 (no common period)"}
    g = fracs[0]
    for f in fracs[1:]:
        g = Fraction(math.gcd(g.numerator * f.denominator, f.numerator * g.denominator), g.denominator * f.denominator)
    return {"period": 2 * math.pi / float(g), "frequencies": sorted(set(freqs)),
            "reason": f"sin/cos of w t + c only, w in {{{', '.join(f'{w:g}' for w in sorted(set(freqs)))}}} rad/s: "
                      f"P = 2 pi / gcd(w) = 2 pi / {g}"}


_BINARY = frozenset({"add", "sub", "mul", "div", "pow", "constpow", "fmin", "fmax", "lt", "le", "eq", "ne", "and_",
                     "or_", "if_else_zero", "atan2", "hypot"})


def _affine_result(name, args, affine, const) -> float | None:
    """The slope of an affine operation of affine/constant values, None when the result is not affine."""
    if name in ("neg",):
        return -affine[args[0]]
    if name == "twice":
        return 2.0 * affine[args[0]]
    if name == "assign":
        return affine[args[0]]
    if name in ("add", "sub"):
        a, b = args
        if a in affine and b in affine:
            return affine[a] + affine[b] if name == "add" else affine[a] - affine[b]
        if a in affine and b in const:
            return affine[a]
        if b in affine and a in const:
            return affine[b] if name == "add" else -affine[b]
        return None
    if name == "mul":
        a, b = args
        if a in affine and const.get(b) is not None:
            return affine[a] * const[b]
        if b in affine and const.get(a) is not None:
            return affine[b] * const[a]
        return None
    return None
