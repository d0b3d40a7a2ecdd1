"""Zhao, He, Ge, "Adaptive Neural Network Control of a Fully Actuated Marine Surface Vessel With Multiple Output
Constraints", IEEE TCST 22(4), 2014: the paper's design as a declaration.

    sblf simulate --design designs/zhao-he-ge-2014.py --law sblf-nn --variant corrected --out runs/paper

The declaration itself is :func:`sblf_tools.paper.paper_declaration` (the package's reference design, so that
``build_design`` and this file are one declaration, not two copies): Cybership II (eq. (1), Skjetne et al.
2005 coefficients), the reference (35), the SBLF (8) on |z1_i| < Nb1_i = Nc1_i - A0_i, and
- law "sblf-nn": the adaptive law (20) with update law (21); "sblf-ideal": the model-based law (18);
  "quad-nn" / "quad-ideal": the same with V1 = z1^T z1 / 2 (the paper's "without constraints");
- variant "printed": alpha1 (12) and the coupling of (18) as printed (hand-written, checked by the generated
  claims); "minimal": printed alpha1, derived coupling; "corrected": everything derived.
``config``: a scenario file (TOML, as ``sblf config show``) applied on the paper's Section IV defaults.
"""

from sblf_tools.paper.config import resolve
from sblf_tools.paper.declaration import paper_declaration
from sblf_tools.util.toml import load_toml

VARIANTS = ("printed", "minimal", "corrected")
LAWS = ("sblf-nn", "sblf-ideal", "quad-nn", "quad-ideal")


def declare(law: str = "sblf-nn", variant: str = "corrected", config: str | None = None):
    if law not in LAWS:
        raise ValueError(f"law = {law!r} is not valid; valid: {', '.join(LAWS)}")
    _, scenario = resolve(load_toml(config) if config else None)
    return paper_declaration(scenario, law, variant)
