"""A claims file of your own, as `sblf verify --claims-file derivations/examples/mine.py --out out/mine` runs it.

A claims file defines ``claims(ctx)`` returning a list of :class:`sblf_tools.verify.Claim`; ``ctx`` holds the
paper's design (``ctx.design(law, variant)``) for claims about it. Each claim states lhs (<=|==) rhs over a
domain of named variables; the verifier samples it, searches for counterexamples, re-evaluates every
candidate in >= 128-bit ball arithmetic and tries to prove it (exact zero test for identities, branch and
bound in ball arithmetic for inequalities). The three claims below come out proved, refuted and proved.
"""

from __future__ import annotations

import casadi as ca

from sblf_tools.verify import Claim, Domain, Var


def claims(ctx):
    u = ca.SX.sym("u")
    z = ca.SX.sym("z")
    kb = 0.5  # a barrier bound of your design
    near_barrier = Domain([Var.of(z, -kb, kb, name="z", gap=1e-300)])  # |z| < kb, down to a gap of 1e-300
    return [
        # log(1 + u) <= u on u > -1: the inequality behind log-type barriers (proved by ball arithmetic)
        Claim("log1p-bound", r"\log(1+u) \le u", ca.log1p(u), u, Domain([Var.of(u, -0.5, 3.0, name="u")]),
              kind="inequality"),
        # a false inequality on purpose: u^2 <= u fails for u > 1 (refuted, with a counterexample)
        Claim("square-bound", r"u^2 \le u", u**2, u, Domain([Var.of(u, -0.5, 3.0, name="u")]), kind="inequality"),
        # the derivative of the scalar SBLF V = 1/2 log(kb^2/(kb^2 - z^2)) is z/(kb^2 - z^2) (an identity, exact)
        Claim("sblf-gradient", r"\partial_z \tfrac12\log\frac{k_b^2}{k_b^2-z^2} = \frac{z}{k_b^2-z^2}",
              ca.jacobian(0.5 * ca.log(kb**2 / (kb**2 - z**2)), z), z / (kb**2 - z**2), near_barrier),
    ]
