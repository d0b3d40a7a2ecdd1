"""The `sblf` command: config round trip, refused inputs, files written by `simulate`."""

import json
import subprocess
import sys

import numpy as np
import pytest

from sblf_tools.cli import main
from sblf_tools.paper.config import default_config
from sblf_tools.util.toml import load_toml

REQUIRED_ARRAYS = {"t": 1, "eta": 3, "eta_d": 3, "v": 3, "z1": 3, "z2": 3, "alpha1": 3, "alpha1_dot": 3, "tau": 3, "V1": 1}


def test_config_show_round_trips(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sblf_tools", "config", "show"], capture_output=True, text=True, check=True)
    path = tmp_path / "c.toml"
    path.write_text(out.stdout)
    assert load_toml(str(path)) == default_config()


def _write(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize(
    "toml,needles",
    [
        ("[gains]\nK3 = 1.0\n", ["unknown key 'gains.K3'", "K1, K2"]),
        ("[initial]\neta0 = [0.0, 9.5]\n", ["initial.eta0", "shape (3,)"]),
        ("[constraints]\nNc1 = [0.4, 11.0, 2.0]\n", ["Nb1[x]", "-0.1", "Nb1 > 0"]),
        ("[gains]\nK1 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]\n", ["gains.K1", "positive definite", "eigenvalues"]),
        ("[gains]\nK2 = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n", ["gains.K2", "not symmetric"]),
        ("[sim]\ndt = 0.0\n", ["sim.dt", "> 0.0"]),
        ("[sim]\ndt = -1e-3\n", ["sim.dt", "> 0.0"]),
        ("[initial]\neta0 = [0.3, 9.5, 0.0]\n", ["initial.eta0[0]", "z1_x(0)", "outside the barrier", "Nb1[x] = 0.2"]),
        ("[nn]\ncentres = \"grid\"\n", ["nn.centres", "random-pm1"]),
        ("[gains\n", ["not valid TOML"]),
    ],
)
def test_bad_input_is_refused_before_work(tmp_path, capsys, toml, needles):
    code = main(["simulate", "--law", "sblf-ideal", "--backend", "casadi", "--config", _write(tmp_path, toml), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    for needle in needles:
        assert needle in err, (needle, err)
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_negative_dt_on_command_line_is_refused(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "sblf_tools", "simulate", "--dt", "-0.01", "--backend", "casadi", "--out", str(tmp_path / "o")],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2 and "sim.dt" in proc.stderr and "Traceback" not in proc.stderr


def test_simulate_writes_schema(tmp_path):
    out = tmp_path / "o"
    code = main(["simulate", "--law", "sblf-ideal", "--backend", "casadi", "--t-final", "2", "--quiet", "--out", str(out)])
    assert code == 0
    traj = np.load(out / "trajectory.npz")
    n = traj["t"].size
    assert n == 201  # t = 0, 0.01, ..., 2 with store_every = 10 at dt = 1e-3
    for name, width in REQUIRED_ARRAYS.items():
        assert traj[name].shape == ((n,) if width == 1 else (n, width)), name
    run = json.loads((out / "run.json").read_text())
    for key in ("law", "variant", "config", "versions", "seed", "status", "message", "metrics"):
        assert key in run
    assert "wall_s" not in run  # machine-dependent: timings.json only
    timings = json.loads((out / "timings.json").read_text())
    assert timings["run"]["wall_s"] > 0 and set(timings["environment"]) >= {"python", "platform", "git_commit"}
    assert run["law"] == "sblf-ideal" and run["variant"] == "printed" and run["status"] == "completed"
    assert run["config"]["sim"]["t_final"] == 2.0 and run["config"]["gains"]["K2"][1][1] == 1600.0
    assert set(run["versions"]) >= {"casadi", "numpy", "scipy", "sblf_tools", "source_hash"}
    m = run["metrics"]
    assert set(m) == {"max_ratio", "min_gap", "min_gap_t", "constraint_violated", "first_violation_t", "rms_z1_tail",
                      "rms_z1_windows", "max_abs_tau", "max_eta_ratio"}
    assert len(m["max_ratio"]) == 3 and len(m["rms_z1_tail"]) == 3 and len(m["max_abs_tau"]) == 3
    assert run["verdict"]["class"] == "kept" and m["constraint_violated"] is False
    assert np.allclose(np.array(m["min_gap"]), 1.0 - np.array(m["max_ratio"]), rtol=0, atol=1e-15)
    # windowed rms per 10 s: one window of 2 s here, equal to the rms over all stored rows
    assert m["rms_z1_windows"]["rms"][0] == pytest.approx(np.sqrt(np.mean(traj["z1"] ** 2, axis=0)), rel=1e-12)
    ratio = np.abs(traj["z1"]) / (np.array(run["config"]["constraints"]["Nc1"]) - np.array(run["config"]["constraints"]["A0"]))
    assert np.all(ratio.max(axis=0) <= np.array(m["max_ratio"]) + 1e-15)
    assert np.abs(traj["tau"]).max(axis=0) == pytest.approx(np.array(m["max_abs_tau"]), rel=0.2)
