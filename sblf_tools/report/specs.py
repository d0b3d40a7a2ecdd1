"""The runs of the paper's report (Section IV and the studies around it), their configurations, and the rule
that picks the tuned design from the design study."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..paper.config import SCENARIOS, resolve, scenario_overlay
from ..util.toml import merge_tables

__all__ = ["REPORT_STORE_EVERY", "RunSpec", "default_runs", "NO_NN", "ADAPTIVE_RUNS", "BASELINE_RUNS", "OVERLAY_RUNS",
           "SWEEP_GRID", "TUNING_RULE", "tuned_pick", "spec_config"]


REPORT_STORE_EVERY = 50  # 0.05 s at dt = 1e-3: figures stay sharp, reports/paper stays small in git


@dataclass(frozen=True)
class RunSpec:
    name: str
    law: str
    variant: str
    scenario: str = "paper"
    role: str = ""
    figures: tuple[str, ...] = ("eta", "z1", "z2", "tau")
    extra: dict = field(default_factory=dict)


def default_runs() -> list[RunSpec]:
    return [
        RunSpec("sblf-nn_printed", "sblf-nn", "printed", role="Figs. 2-5: adaptive SBLF law (20)-(21) as printed",
                figures=("eta", "z1", "z2", "tau", "lyapunov", "nn_fit")),
        RunSpec("sblf-nn_minimal", "sblf-nn", "minimal",
                role="Figs. 2-5, minimal correction (printed alpha1, coupling J^T Lambda^-1 z1)", figures=("z1",)),
        RunSpec("sblf-nn_corrected", "sblf-nn", "corrected", role="Figs. 2-5 with the corrected laws",
                figures=("eta", "z1", "z2", "tau", "nn_fit")),
        RunSpec("quad-nn_printed", "quad-nn", "printed", role="Figs. 6-9: the same adaptive design without constraints",
                figures=("eta", "z1", "z2", "tau")),
        RunSpec("sblf-ideal_printed", "sblf-ideal", "printed", role="reference: model-based law (18) as printed",
                figures=("z1",)),
        RunSpec("sblf-ideal_corrected", "sblf-ideal", "corrected", role="reference: model-based law (18), corrected",
                figures=("z1",)),
        RunSpec("quad-ideal_printed", "quad-ideal", "printed", role="reference: model-based law, quadratic V1",
                figures=("z1",)),
        RunSpec("paper-high-gain_sblf-nn", "sblf-nn", SCENARIOS["paper-high-gain"]["_variant"],
                scenario="paper-high-gain", role="Gamma_i = 10 I, K2 x 3 (the sweep's pick; formerly `paper-tuned`)",
                figures=("eta", "z1", "z2", "tau", "nn_fit")),
        RunSpec("paper-high-gain_no-nn", "sblf-nn", SCENARIOS["paper-high-gain"]["_variant"],
                scenario="paper-high-gain", role="the same gains with no network (nn.adapt = false, W = 0)",
                figures=("z1",), extra=NO_NN),
        RunSpec("nn-box_sblf-nn", "sblf-nn", SCENARIOS["nn-box"]["_variant"], scenario="nn-box",
                role="a network that learns: 64 nodes, centres spread over the input range, K2 x 10",
                figures=("eta", "z1", "tau", "nn_fit")),
        RunSpec("nn-box_no-nn", "sblf-nn", SCENARIOS["nn-box"]["_variant"], scenario="nn-box",
                role="the same gains with no network (nn.adapt = false, W = 0)", figures=("z1",), extra=NO_NN),
    ]


# The no-NN baseline: W_hat frozen at 0, so W^T S(Z) = 0 for any basis; 4 nodes per output give the same
# closed loop as 512 with a 18-state (not 1542-state) system for the reference integrator to re-check.
NO_NN = {"nn": {"adapt": False, "W0": 0.0, "nodes": [4, 4, 4]}}


# Runs whose network the learning diagnostics examine (learning.json), and their saved no-NN baselines.
ADAPTIVE_RUNS = ("sblf-nn_printed", "sblf-nn_minimal", "sblf-nn_corrected", "paper-high-gain_sblf-nn", "nn-box_sblf-nn")


BASELINE_RUNS = {"paper-high-gain_sblf-nn": "paper-high-gain_no-nn", "nn-box_sblf-nn": "nn-box_no-nn"}


OVERLAY_RUNS = ("sblf-nn_printed", "sblf-nn_minimal", "sblf-nn_corrected", "paper-high-gain_sblf-nn",
                "paper-high-gain_no-nn", "nn-box_sblf-nn", "nn-box_no-nn")


# The design study shown in the report (and used to pick paper-high-gain): NN rate x feedback gain.
SWEEP_GRID = [("nn.gamma", [0.01, 1.0, 10.0]), ("gains.K2_scale", [1.0, 3.0, 10.0])]


TUNING_RULE = ("verdict `kept` over the 100 s (re-checked by the reference integrator) with max_i |z1_i|/Nb_i <= 0.9, "
               "then the smallest peak max_i max_t |tau_i|")


def tuned_pick(rows: list[dict]) -> dict | None:
    """The sweep point TUNING_RULE selects (None if no point is kept with max ratio <= 0.9)."""
    ok = [r for r in rows if r.get("verdict", "kept" if r["status"] == "completed" else None) == "kept"
          and r["status"] == "completed" and r.get("max_ratio") is not None and r["max_ratio"] <= 0.9]
    if not ok:
        return None
    return min(ok, key=lambda r: max(r["max_abs_tau"]))


def spec_config(spec: RunSpec) -> dict:
    cfg = scenario_overlay(spec.scenario)
    if spec.extra:
        cfg = merge_tables(merge_tables(resolve()[0], cfg), spec.extra)
    cfg.setdefault("sim", {})
    cfg["sim"] = {**cfg["sim"], "store_every": REPORT_STORE_EVERY}
    return cfg


# `sblf certify` in the paper's report (section "Certified guarantees"): (name, scenario, law, variant, [certify] table).
# The box set is the one of benchmarks/certify.json; the adaptive vessel runs search for a crossing only (their
# certificates do not close), over 2 s with 8 runs: each 1542-state run costs ~4 ms per step compiled.
# Every condition ends by its box count, never by the clock (budget_seconds far above it): the same bytes everywhere.
_BOX = {"z1_frac": 0.5, "z2_max": 0.1, "budget_seconds": 36000.0}
_BOX_D = {**_BOX, "d_max": [1.0, 1.0, 0.1]}  # N, N, N m: Table I's disturbance scale (issue 20's measured set)
_NN_SEARCH = {"montecarlo_runs": 8, "montecarlo_horizon": 2.0, "budget_seconds": 36000.0}
PAPER_CERTIFICATES = (
    ("sblf-ideal_corrected_box", "paper", "sblf-ideal", "corrected", _BOX_D,
     "model-based (18), corrected: box set, d_c bound (1, 1, 0.1)"),
    ("sblf-ideal_printed_box", "paper", "sblf-ideal", "printed", {**_BOX_D, "budget_boxes": 300_000},
     "model-based (18) as printed: box set, d_c bound (1, 1, 0.1)"),
    ("sblf-nn_corrected_paper-ic", "paper", "sblf-nn", "corrected", _NN_SEARCH,
     "adaptive (20)-(21), corrected, printed parameters: the paper's initial state"),
    ("sblf-nn_corrected_box", "paper", "sblf-nn", "corrected", {**_BOX, **_NN_SEARCH},
     "adaptive (20)-(21), corrected, printed parameters: box set"),
    ("paper-high-gain_sblf-nn-corrected_box", "paper-high-gain", "sblf-nn", "corrected", {**_BOX, **_NN_SEARCH},
     "adaptive (20)-(21), corrected, paper-high-gain (Gamma = 10 I, K2 x 3): box set"),
    ("paper-high-gain_sblf-nn_paper-ic", "paper-high-gain", "sblf-nn", None, _NN_SEARCH,
     "adaptive (20)-(21) as printed, paper-high-gain (Gamma = 10 I, K2 x 3): the paper's initial state"),
)
