"""Bad input, interruption and output-directory safety of simulate / sweep / reproduce / config (issue 10).

Every bad input ends with exit code 2 and one line on stderr that names the value and what is valid, before
any long work; nothing is a traceback, nothing is silently accepted.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sblf_tools.cli import main
from sblf_tools.paper.config import MAX_NODES, resolve
from sblf_tools.paper.preparation import prepare
from sblf_tools.run import run
from sblf_tools.sim.simulate import CasadiBackend, simulate
from sblf_tools.studies.sweep import parse_param, run_sweep
from sblf_tools.util import interrupt
from sblf_tools.util.errors import ConfigError, UsageError
from sblf_tools.util.outdir import MANIFEST

FAST = ["--law", "sblf-ideal", "--backend", "casadi", "--quiet"]


def _files(tmp_path: Path) -> dict:
    afile = tmp_path / "afile"
    afile.write_text("not a directory")
    bad_utf8 = tmp_path / "bad.toml"
    bad_utf8.write_bytes(b"\xff\xfe[sim]\n")
    nodes = tmp_path / "nodes.toml"
    nodes.write_text("[nn]\nnodes = 1000000\n")
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[sim]\nhorizon = 3\n")
    return {"afile": str(afile), "bad_utf8": str(bad_utf8), "nodes": str(nodes), "unknown": str(unknown),
            "dir": str(tmp_path), "missing": str(tmp_path / "missing.toml"), "out": str(tmp_path / "out")}


# (argv template, fragments the one-line message must contain)
BAD_CLI = [
    (["simulate", *FAST, "--t-final", "0.5", "--out", "{afile}"], ["--out", "afile", "not a directory"]),
    (["simulate", *FAST, "--t-final", "0.5", "--out", "{afile}/sub"], ["lies below", "which is a file"]),
    (["simulate", *FAST, "--t-final", "0.5", "--out", "/proc/sblf-no-such-dir/x"], ["not writable"]),
    (["simulate", *FAST, "--t-final", "1e12", "--out", "{out}"], ["1e+15 steps", "at most 1e+08 steps"]),
    (["simulate", *FAST, "--t-final", "1", "--dt", "1e-300", "--out", "{out}"], ["budget", "at most"]),
    (["simulate", *FAST, "--t-final", "0.5", "--dt", "0.3", "--out", "{out}"], ["whole number of steps", "0.3 or 0.6"]),
    (["simulate", *FAST, "--t-final", "nan", "--out", "{out}"], ["sim.t_final", "finite"]),
    (["simulate", *FAST, "--t-final", "-1", "--out", "{out}"], ["sim.t_final", "> 0"]),
    (["simulate", *FAST, "--config", "{dir}", "--out", "{out}"], ["is a directory", "TOML file"]),
    (["simulate", *FAST, "--config", "{bad_utf8}", "--out", "{out}"], ["not UTF-8"]),
    (["simulate", *FAST, "--config", "{missing}", "--out", "{out}"], ["not found"]),
    (["simulate", *FAST, "--config", "{unknown}", "--out", "{out}"], ["unknown key 'sim.horizon'", "valid keys"]),
    (["simulate", *FAST, "--config", "{nodes}", "--out", "{out}"], ["nn.nodes", f"1 to {MAX_NODES}"]),
    (["simulate", *FAST, "--rtol", "-1", "--out", "{out}"], ["rtol"]),
    (["simulate", *FAST, "--near-gap", "2", "--out", "{out}"], ["near_gap = 2.0", "0 < near_gap < 1"]),
    (["sweep", "--param", "nn.gamma=0.1", "--param", "nn.gamma=1", "--out", "{out}"], ["given twice"]),
    (["sweep", "--param", "nn.gamma=0.1,,0.2", "--out", "{out}"], ["empty value at position 2"]),
    (["sweep", "--param", "nn.gamma=0.1,0.1", "--out", "{out}"], ["given twice"]),
    (["sweep", "--param", "nn.gamma=", "--out", "{out}"], ["no values"]),
    (["sweep", "--param", "nn.gama=1", "--out", "{out}"], ["unknown configuration key", "nn.gamma"]),
    (["sweep", "--param", "gains.K2_scale=0", "--out", "{out}"], ["scale", "> 0"]),
    (["sweep", "--param", "nn.gamma=1", "--workers", "0", "--out", "{out}"], ["workers", ">= 1"]),
    (["sweep", "--param", "nn.gamma=1", "--workers", "-2", "--out", "{out}"], ["workers", ">= 1"]),
    (["sweep", "--param", "nn.gamma=1", "--out", "{afile}"], ["not a directory"]),
    (["reproduce", "--out", "{afile}", "--quiet"], ["not a directory"]),
]


@pytest.mark.parametrize("argv,needles", BAD_CLI, ids=[" ".join(a[:1] + a[-4:]) for a, _ in BAD_CLI])
def test_bad_cli_input_exits_2_with_one_line(tmp_path, capsys, argv, needles):
    paths = _files(tmp_path)
    t0 = time.perf_counter()
    code = main([a.format(**paths) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sblf: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)
    assert time.perf_counter() - t0 < 20.0  # refused before any long work
    assert not (tmp_path / "out" / "run.json").exists()


def test_the_config_file_accepts_what_param_accepts():
    # a scalar for a per-axis vector (nn.gamma) and for a gain matrix (c I), as `--param` broadcasts them
    cfg, sc = resolve({"nn": {"gamma": 0.5, "sigma": 0.2}, "gains": {"K1": 2.0}})
    assert sc.gamma.tolist() == [0.5] * 3 and sc.sigma.tolist() == [0.2] * 3
    assert np.array_equal(sc.K1, 2.0 * np.eye(3))
    # top-level keys sweep like the others
    assert parse_param("seed=1,2") == ("seed", [1, 2])


@pytest.mark.parametrize("kwargs,needle", [
    ({"dt": -1e-3}, "dt = -0.001"), ({"dt": float("nan")}, "dt = nan"), ({"n_steps": -5}, "n_steps = -5"),
    ({"n_steps": 0}, "n_steps = 0"), ({"store_every": 0}, "store_every = 0"), ({"n_steps": 2.5}, "n_steps = 2.5"),
    ({"divergence_limit": 0.0}, "divergence_limit"),
])
def test_simulate_api_refuses_bad_loop_arguments(kwargs, needle):
    prep = prepare({"sim": {"t_final": 0.01}}, law="sblf-ideal")
    args = {"dt": 1e-3, "n_steps": 10, "store_every": 1, "divergence_limit": 1e8, **kwargs}
    with pytest.raises(UsageError, match="valid"):
        try:
            simulate(prep.loop, prep.x0(), args["dt"], args["n_steps"], CasadiBackend(prep.loop, "rk4"),
                     store_every=args["store_every"], divergence_limit=args["divergence_limit"])
        except UsageError as exc:
            assert needle in str(exc)
            raise


@pytest.mark.parametrize("call,needle", [
    (lambda: prepare(5), "mapping of sections"),
    (lambda: prepare("sim.t_final=3"), "mapping of sections"),
    (lambda: prepare({}, law="sblf"), "law = 'sblf'"),
    (lambda: prepare({}, variant="fixed"), "variant = 'fixed'"),
])
def test_prepare_refuses_bad_arguments(call, needle):
    with pytest.raises(ConfigError, match="valid") as info:
        call()
    assert needle in str(info.value)


def test_last_step_is_stored_whatever_store_every(tmp_path):
    prep = prepare({"sim": {"t_final": 0.013, "store_every": 5}}, law="sblf-ideal")
    result, _ = run(prep, backend="casadi")
    assert result.arrays["t"][-1] == pytest.approx(0.013, abs=1e-15)
    prep = prepare({"sim": {"t_final": 0.004, "store_every": 50}}, law="sblf-ideal")  # store_every > steps
    result, _ = run(prep, backend="casadi")
    assert result.arrays["t"].tolist() == pytest.approx([0.0, 0.004], abs=1e-15)


def test_an_interrupt_request_ends_the_run_with_its_partial_trajectory(tmp_path):
    prep = prepare({"sim": {"t_final": 1.0}}, law="sblf-ideal")

    class StopAfterFirstChunk(CasadiBackend):
        def advance(self, *args):
            chunk = super().advance(*args)
            interrupt._state["signal"] = "SIGINT"  # as the guard's handler does on Ctrl-C
            return chunk

    try:
        result = simulate(prep.loop, prep.x0(), 1e-3, 1000, StopAfterFirstChunk(prep.loop, "rk4"), store_every=10,
                          chunk_steps=300)
    finally:
        interrupt.clear()
    assert result.status == "interrupted" and "interrupted by SIGINT at t = 0.3 s" in result.message
    assert result.arrays["t"][-1] == pytest.approx(0.3) and result.extra["stop"]["t"] == pytest.approx(0.3)


def test_sigint_during_simulate_writes_the_partial_run(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "sblf_tools.cli", "simulate", "--scenario", "paper-high-gain",
                             "--backend", "casadi", "--t-final", "100", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:  # the first progress line: the step loop is running
            if line.strip().startswith("t = "):
                break
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "interrupted" and rec["verdict"]["class"] == "interrupted"
    assert rec["metrics"]["constraint_violated"] is None and "SIGINT" in rec["message"]
    t = np.load(out / "trajectory.npz")["t"]
    assert 0.0 < t[-1] < 100.0 and t[-1] == pytest.approx(rec["verdict"]["t"])
    assert "recheck" not in rec  # an interrupted run is not re-examined


def test_foreign_files_are_refused_kept_with_force_and_own_stale_files_removed(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    args = ["simulate", *FAST, "--t-final", "0.05", "--out", str(out)]
    assert main(args) == 2 and "notes.txt" in capsys.readouterr().err
    assert main(args + ["--force"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    assert listed == {"run.json", "trajectory.npz", "timings.json"}
    # an output of an earlier kind that this run does not write is removed, because sblf wrote it
    (out / "recheck_trajectory.npz").write_bytes(b"old")
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["files"].append("recheck_trajectory.npz")
    (out / MANIFEST).write_text(json.dumps(manifest))
    assert main(args) == 2  # notes.txt is still foreign: refused without --force ...
    assert main(args + ["--force"]) == 0  # ... and with it, kept
    assert not (out / "recheck_trajectory.npz").exists() and (out / "notes.txt").exists()


def test_a_sweep_never_deletes_a_users_file(tmp_path):
    out = tmp_path / "sweep"
    params = [("sim.t_final", [0.05, 0.1])]
    base = {"sim": {"store_every": 10}}
    run_sweep(params, base, "sblf-ideal", "printed", str(out), workers=1, quiet=True)
    (out / "points" / "mine.txt").write_text("keep me")
    with pytest.raises(UsageError, match="mine.txt"):
        run_sweep(params, base, "sblf-ideal", "printed", str(out), workers=1, quiet=True)
    run_sweep([("sim.t_final", [0.05])], base, "sblf-ideal", "printed", str(out), workers=1, quiet=True,
              force=True, resume=False)
    assert (out / "points" / "mine.txt").read_text() == "keep me"
    ids = {p.name for p in (out / "points").iterdir() if p.is_dir()}
    assert len(ids) == 1  # the point of the earlier grid that this one dropped is removed (it was sblf's)


def _tree_bytes(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "timings.json"}


def test_same_command_twice_gives_byte_identical_outputs_without_machine_data(tmp_path):
    for name in ("a", "b"):
        assert main(["simulate", *FAST, "--t-final", "0.2", "--out", str(tmp_path / name / "run")]) == 0
        assert main(["sweep", "--param", "sim.t_final=0.05,0.1", "--law", "sblf-ideal", "--backend", "casadi",
                     "--workers", "1", "--quiet", "--out", str(tmp_path / name / "sweep")]) == 0
    a, b = _tree_bytes(tmp_path / "a"), _tree_bytes(tmp_path / "b")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a), [k for k in a if a[k] != b.get(k)]
    for rel, data in a.items():
        if rel.endswith((".json", ".csv", ".svg")):
            text = data.decode()
            assert str(tmp_path) not in text and "/work/" not in text and "wall_s" not in text, rel
            assert "git_commit" not in text and "platform" not in text, rel
    timings = json.loads((tmp_path / "a" / "run" / "timings.json").read_text())
    assert timings["run"]["wall_s"] > 0 and timings["environment"]["python"]


def test_an_interrupted_sweep_keeps_its_points_and_the_rerun_resumes(tmp_path, monkeypatch):
    import sblf_tools.studies.sweep as sweep_mod

    real = sweep_mod.as_completed

    def interrupted_after_first(futures):
        it = real(futures)
        yield next(it)
        raise KeyboardInterrupt  # as Ctrl-C (or SIGTERM, via the cli) in the parent

    out = tmp_path / "sweep"
    params = [("sim.t_final", [0.05, 0.1, 0.15])]
    base = {"sim": {"store_every": 10}}
    monkeypatch.setattr(sweep_mod, "as_completed", interrupted_after_first)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(params, base, "sblf-ideal", "printed", str(out), workers=1, quiet=True)
    listed = set(json.loads((out / MANIFEST).read_text())["files"])
    finished = {p.parent.name for p in (out / "points").glob("*/point.json")}
    assert finished and {f"points/{pid}/point.json" for pid in finished} <= listed
    monkeypatch.setattr(sweep_mod, "as_completed", real)
    rows = run_sweep(params, base, "sblf-ideal", "printed", str(out), workers=1, quiet=True)  # not refused
    assert [r["status"] for r in rows] == ["completed"] * 3
    assert finished <= set(json.loads((out / "timings.json").read_text())["sweep"]["resumed"])


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--law", "nope", "--out", "o"], "invalid choice: 'nope'"),
    (["simulate", "--t-final", "ten", "--out", "o"], "invalid float value: 'ten'"),
    (["simulate", "--law", "sblf-nn"], "the following arguments are required: --out"),
    (["sweep", "--param", "nn.gamma=1", "--workers", "two", "--out", "o"], "invalid int value: 'two'"),
    (["reproduce", "--no-such-option"], "unrecognized arguments: --no-such-option"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
])
def test_argument_errors_are_one_line_and_exit_2(capsys, argv, needle):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert "--help" in err
