"""`sblf sweep`: grid parsing, broadcasting, parallel runs equal direct runs, failures recorded, resume."""

import json
import os

import numpy as np
import pytest

from sblf_tools.paper.config import resolve
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import run
from sblf_tools.studies.sweep import (
    _worker_init,
    _worker_run,
    apply_point,
    grid_points,
    parse_param,
    point_id,
    run_sweep,
)
from sblf_tools.util.errors import ConfigError


def test_parse_param_and_grid():
    assert parse_param("nn.gamma=0.01,0.1") == ("nn.gamma", [0.01, 0.1])
    assert parse_param("gains.K2_scale=1,10") == ("gains.K2_scale", [1, 10])
    with pytest.raises(ConfigError, match="unknown configuration key"):
        parse_param("nn.gama=1")
    with pytest.raises(ConfigError, match="KEY=V1,V2"):
        parse_param("nn.gamma")
    with pytest.raises(ConfigError, match="scale -1"):
        parse_param("gains.K2_scale=-1")
    pts = grid_points([("a.b", [1, 2]), ("c.d", [3, 4, 5])])
    assert len(pts) == 6 and pts[0] == {"a.b": 1, "c.d": 3} and pts[-1] == {"a.b": 2, "c.d": 5}


def test_apply_point_broadcasts_and_scales():
    cfg = apply_point({}, {"nn.gamma": 2.0, "gains.K2_scale": 10, "nn.width": 5.0})
    sc = resolve(cfg)[1]
    np.testing.assert_array_equal(sc.gamma, [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(np.diag(sc.K2), [11000.0, 16000.0, 1100.0])
    assert sc.width == 5.0


def test_sweep_matches_direct_runs_and_resumes(tmp_path):
    params = [("nn.gamma", [0.01, 10.0]), ("gains.K2_scale", [1.0, 3.0])]
    base = {"sim": {"t_final": 0.3}}
    out = tmp_path / "sw"
    rows = run_sweep(params, base, "sblf-nn", "printed", str(out), workers=2, backend="casadi", quiet=True)
    assert len(rows) == 4 and all(r["status"] == "completed" for r in rows)
    # a sweep point equals the same configuration run directly (numeric, not parametric, graph)
    point = {"nn.gamma": 10.0, "gains.K2_scale": 3.0}
    direct, _ = run(prepare(apply_point(base, point), "sblf-nn", "printed"), backend="casadi")
    row = next(r for r in rows if r["params"] == point)
    assert row["max_ratio"] == pytest.approx(max(direct.metrics["max_ratio"]), rel=1e-12)
    np.testing.assert_allclose(row["max_abs_tau"], direct.metrics["max_abs_tau"], rtol=1e-12)
    for name in ("results.csv", "results.json", "heatmap_max_ratio.png", "heatmap_max_ratio.svg"):
        assert (out / name).exists(), name
    table = json.loads((out / "results.json").read_text())
    assert [p["params"] for p in table["points"]] == grid_points(params)
    # interrupted sweep: one point lost; the rerun recomputes only that one
    lost = point_id(grid_points(params)[1])
    os.remove(out / "points" / lost / "run.json")
    keep = point_id(grid_points(params)[0])
    mtime = os.stat(out / "points" / keep / "run.json").st_mtime_ns
    rows2 = run_sweep(params, base, "sblf-nn", "printed", str(out), workers=1, backend="casadi", quiet=True)
    assert os.stat(out / "points" / keep / "run.json").st_mtime_ns == mtime
    resumed = set(json.loads((out / "timings.json").read_text())["sweep"]["resumed"])
    assert keep in resumed and lost not in resumed  # which points were reused: timings.json, not results.json
    assert [r["max_ratio"] for r in rows2] == [r["max_ratio"] for r in rows]
    # a different base configuration (or law, variant, code) never reuses the saved points
    rows3 = run_sweep(params, {"sim": {"t_final": 0.2}}, "sblf-nn", "printed", str(out), workers=1,
                      backend="casadi", quiet=True)
    assert not any(r.get("resumed") for r in rows3)
    rows4 = run_sweep(params, {"sim": {"t_final": 0.2}}, "sblf-nn", "corrected", str(out), workers=1,
                      backend="casadi", quiet=True)
    assert not any(r.get("resumed") for r in rows4)


def test_failing_point_is_recorded_with_reason(tmp_path):
    _worker_init("sblf-ideal", "printed", "casadi")
    row = _worker_run({"nn.width": -1.0}, {"sim": {"t_final": 0.1}}, str(tmp_path))
    assert row["status"] == "failed" and "nn.width" in row["message"]
    ok = _worker_run({"nn.width": 2.0}, {"sim": {"t_final": 0.1}}, str(tmp_path))
    assert ok["status"] == "completed"


def test_invalid_point_refused_before_any_run(tmp_path):
    with pytest.raises(ConfigError, match="sim.dt"):
        run_sweep([("sim.dt", [1e-3, -1.0])], {}, "sblf-ideal", "printed", str(tmp_path / "s"), backend="casadi", quiet=True)
    assert not (tmp_path / "s").exists()
