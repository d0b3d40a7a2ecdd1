"""Runtime parameters p: the parametric graph equals the numeric one, for the scenario's p and for others."""

import numpy as np
import pytest

from sblf_tools.paper.config import resolve
from sblf_tools.paper.design import PARAM_LAYOUT, param_values
from sblf_tools.paper.preparation import prepare


def _point(prep, rng):
    x = prep.x0().copy()
    x[:6] += rng.normal(0, 0.05, 6)
    x[6:] = rng.normal(0, 1.0, x.size - 6)
    return 0.37, x


@pytest.mark.parametrize("law", ["sblf-nn", "quad-ideal"])
def test_parametric_equals_numeric_for_other_parameters(law, rng):
    cfg = {"nn": {"gamma": [0.5, 2.0, 3.0], "width": 7.0, "sigma": [0.2, 0.3, 0.4]},
           "gains": {"K1": [2.0, 3.0, 4.0], "K2": [500.0, 700.0, 90.0]}, "pinv": {"delta": 1e-3}}
    numeric = prepare(cfg, law, "printed")
    para = prepare(None, law, "printed", parametric=True)
    assert para.loop.is_parametric and not numeric.loop.is_parametric
    p_other = param_values(resolve(cfg)[1])
    t, x = _point(numeric, rng)
    a = np.asarray(numeric.loop.rhs(t, x)).ravel()
    b = np.asarray(para.loop.rhs(t, x, p_other)).ravel()
    np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-13 * np.abs(a).max())
    # and the paper's own numbers reproduce the default numeric design
    default = prepare(None, law, "printed")
    c = np.asarray(default.loop.rhs(t, x)).ravel()
    d = np.asarray(para.loop.rhs(t, x, para.loop.p_value)).ravel()
    np.testing.assert_allclose(d, c, rtol=1e-13, atol=1e-13 * np.abs(c).max())
    assert not np.allclose(a, c)  # the parameters matter


def test_param_layout_round_trip():
    sc = resolve({"gains": {"K1": [[1.0, 0.2, 0.0], [0.2, 2.0, 0.0], [0.0, 0.0, 3.0]]}})[1]
    p = param_values(sc)
    assert p.size == sum(r * c for _, (r, c) in PARAM_LAYOUT)
    np.testing.assert_array_equal(p[3:12].reshape(3, 3, order="F"), sc.K1)
