"""A CasADi SX Function's instruction list, replayed in another arithmetic (balls, a prime field, ...).

The claims are never re-derived by hand for the proofs: the very graph that the double-precision sampler
evaluates (``Claim.function``) is walked instruction by instruction (``Function.instruction_id/input/output/
constant``, the ``casadi.OP_*`` codes), with each operation supplied by an *arithmetic* object. An
arithmetic is any object with the methods named in :data:`UNARY` / :data:`BINARY` (``add``, ``sin``, ...) and
``const(x: float)``; an operation it lacks makes :func:`run` raise :class:`UnsupportedOp` naming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca

from ..util.errors import UnsupportedOp

__all__ = ["Tape", "UnsupportedOp", "tape_of", "run", "op_names"]

UNARY = {
    ca.OP_NEG: "neg", ca.OP_SQ: "sq", ca.OP_TWICE: "twice", ca.OP_INV: "inv", ca.OP_SQRT: "sqrt",
    ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_EXP: "exp", ca.OP_LOG: "log",
    ca.OP_LOG1P: "log1p", ca.OP_EXPM1: "expm1", ca.OP_FABS: "fabs", ca.OP_NOT: "not_", ca.OP_TANH: "tanh",
    ca.OP_SINH: "sinh", ca.OP_COSH: "cosh", ca.OP_ATAN: "atan", ca.OP_SIGN: "sign", ca.OP_ASSIGN: "assign",
}
BINARY = {
    ca.OP_ADD: "add", ca.OP_SUB: "sub", ca.OP_MUL: "mul", ca.OP_DIV: "div", ca.OP_POW: "pow",
    ca.OP_CONSTPOW: "constpow", ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_LT: "lt", ca.OP_LE: "le",
    ca.OP_EQ: "eq", ca.OP_NE: "ne", ca.OP_AND: "and_", ca.OP_OR: "or_", ca.OP_IF_ELSE_ZERO: "if_else_zero",
    ca.OP_ATAN2: "atan2", ca.OP_HYPOT: "hypot",
}
_NAMES = {getattr(ca, k): k[3:].lower() for k in dir(ca) if k.startswith("OP_")}


def op_names(f: ca.Function) -> list[str]:
    """The distinct operation names of an SX Function (for reports)."""
    return sorted({_NAMES.get(f.instruction_id(k), str(f.instruction_id(k))) for k in range(f.n_instructions())})


@dataclass(frozen=True)
class Tape:
    """Instructions ``(name, out, a, b, extra)``: ``name`` is an arithmetic method, ``"input"`` (extra =
    (input, nonzero)), ``"output"`` (extra = (output, nonzero)) or ``"const"`` (extra = the double)."""

    code: tuple
    n_work: int
    in_sizes: tuple
    out_sizes: tuple
    name: str
    ops: tuple  # distinct operation names

    @property
    def n_instructions(self) -> int:
        return len(self.code)


def tape_of(f: ca.Function) -> Tape:
    """The instruction list of an SX Function (``f.is_a('SXFunction')``)."""
    if not f.is_a("SXFunction"):
        raise UnsupportedOp(f"{f.name()}: only SX Functions have a walkable instruction list")
    code = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins, outs = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            code.append(("input", outs[0], 0, 0, (ins[0], ins[1])))
        elif op == ca.OP_OUTPUT:
            code.append(("output", 0, ins[0], 0, (outs[0], outs[1])))
        elif op == ca.OP_CONST:
            code.append(("const", outs[0], 0, 0, float(f.instruction_constant(k))))
        elif op in UNARY:
            code.append((UNARY[op], outs[0], ins[0], 0, None))
        elif op in BINARY:
            code.append((BINARY[op], outs[0], ins[0], ins[1], None))
        else:
            raise UnsupportedOp(f"{f.name()}: operation {_NAMES.get(op, op)} has no replay")
    return Tape(
        code=tuple(code), n_work=int(f.sz_w()),
        in_sizes=tuple(f.nnz_in(i) for i in range(f.n_in())),
        out_sizes=tuple(f.nnz_out(i) for i in range(f.n_out())),
        name=f.name(), ops=tuple(sorted({c[0] for c in code} - {"input", "output"})),
    )


def run(tape: Tape, inputs: Sequence[Sequence[Any]], ar) -> list[list]:
    """Evaluate the tape on ``inputs`` (one sequence of arithmetic values per Function input, dense) with the
    arithmetic ``ar``; returns the outputs as lists (dense, column-major like CasADi's nonzeros)."""
    methods = {}
    for name in tape.ops:
        if name == "const":
            continue
        m = getattr(ar, name, None)
        if m is None:
            raise UnsupportedOp(f"{tape.name}: the {type(ar).__name__} arithmetic has no '{name}'")
        methods[name] = m
    const = ar.const
    w: list = [None] * max(tape.n_work, 1)
    outs = [[None] * n for n in tape.out_sizes]
    for name, o, a, b, extra in tape.code:
        if name == "input":
            w[o] = inputs[extra[0]][extra[1]]
        elif name == "output":
            outs[extra[0]][extra[1]] = w[a]
        elif name == "const":
            w[o] = const(extra)
        elif name in _BINARY_NAMES:
            w[o] = methods[name](w[a], w[b])
        else:
            w[o] = methods[name](w[a])
    zero = None
    for lst in outs:  # structural zeros of a dense output never appear in the code
        for i, v in enumerate(lst):
            if v is None:
                zero = const(0.0) if zero is None else zero
                lst[i] = zero
    return outs


_BINARY_NAMES = frozenset(BINARY.values())
