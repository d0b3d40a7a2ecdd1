"""`sblf verify` refuses bad input in one line (exit 2) before any work, and regenerates byte for byte.

- every way a claims file can be unusable (missing, a directory, not UTF-8, a syntax error, an exception or
  ``sys.exit`` at import or in ``claims(ctx)``, no claims function, a wrong return type, items that are not
  claims, an id twice) ends with exit 2 and one line naming the file, what it did and what is valid;
- bad arguments and bad ``--out`` directories likewise, and nothing is left behind;
- non-finite or negative tolerances are refused when the claim is built, and the Markdown writer never
  crashes on a None or NaN anywhere in the payload;
- two runs with the same arguments write identical verification.json, verification.md and
  counterexamples.npz, holding no absolute path and no wall time (those go to timings.json).
"""

from __future__ import annotations

import copy
import json
import math
import textwrap

import casadi as ca
import pytest

from sblf_tools import verify as V
from sblf_tools.cli import main
from sblf_tools.util import provenance
from sblf_tools.verify.markdown import plural, write_markdown

CHEAP = ["--quiet", "--samples-log2", "6", "--starts", "1", "--workers", "1"]

GOOD = textwrap.dedent('''
    import casadi as ca
    from sblf_tools.verify import Claim, Domain, Var

    def claims(ctx):
        u = ca.SX.sym("u")
        dom = Domain([Var.of(u, -0.5, 3.0, name="u")])
        return [
            Claim("cheap-log", r"\\log(1+u) \\le u", ca.log1p(u), u, dom, kind="inequality"),
            Claim("cheap-square", r"u^2 \\le u", u**2, u, dom, kind="inequality"),
            Claim("cheap-binomial", r"(u+1)^2 = u^2 + 2u + 1", (u + 1)**2, u**2 + 2*u + 1, dom),
        ]
''')

ONE = textwrap.dedent('''
    import casadi as ca
    from sblf_tools.verify import Claim, Domain, Var
    u = ca.SX.sym("u")
    C = Claim("one", "u = u", u, u, Domain([Var.of(u, 0.0, 1.0, name="u")]))
''')


def _run_bad(tmp_path, capsys, args):
    out = tmp_path / "out"
    code = main(["verify", "--out", str(out), *CHEAP, *args])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sblf: error: ") and "Traceback" not in err, err
    assert not out.exists()  # refused before any work: not even the directory is left
    return lines[0]


# ---------------------------------------------------------------------------------------------------
# claims files
# ---------------------------------------------------------------------------------------------------

BAD_FILES = {
    "syntax": ("def claims(ctx):\n    return [\n", ["syntax error at line", "valid:"]),
    "exit-at-import": ("import sys\nsys.exit(0)\n", ["import called sys.exit(0)", "line 2", "without exiting"]),
    "exit-in-claims": ("import sys\ndef claims(ctx):\n    sys.exit(3)\n", ["claims(ctx) called sys.exit(3)", "line 3"]),
    "exit-none": ("import sys\ndef claims(ctx):\n    sys.exit()\n", ["called sys.exit(None)"]),
    "raises-at-import": ("raise RuntimeError('boom\\nsecond line')\n", ["import failed: RuntimeError: boom second line",
                                                                      "line 1"]),
    "raises-in-claims": ("def claims(ctx):\n    return 1 / 0\n", ["claims(ctx) failed: ZeroDivisionError", "line 2"]),
    "returns-int": ("def claims(ctx):\n    return 3\n", ["claims(ctx) returned an int (3)", "valid: a list"]),
    "returns-dict": ("def claims(ctx):\n    return {'a': 1}\n", ["claims(ctx) returned a dict", "valid: a list"]),
    "returns-none": ("def claims(ctx):\n    pass\n", ["claims(ctx) returned None", "valid: a list"]),
    "returns-set": (ONE + "def claims(ctx):\n    return {C}\n", ["returned a set", "valid: a list"]),
    "returns-empty": ("def claims(ctx):\n    return []\n", ["returned an empty list", "at least one"]),
    "claims-not-callable": ("claims = 5\n", ["claims is an int (5), not a function"]),
    "no-claims": ("X = 1\n", ["defines neither claims(ctx) nor CLAIMS", "valid:"]),
    "CLAIMS-string": ("CLAIMS = 'eq13'\n", ["CLAIMS is a str", "valid: a list"]),
    "item-not-claim": (ONE + "CLAIMS = [C, 'eq2']\n", ["item 1 of CLAIMS is a str ('eq2'), not a claim"]),
    "duplicate-id": (ONE + "CLAIMS = [C, C]\n", ["claim 'one' (printed) is defined twice (items 0 and 1)"]),
    "bad-tolerance": (ONE.replace('C = Claim("one", "u = u", u, u,', 'C = Claim("one", "u = u", u, u, rtol=float("nan"), '
                                  'domain=') + "CLAIMS = [C]\n", ["claim 'one'", "rtol = nan", "valid:"]),
    "signature": ("def claims():\n    return []\n", ["claims(ctx) failed: TypeError"]),
    "unknown-prover": (ONE.replace('C = Claim("one", "u = u", u, u,', 'C = Claim("one", "u = u", u, u, provers=["magic"], '
                                   'domain=') + "CLAIMS = [C]\n", ["unknown prover 'magic'", "valid: exact zero test"]),
    "unknown-solver": (ONE.replace('C = Claim("one", "u = u", u, u,', 'C = Claim("one", "u = u", u, u, sos_solver="MOSEK", '
                                   'domain=') + "CLAIMS = [C]\n", ["sos_solver = 'MOSEK'", "valid: CLARABEL, SCS"]),
    "gain-reaching-0": (ONE.replace('Var.of(u, 0.0, 1.0, name="u")', 'Var.of(u, 0.0, 1.0, name="u", positive=True)')
                        + "CLAIMS = [C]\n", ["variable 'u'[0] has lo = 0", "valid: lo > 0"]),
    "empty-range": (ONE.replace('Var.of(u, 0.0, 1.0, name="u")', 'Var.of(u, 1.0, 0.5, name="u")')
                    + "CLAIMS = [C]\n", ["empty domain", "lo = 1 > hi = 0.5"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_claims_files_exit_2_with_one_line_naming_the_file(tmp_path, capsys, case):
    source, needles = BAD_FILES[case]
    f = tmp_path / f"{case}.py"
    f.write_text(source)
    line = _run_bad(tmp_path, capsys, ["--claims-file", str(f)])
    assert f"claims file {f}" in line
    for n in needles:
        assert n in line, line


@pytest.mark.parametrize("case", ["missing", "directory", "not-utf8", "null-bytes"])
def test_unreadable_claims_files_exit_2_with_one_line(tmp_path, capsys, case):
    f = tmp_path / "mine.py"
    if case == "directory":
        f.mkdir()
    elif case == "not-utf8":
        f.write_bytes(b"X = '\xff\xfe'\n")
    elif case == "null-bytes":
        f.write_bytes(b"X = 1\0\n")
    line = _run_bad(tmp_path, capsys, ["--claims-file", str(f)])
    want = {"missing": [" not found"], "directory": [" is a directory"], "not-utf8": [" is not UTF-8 text (byte 5)"],
            "null-bytes": [" cannot be compiled", ": syntax error"]}[case]  # (which one depends on the Python)
    assert any(f"claims file {f}{w}" in line for w in want) and "valid: a UTF-8 Python file" in line, line


def test_the_same_claim_in_two_files_is_refused_naming_both(tmp_path, capsys):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text(ONE + "CLAIMS = [C]\n")
    b.write_text(ONE + "CLAIMS = [C]\n")
    line = _run_bad(tmp_path, capsys, ["--claims-file", str(a), "--claims-file", str(b)])
    assert "'one' (printed) is defined twice" in line and "a.py" in line and "b.py" in line


# ---------------------------------------------------------------------------------------------------
# arguments and --out
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("args, needle", [
    (["--workers", "0"], "--workers = 0"), (["--workers", "-2"], "--workers = -2"),
    (["--samples-log2", "3"], "--samples-log2 = 3"), (["--starts", "-1"], "--starts = -1"),
    (["--seed", "-1"], "--seed = -1"), (["--horizon", "inf"], "--horizon = inf"),
    (["--prove-budget", "nan"], "--prove-budget = nan"), (["--prove-work", "0"], "--prove-work = 0"),
    (["--ic-samples", "-3"], "--ic-samples = -3"), (["--claims", " , "], "holds no pattern"),
    (["--claims", "no-such-claim*"], "matches no claim"),
])
def test_bad_arguments_exit_2_before_any_work(tmp_path, capsys, args, needle):
    f = tmp_path / "one.py"
    f.write_text(ONE + "CLAIMS = [C]\n")
    line = _run_bad(tmp_path, capsys, ["--claims-file", str(f), *args])
    assert needle in line and ("valid" in line or "ids:" in line), line


def test_wrong_argument_types_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:  # argparse: one line (no usage block), exit 2
        main(["verify", "--out", str(tmp_path / "o"), "--workers", "two"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--workers: invalid int value: 'two'" in err and len(err.strip().splitlines()) == 1


def test_out_that_is_a_file_below_a_file_or_foreign_is_refused(tmp_path, capsys):
    f = tmp_path / "one.py"
    f.write_text(ONE + "CLAIMS = [C]\n")
    plain = tmp_path / "plain.txt"
    plain.write_text("mine")
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("the user's")
    for out, needle in ((plain, "exists and is not a directory"), (plain / "sub", "which is a file"),
                        (foreign, "holds 1 file that sblf did not write (notes.txt)")):
        assert main(["verify", "--claims-file", str(f), "--out", str(out), *CHEAP]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert plain.read_text() == "mine" and sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    # --force writes beside the foreign file and never touches it; the manifest lists only sblf's files
    assert main(["verify", "--claims-file", str(f), "--out", str(foreign), "--force", *CHEAP]) == 0
    assert (foreign / "notes.txt").read_text() == "the user's"
    manifest = json.loads((foreign / ".sblf-outputs.json").read_text())
    assert manifest["files"] == ["counterexamples.npz", "timings.json", "verification.json", "verification.md"]


# ---------------------------------------------------------------------------------------------------
# tolerances and the Markdown writer
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kw, needle", [
    ({"rtol": float("nan")}, "rtol = nan"), ({"atol": float("inf")}, "atol = inf"), ({"rtol": -1e-9}, "rtol = -1e-09"),
    ({"atol": -0.0, "rtol": 0.0}, "not both 0"), ({"rtol": "1e-8"}, "not a number (str)"),
    ({"atol": True}, "not a number (bool)"), ({"rtol": None}, "not a number (NoneType)"),
])
def test_non_finite_negative_or_non_numeric_tolerances_are_refused(kw, needle):
    u = ca.SX.sym("u")
    with pytest.raises(V.ClaimError, match="claim 'tol'.*" + needle.replace("(", r"\(").replace(")", r"\)")):
        V.Claim("tol", "u = u", u, u, V.Domain([V.Var.of(u, 0.0, 1.0, name="u")]), **kw)


def _replace_numbers(obj, value):
    if isinstance(obj, dict):
        return {k: _replace_numbers(v, value) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_replace_numbers(v, value) for v in obj]
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return value
    return obj


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    """Two runs of the same small claims file (one refuted claim) into A and B, from the claims file's directory."""
    base = tmp_path_factory.mktemp("regen")
    f = base / "cheap_claims.py"
    f.write_text(GOOD)
    mp = pytest.MonkeyPatch()
    mp.chdir(base)
    # the checkout may change under a concurrent editor between the runs: the source hash is held fixed
    mp.setattr(provenance, "source_hash", lambda root=None: "0" * 64)
    try:
        codes = [main(["verify", "--claims-file", str(f), "--out", str(base / d), *CHEAP[:-2], "--workers", w])
                 for d, w in (("A", "1"), ("B", "2"))]
    finally:
        mp.undo()
    return base, codes


def test_markdown_never_crashes_on_none_or_nan_anywhere(regenerated, tmp_path):
    base, _ = regenerated
    payload = json.loads((base / "A" / "verification.json").read_text())
    for value in (None, float("nan"), float("inf")):
        write_markdown(tmp_path / "v.md", _replace_numbers(copy.deepcopy(payload), value))
        text = (tmp_path / "v.md").read_text()
        assert "| cheap-square | printed | inequality | **refuted** |" in text
    bare = {"claims": [{"id": "x", "tolerance": {"rtol": math.nan, "atol": None}, "proof": {"proved": True},
                        "counterexample": {"point": {"u": [None]}, "component": None}}]}
    write_markdown(tmp_path / "bare.md", bare)
    assert "rtol = n/a, atol = n/a" in (tmp_path / "bare.md").read_text()


# ---------------------------------------------------------------------------------------------------
# determinism, titles, grammar
# ---------------------------------------------------------------------------------------------------


def test_two_runs_write_identical_bytes_without_absolute_paths_or_wall_times(regenerated):
    base, codes = regenerated
    assert codes == [0, 0]
    for name in ("verification.json", "verification.md", "counterexamples.npz", ".sblf-outputs.json"):
        a, b = (base / "A" / name).read_bytes(), (base / "B" / name).read_bytes()
        assert a == b, name
        assert str(base).encode() not in a and str(base.resolve()).encode() not in a, name
    payload = json.loads((base / "A" / "verification.json").read_text())
    text = json.dumps(payload)
    for key in ('"seconds"', '"total_seconds"', '"git_commit"', '"python"', '"platform"', '"wall_s"'):
        assert key not in text, key
    assert payload["config"]["claims_files"] == ["cheap_claims.py"]
    assert {c["source"] for c in payload["claims"]} == {"cheap_claims.py"}
    assert all(c["reproducible"] is True for c in payload["claims"])
    # the wall times are in timings.json, by claim and variant, with the machine
    timings = json.loads((base / "A" / "timings.json").read_text())
    assert set(timings["verify"]["claims"]) == {"cheap-log:printed", "cheap-square:printed", "cheap-binomial:printed"}
    assert timings["verify"]["total_seconds"] > 0 and "python" in timings["environment"]
    assert any(k.startswith("methods[optimizer]") for k in timings["verify"]["claims"]["cheap-square:printed"]["parts"])


def test_a_users_report_is_titled_after_its_claims_files(regenerated):
    base, _ = regenerated
    md = (base / "A" / "verification.md").read_text()
    assert md.startswith("# Verification of the claims in `cheap_claims.py`\n")
    assert "Zhao" not in md.splitlines()[0]
    assert "| s |" not in md and "Total" not in md


def test_plural():
    assert plural(1, "claim") == "1 claim" and plural(2, "claim") == "2 claims" and plural(0, "worker") == "0 workers"
    assert plural(1, "box", "boxes") == "1 box" and plural(3, "box", "boxes") == "3 boxes"


def test_one_claim_is_one_claim_in_the_terminal(tmp_path, capsys):
    f = tmp_path / "one.py"
    f.write_text(ONE + "CLAIMS = [C]\n")
    assert main(["verify", "--claims-file", str(f), "--out", str(tmp_path / "o"), *CHEAP[1:], "--no-proof"]) == 0
    err = capsys.readouterr().err
    assert "1 claim from" in err and "(1 worker)" in err and "1 claim:" in err
    assert "1 claims" not in err and "1 workers" not in err
