"""dV/dt in exact normal form: the tape replayed over Q (``verify.rational``), back as a CasADi expression.

Over Q with sin/cos as one circle variable, everything the law cancels cancels exactly: J J^T = I, the reference
terms of alpha1 and dV1/dt, the coupling. For the corrected vessel law, 107 instructions with six sin/cos
become -z1^T K1 z1 - z2^T K2 z2 + z2^T d_c. When the normal form is one branch (no piecewise choice) and free
of atoms, it is written back as a sum of monomials in the certificate's coordinates: every coefficient q is
stored as the double nearest q, and the interval arithmetic reads that double as the two-double enclosure of q
(:class:`ExactTape`), so the evaluation encloses the exact rational function. The gradient is differentiated
exactly (fmpq_mpoly.derivative, quotient rule) and written back the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction

import casadi as ca

from ..util.errors import NotExact, UnsupportedOp
from ..verify.rational import branches
from ..verify.tape import Tape, tape_of

__all__ = ["ExactTape", "normal_form", "NormalForm"]


@dataclass(frozen=True)
class ExactTape:
    """A tape whose constants stand for exact rationals: ``constants[double] = (lo, hi)`` encloses them."""

    tape: Tape
    constants: dict = field(default_factory=dict)

    @property
    def n_instructions(self) -> int:
        return self.tape.n_instructions

    @property
    def ops(self):
        return self.tape.ops


@dataclass(frozen=True)
class NormalForm:
    value: ExactTape
    grad: ExactTape  # [f; df/dy]
    text: str  # the normal form, printed
    terms: int
    denominator_terms: int


def _bounds(q: Fraction) -> tuple[float, float]:
    f = float(q)
    lo = f if Fraction(f) <= q else math.nextafter(f, -math.inf)
    hi = f if Fraction(f) >= q else math.nextafter(f, math.inf)
    return lo, hi


def _to_sx(poly, y: ca.SX, table: dict) -> ca.SX:
    """sum_k q_k prod_j y_j^e_kj, the q_k as their nearest doubles (enclosures in ``table``)."""
    out = ca.SX(0)
    for exps, coeff in poly.to_dict().items():
        q = Fraction(int(coeff.p), int(coeff.q))
        c = float(q)
        if Fraction(c) != q:
            lo, hi = _bounds(q)
            old = table.get(c)
            table[c] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
        term = ca.SX(c)
        for j, e in enumerate(exps[: y.shape[0]]):
            for _ in range(int(e)):  # products, not constpow: an exponent must never be a widened constant
                term = term * y[j]
        out = out + term
    return out


def normal_form(fn: ca.Function, names: list[str], constants, extra: ca.Function | None = None) -> NormalForm | None:
    """The exact normal form of the one-output Function ``fn`` of y (None: piecewise, atoms left, or not exact);
    ``extra`` (a Function of the same y) is added to it as it is, outside the normal form (a term that has none,
    e.g. the perturbed plant's M M_p^-1)."""
    n = len(names)
    try:
        found = list(branches(tape_of(fn), list(names), constants))
    except (NotExact, UnsupportedOp, ArithmeticError, ValueError):
        return None
    if len(found) != 1:
        return None
    ar, br = found[0]
    num, den = br.outputs[0][0]
    for poly in (num, den):
        if any(any(e for e in exps[n:]) for exps in poly.to_dict()):
            return None  # an atom survives: the form still holds sin/cos, exp or log
    y = ca.SX.sym("y", n)
    table: dict = {}
    f = _to_sx(num, y, table) / _to_sx(den, y, table) if not den.is_one() else _to_sx(num, y, table)
    grads = []
    for j in range(n):
        dn = num.derivative(j)
        if den.is_one():
            grads.append(_to_sx(dn, y, table))
        else:
            dd = den.derivative(j)
            grads.append(_to_sx(dn * den - num * dd, y, table) / _to_sx(den * den, y, table))
    text = str(num) if den.is_one() else f"({num}) / ({den})"
    if extra is not None:
        e = extra(y)
        f = f + e
        de = ca.jacobian(e, y)  # one reverse sweep over the term (per-coordinate sweeps gave far wider enclosures)
        grads = [g + de[0, j] for j, g in enumerate(grads)]
        text += " + (the plant box's term, as built)"
    value = ca.Function("cert_normal_form", [y], [ca.densify(f)])
    grad = ca.Function("cert_normal_form_grad", [y], [ca.densify(ca.vertcat(f, *grads))])
    return NormalForm(ExactTape(tape_of(value), dict(table)), ExactTape(tape_of(grad), dict(table)), text,
                      len(num.to_dict()), len(den.to_dict()))
