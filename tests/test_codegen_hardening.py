"""Hardening of ``sblf codegen`` and the build cache: the compiler never outlives its parent, dead builders'
temporary directories are cleaned, ``cache info`` tells entries apart, bad input ends in one line with exit
code 2, ``--out`` is claimed (stale own files removed, a user's files kept), outputs are deterministic.

Only the small sblf-ideal law is compiled (~1 s a build); the kill tests catch the build inside a
compiler wrapper that sleeps, so that they never depend on how fast the machine compiles.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sblf_tools import codegen
from sblf_tools.cli import main
from sblf_tools.codegen.build import set_build_notes
from sblf_tools.codegen.cache import BuildCache, _host, parse_tmp_name
from sblf_tools.codegen.sources import generate_sources
from sblf_tools.paper.preparation import prepare
from sblf_tools.util.errors import CacheError, UsageError
from sblf_tools.util.outdir import MANIFEST as OUTPUTS

REPO = Path(__file__).resolve().parents[1]
KEY = "ab" * 32  # a content key for the fake entries (the cache never looks inside a key)
LINUX = sys.platform.startswith("linux")


def _need_cc():
    if not codegen.compiler_available():
        pytest.skip("no working C compiler (set CC or install gcc)")


@pytest.fixture
def cache_env(tmp_path, monkeypatch):
    """A fresh cache for the sblf command run in this process (``main``) and its subprocesses."""
    root = tmp_path / "cache"
    monkeypatch.setenv("SBLF_CACHE_DIR", str(root))
    return root


# -------------------------------------------------------------------------------------------------
# the compiler dies with its parent
# -------------------------------------------------------------------------------------------------


def _proc_table() -> dict[int, tuple[int, int, str, str]]:
    """{pid: (ppid, pgid, state, comm)} of every process, from /proc."""
    table = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        head, _, tail = stat.rpartition(")")
        fields = tail.split()
        table[int(d)] = (int(fields[1]), int(fields[2]), fields[0], head.partition("(")[2])
    return table


def _live_in(groups: set[int]) -> list[tuple[int, str]]:
    return [(pid, comm) for pid, (_, pgid, state, comm) in _proc_table().items() if pgid in groups and state != "Z"]


_BUILD = textwrap.dedent(
    """
    import sys
    from sblf_tools import codegen
    from sblf_tools.codegen.cache import BuildCache
    from sblf_tools import prepare
    codegen.build_library(prepare(None, "sblf-ideal", "printed").loop, "rk4", codegen.BuildOptions(cc=sys.argv[2]),
                          cache=BuildCache(sys.argv[1]), note=None)
    """
)


def _sleepy_cc(tmp_path: Path, seconds: int) -> Path:
    """A compiler that 'compiles' for ``seconds`` (a sleeping child, as cc1 is the driver's child)."""
    wrapper = tmp_path / "sleepycc"
    cc = " ".join(codegen.find_compiler().argv)
    wrapper.write_text(f'#!/bin/sh\nfor a in "$@"; do [ "$a" = "-c" ] && sleep {seconds}; done\nexec {cc} "$@"\n')
    wrapper.chmod(0o755)
    return wrapper


def _terminal_signals() -> None:
    """The child starts as from a terminal: SIGINT at its default action, so that Python installs its Ctrl-C
    handler. A test runner started in the background of a shell (``cmd &``, nohup) ignores SIGINT, and an
    ignored disposition is inherited: the build would then rightly ignore the test's SIGINT."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_build_until_compiling(root: Path, cc: Path) -> tuple[subprocess.Popen, set[int]]:
    """A Python process building into ``root``; returns it once its compiler groups run a compile."""
    proc = subprocess.Popen([sys.executable, "-c", _BUILD, str(root), str(cc)], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, preexec_fn=_terminal_signals)
    deadline = time.time() + 60
    while True:
        table = _proc_table()
        groups = {pgid for pid, (ppid, pgid, _, _) in table.items() if ppid == proc.pid}
        children = {pid for pid, (ppid, _, _, _) in table.items() if ppid == proc.pid}
        # A child caught between fork and setsid still has the parent's group: look again a moment later.
        settled = groups == children
        # both compiles running: two groups (library and program), a sleeping "compiler" in each
        sleeping = {pgid for _, pgid, _, comm in table.values() if comm == "sleep" and pgid in groups}
        if settled and len(groups) == 2 and sleeping == groups:
            break
        if proc.poll() is not None or time.time() > deadline:
            proc.kill()
            pytest.fail(f"the build never reached the compiler with each command leading its own group "
                        f"(children {sorted(children)}, groups {sorted(groups)}): "
                        f"{proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.05)
    assert os.getpgid(proc.pid) not in groups  # each command leads a group of its own
    return proc, groups


@pytest.mark.slow
@pytest.mark.needs_cc
@pytest.mark.skipif(not LINUX, reason="reads /proc; PR_SET_PDEATHSIG is Linux-only")
@pytest.mark.parametrize("sig,tmp_left", [(signal.SIGKILL, 1), (signal.SIGTERM, 0), (signal.SIGINT, 0)])
def test_compiler_process_group_dies_with_the_python_process(tmp_path, sig, tmp_left):
    """SIGKILL: the parent-death signal reaches the supervisor, which kills the group (the half-built
    directory stays for the next build to remove). SIGTERM, Ctrl-C: Python kills the group, cleans up."""
    _need_cc()
    root = tmp_path / "c"
    proc, groups = _start_build_until_compiling(root, _sleepy_cc(tmp_path, 30))
    assert len(_live_in(groups)) >= 4  # two supervisors, two compilers (and their sleeping children)
    os.kill(proc.pid, sig)
    rc = proc.wait(timeout=30)
    deadline = time.time() + 5
    while _live_in(groups) and time.time() < deadline:
        time.sleep(0.05)
    survivors = _live_in(groups)
    for group in groups if survivors else ():  # leave no orphan behind, even when failing
        with contextlib.suppress(ProcessLookupError):
            os.killpg(group, signal.SIGKILL)
    assert survivors == [], f"compiler processes outlived their parent (signal {sig.name}): {survivors}"
    if sig == signal.SIGTERM:
        assert rc == 128 + signal.SIGTERM
    assert len(list(root.glob("tmp-*"))) == tmp_left and list(root.glob("lib-*")) == []


_BUILD_SIGINT_IN_FORK = textwrap.dedent(
    """
    import os, signal, sys
    from sblf_tools import codegen
    from sblf_tools.codegen.cache import BuildCache
    from sblf_tools import prepare
    loop = prepare(None, "sblf-ideal", "printed").loop
    fired = []
    def ctrl_c_during_fork():  # as if the user's Ctrl-C arrived while the compiler is forked
        if not fired:
            fired.append(1)
            os.kill(os.getpid(), signal.SIGINT)
    os.register_at_fork(after_in_parent=ctrl_c_during_fork)
    try:
        codegen.build_library(loop, "rk4", codegen.BuildOptions(cc=sys.argv[2]), cache=BuildCache(sys.argv[1]),
                              note=None)
    except KeyboardInterrupt:
        sys.exit(130)
    sys.exit(0)
    """
)


@pytest.mark.needs_cc
@pytest.mark.skipif(not LINUX, reason="reads /proc")
def test_ctrl_c_while_the_compiler_is_forked_ends_the_build_at_once(tmp_path):
    """The race of issue 22: a SIGINT that arrives during the fork is handled inside an at-fork hook of the
    parent, where its KeyboardInterrupt is printed as "Exception ignored" and lost; the build then waited for
    the compiler (here 30 s). Held during the fork, it must end the build within seconds (exit 130 from the
    KeyboardInterrupt), with no compiler left and no half-built directory."""
    _need_cc()
    root = tmp_path / "c"
    proc = subprocess.Popen([sys.executable, "-c", _BUILD_SIGINT_IN_FORK, str(root), str(_sleepy_cc(tmp_path, 30))],
                            cwd=REPO, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_terminal_signals)
    t0 = time.time()
    try:
        rc = proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail("the build ignored a Ctrl-C that arrived during the fork of the compiler: "
                    + proc.stderr.read().decode()[-2000:])
    finally:
        for pid, (_, pgid, _, comm) in _proc_table().items():  # never leave a sleeping compiler behind
            with contextlib.suppress(OSError):
                if str(tmp_path) in Path(f"/proc/{pid}/cmdline").read_text():
                    os.killpg(pgid, signal.SIGKILL)
    err = proc.stderr.read().decode()
    assert rc == 130, err[-2000:]
    assert time.time() - t0 < 15  # the compiler sleeps 30 s: it was not waited for
    assert "Exception ignored" not in err
    time.sleep(0.5)  # the supervisors' SIGKILL of their groups has been sent; let them go
    assert [c for c in _proc_table().values() if c[3] == "sleep" and c[1] in _live_groups_of(tmp_path)] == []
    assert list(root.glob("tmp-*")) == [] and list(root.glob("lib-*")) == []


def _live_groups_of(tmp_path: Path) -> set[int]:
    groups = set()
    for pid, (_, pgid, state, _) in _proc_table().items():
        with contextlib.suppress(OSError):
            if state != "Z" and str(tmp_path) in Path(f"/proc/{pid}/cmdline").read_text():
                groups.add(pgid)
    return groups


def test_a_signal_whose_exception_was_swallowed_is_raised_at_the_next_check():
    """interrupt.watched/check: a KeyboardInterrupt lost inside a library call (CasADi returns it as a
    SystemError that an `except Exception` may take) still ends the watched block; outside it nothing is kept."""
    from sblf_tools.util import interrupt

    # as from a terminal: a runner started in the background (`cmd &`, nohup) inherits SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt), interrupt.watched():
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1)  # the handler raises here
            except KeyboardInterrupt:
                pass  # swallowed, as an at-fork hook or a SystemError-catching caller would
            interrupt.check()
        interrupt.check()  # the block ended: the signal is not raised a second time
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


# -------------------------------------------------------------------------------------------------
# temporary directories of dead builders
# -------------------------------------------------------------------------------------------------


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def _fake_build(tmp: Path) -> dict:
    (tmp / "lib.txt").write_text("built\n")
    return {"files": {"lib.txt": {"sha256": hashlib.sha256(b"built\n").hexdigest()}}}


def test_a_build_removes_dead_builders_temp_dirs_of_every_key_and_nothing_live(tmp_path):
    cache = BuildCache(tmp_path / "c")
    cache.check()
    host = _host()  # as the cache writes it into names
    live = subprocess.Popen(["sleep", "60"])
    zombie = subprocess.Popen(["true"])  # exits at once; not reaped until the end of the test
    while _proc_table().get(zombie.pid, (0, 0, "R", ""))[2] != "Z":
        time.sleep(0.01)
    dead, other, busy = _dead_pid(), "cd" * 12, "ef" * 12
    rows = [  # (directory name, removed by the next build of KEY?)
        (f"tmp-{KEY[:24]}-{dead}-00000001@{host}", True),  # the build's own key, its builder dead
        (f"tmp-{other}-{dead}-00000002@{host}", True),  # another key: cleaned too
        (f"tmp-{other}-{zombie.pid}-00000003@{host}", True),  # killed, not yet reaped: dead
        (f"tmp-{other}-{dead}-00000004", True),  # a name of an older version (no host)
        (f"tmp-{other}-0-trash00000005", True),  # what _discard leaves if interrupted
        (f"tmp-{other}-{live.pid}-00000006@{host}", False),  # a live builder
        (f"tmp-{other}-{dead}-00000007@another-host", False),  # pid of another host: cannot tell
        (f"tmp-{other}-{os.getpid()}-00000008@{host}", False),  # this process (another thread's build)
        (f"tmp-{busy}-{dead}-00000009@{host}", False),  # its key's lock is held: someone builds it
        (f"tmp-{KEY[:24]}-{os.getpid()}-0000000a@{host}", True),  # own remains of the key we now hold
    ]
    for name, _ in rows:
        (cache.root / name).mkdir()
        (cache.root / name / "half.c").write_text("int")
    (cache.root / "locks").mkdir(exist_ok=True)
    with open(cache.root / "locks" / f"{busy}.lock", "a+") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)  # another open file description than the cache's
        try:
            path, _, built = cache.get_or_build(KEY, _fake_build)
        finally:
            live.kill()
            live.wait()
            zombie.wait()
    assert built and path.name == f"lib-{KEY[:24]}"
    kept = {name for name, _ in rows if (cache.root / name).exists()}
    assert kept == {name for name, removed in rows if not removed}
    kinds = {row["name"]: row["kind"] for row in cache.entries()}
    assert kinds[f"tmp-{other}-{dead}-00000007@another-host"] == "building"
    assert kinds[f"tmp-{busy}-{dead}-00000009@{host}"] == "incomplete"  # listed as dead, kept while locked


def test_temp_dir_names_carry_pid_and_host():
    assert parse_tmp_name("tmp-" + "a" * 24 + "-123-0f0f0f0f@my-host.example") == ("a" * 24, 123, "my-host.example")
    assert parse_tmp_name("tmp-" + "a" * 24 + "-123-0f0f0f0f") == ("a" * 24, 123, None)
    assert parse_tmp_name("lib-" + "a" * 24) is None and parse_tmp_name("tmp-x-notapid-1") is None


# -------------------------------------------------------------------------------------------------
# cache info tells entries apart
# -------------------------------------------------------------------------------------------------


def _fake_entry(root: Path, key: str, model: dict, cflags=("-std=c99", "-O2", "-Wall")) -> None:
    entry = root / f"lib-{key[:24]}"
    entry.mkdir(parents=True)
    manifest = {"hash": key, "created": "2026-01-01T00:00:00+00:00", "timings": {"compile_s": 8.5},
                "model": {"law": "sblf-nn", "variant": "printed", "method": "rk4", "n_states": 1542, **model},
                "compiler": {"version": "gcc 12", "cflags": list(cflags)}, "files": {}}
    (entry / "manifest.json").write_text(json.dumps(manifest))
    (entry / "libsblf_codegen.so").write_bytes(b"\0" * 2048)


def test_cache_info_tells_two_entries_of_one_law_apart(cache_env, capsys):
    rows = [  # (key, model fields, cflags, what its line shows)
        ("1" * 64, {"label": "sblf-nn/printed/paper", "params_sha256": "a1" * 32}, ("-O2",), "params a1a1a1a1"),
        ("2" * 64, {"label": "sblf-nn/printed/paper-high-gain", "params_sha256": "b2" * 32}, ("-O2",), "paper-high-gain"),
        ("3" * 64, {"label": "sblf-nn/printed/paper", "params_sha256": "a1" * 32}, ("-O1",), "-O1"),
        ("4" * 64, {"label": None, "parametric": True, "n_p": 29}, ("-O2",), "parametric (p at run time, 29 values)"),
        ("5" * 64, {}, ("-O2",), "sblf-nn/printed"),  # an entry of an older version: what is known
    ]
    for key, model, flags, _ in rows:
        _fake_entry(cache_env, key, model, flags)
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    lines = {key: next(line for line in out.splitlines() if f"lib-{key[:24]}" in line) for key, *_ in rows}
    for key, _, _, needle in rows:
        assert needle in lines[key] and "1542 states" in lines[key] and "rk4" in lines[key], lines[key]
    shown = [line.split("  ", 2)[2] for line in lines.values()]  # without the directory name
    assert len(set(shown)) == len(shown), shown
    assert "5 entries" in out


def test_params_hash_follows_the_gains_and_not_a_parametric_library():
    a = generate_sources(prepare(None, "sblf-ideal", "printed").loop).model
    b = generate_sources(prepare({"gains": {"K2": [900.0, 1600.0, 110.0]}}, "sblf-ideal", "printed").loop).model
    p = generate_sources(prepare(None, "sblf-ideal", "printed", parametric=True).loop).model
    assert len(a["params_sha256"]) == 64 and a["params_sha256"] != b["params_sha256"]
    assert p["params_sha256"] is None and p["parametric"]


# -------------------------------------------------------------------------------------------------
# bad input: one line, exit code 2, before any long work
# -------------------------------------------------------------------------------------------------


def _run(capsys, argv) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    return code, err


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err and lines and lines[-1].startswith("sblf: error: "), err
    errors = [line for line in lines if "error" in line]
    assert len(errors) == 1, err
    return lines[-1]


_CACHE_CASES = [  # (how the cache path is made, message part)
    ("file", "is a file, not a directory"),
    ("below-file", "lies below"),
    ("uncreatable", "cannot be created"),
]
_CACHE_COMMANDS = [  # (command, does a cache path that cannot be created fail it?)
    (["codegen", "--law", "sblf-ideal", "--out", "OUT"], True),
    (["cache", "clear"], False),  # nothing to clear: a missing cache is empty
    (["cache", "info"], False),
    (["cache", "info", "--json"], False),
    (["simulate", "--law", "sblf-ideal", "--backend", "c", "--t-final", "0.01", "--quiet", "--out", "OUT"], True),
]


def _cache_path(tmp_path: Path, how: str) -> Path:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory\n")
    return {"file": blocker, "below-file": blocker / "cache",
            "uncreatable": Path("/proc/sblf-no-such-dir/cache")}[how]


@pytest.mark.parametrize("how,needle", _CACHE_CASES)
@pytest.mark.parametrize("argv,fails_if_missing", _CACHE_COMMANDS)
def test_unusable_cache_dir_ends_in_one_line_and_exit_2(tmp_path, monkeypatch, capsys, how, needle, argv,
                                                         fails_if_missing):
    if how == "uncreatable" and not LINUX:
        pytest.skip("uses /proc for a directory nobody can create")
    if argv[0] == "simulate" or argv[0] == "codegen":
        _need_cc()
    root = _cache_path(tmp_path, how)
    monkeypatch.setenv("SBLF_CACHE_DIR", str(root))
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    code, err = _run(capsys, argv)
    if how == "uncreatable" and not fails_if_missing:
        assert code == 0 and "Traceback" not in err
        return
    line = _one_error_line(err)
    assert code == 2 and needle in line and str(root) in line and "valid: a directory you can write to" in line
    assert not (tmp_path / "out").exists() or argv[0] == "simulate"  # codegen: refused before --out


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes into read-only dirs")
def test_read_only_cache_dir_is_refused(tmp_path, monkeypatch, capsys):
    root = tmp_path / "ro"
    root.mkdir()
    root.chmod(0o555)
    monkeypatch.setenv("SBLF_CACHE_DIR", str(root))
    try:
        code, err = _run(capsys, ["cache", "clear"])
    finally:
        root.chmod(0o755)
    assert code == 2 and "is not writable" in _one_error_line(err)


def test_cache_error_is_a_usage_error():
    assert issubclass(CacheError, UsageError) and issubclass(CacheError, RuntimeError)


def _bad_codegen_cases(tmp_path: Path, cache: Path) -> list[tuple[list[str], dict, str]]:
    blocker = tmp_path / "a-file"
    blocker.write_text("x\n")
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("my notes\n")
    return [  # (arguments after `codegen --law sblf-ideal`, environment, message part)
        (["--out", str(blocker)], {}, "exists and is not a directory"),
        (["--out", str(blocker / "sub")], {}, "which is a file"),
        (["--out", str(foreign)], {}, "holds 1 file that sblf did not write (notes.txt)"),
        (["--out", str(cache / "x")], {}, "lies inside the build cache"),
        (["--out", str(tmp_path / "o"), "--config", str(tmp_path / "nope.toml")], {}, "config file not found"),
        (["--out", str(tmp_path / "o"), "--config", str(tmp_path)], {}, "is a directory"),
        (["--out", str(tmp_path / "o")], {"CC": str(tmp_path / "no-such-cc")}, "no-such-cc' cannot compile"),
        (["--out", str(tmp_path / "o"), "--law", "nope"], {}, "invalid choice: 'nope'"),
        (["--out", str(tmp_path / "o"), "--scenario", "nope"], {}, "invalid choice: 'nope'"),
    ]


def test_codegen_refuses_bad_input_before_any_work(tmp_path, cache_env, monkeypatch, capsys):
    _need_cc()
    for args, env, needle in _bad_codegen_cases(tmp_path, cache_env):
        with monkeypatch.context() as mp:
            for name, value in env.items():
                mp.setenv(name, value)
            t0 = time.perf_counter()
            code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", *args])
        assert code == 2 and needle in err and "Traceback" not in err, (args, err)
        _one_error_line(err)  # argparse's errors too (sblf's parser prints no usage block)
        assert time.perf_counter() - t0 < 5, args
        assert not list(cache_env.glob("lib-*")) and not (tmp_path / "o").exists(), args
    assert (tmp_path / "mine" / "notes.txt").read_text() == "my notes\n"


# -------------------------------------------------------------------------------------------------
# --out: claimed, stale own files removed, a user's files kept, outputs deterministic
# -------------------------------------------------------------------------------------------------


def test_reexport_removes_stale_p_txt_and_keeps_the_users_files(tmp_path, capsys):
    _need_cc()
    out = tmp_path / "gen"
    code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", "--parametric", "--quiet", "--out", str(out)])
    assert code == 0 and err == "" and (out / "p.txt").is_file()
    (out / ".sblf-tmp-" f"{_dead_pid()}-sblf_sim").write_bytes(b"half")  # what a killed export leaves
    code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", "--quiet", "--out", str(out)])
    assert code == 0, err
    listed = json.loads((out / OUTPUTS).read_text())["files"]
    assert not (out / "p.txt").exists() and "p.txt" not in listed
    assert sorted(p.name for p in out.iterdir()) == sorted([*listed, OUTPUTS])  # nothing else, no temp file
    (out / "notes.txt").write_text("mine\n")
    code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", "--parametric", "--quiet", "--out", str(out)])
    assert code == 2 and "notes.txt" in _one_error_line(err) and "--force" in err
    for extra in (["--parametric"], []):  # with --force: written beside it, then p.txt removed again; notes kept
        code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", *extra, "--force", "--quiet", "--out", str(out)])
        assert code == 0, err
        assert (out / "p.txt").exists() == bool(extra)
    assert (out / "notes.txt").read_text() == "mine\n"


def _absolute_strings(obj) -> list[str]:
    if isinstance(obj, dict):
        return [s for v in obj.values() for s in _absolute_strings(v)]
    if isinstance(obj, list):
        return [s for v in obj for s in _absolute_strings(v)]
    return [obj] if isinstance(obj, str) and ("/" + "tmp" in obj or obj.startswith("/")) else []


def test_export_is_byte_identical_across_caches_and_holds_no_absolute_path(tmp_path, monkeypatch, capsys):
    """Two builds in two caches, CC given as an absolute path: the same files, byte for byte."""
    _need_cc()
    monkeypatch.setenv("CC", shutil.which(codegen.find_compiler().argv[0]))
    outs = []
    for i in range(2):
        monkeypatch.setenv("SBLF_CACHE_DIR", str(tmp_path / f"cache{i}"))
        outs.append(tmp_path / f"gen{i}")
        code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", "--quiet", "--out", str(outs[-1])])
        assert code == 0, err
    names = sorted(p.name for p in outs[0].iterdir())
    assert names == sorted(p.name for p in outs[1].iterdir())
    for name in names:
        if name != "timings.json":
            assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    manifest = json.loads((outs[0] / "manifest.json").read_text())
    assert _absolute_strings(manifest) == [] and "created" not in manifest and "timings" not in manifest
    assert manifest["compiler"]["command"] == [os.path.basename(os.environ["CC"])]
    assert set(manifest["versions"]) >= {"casadi", "sblf_tools", "source_hash"}
    assert manifest["model"]["label"] == "sblf-ideal/printed/paper"
    assert str(tmp_path) not in (outs[0] / "Makefile").read_text()
    timings = json.loads((outs[0] / "timings.json").read_text())["codegen"]
    assert timings["cache_entry"].startswith(str(tmp_path / "cache0")) and timings["built_now"]


# -------------------------------------------------------------------------------------------------
# the "compiling" note
# -------------------------------------------------------------------------------------------------


def test_compiling_note_only_before_an_actual_compile(tmp_path, capsys):
    _need_cc()
    loop = prepare(None, "sblf-ideal", "printed", parametric=True).loop
    cache = BuildCache(tmp_path / "c")
    notes: list[str] = []
    codegen.build_library(loop, "euler", cache=cache, note=notes.append)
    codegen.build_library(loop, "euler", cache=cache, note=notes.append)  # cached: no note
    assert len(notes) == 1 and "compiling the closed loop (sblf-ideal printed, 6 states) to C" in notes[0]
    assert str(cache.root) in notes[0] and "first build ~" in notes[0]
    capsys.readouterr()
    old = set_build_notes(None)  # what a quiet command sets
    try:
        lib = codegen.build_library(loop, "euler", codegen.BuildOptions(opt="-O1"), cache=cache)
    finally:
        set_build_notes(old)
    assert lib.built and capsys.readouterr().err == ""
    lib = codegen.build_library(loop, "euler", codegen.BuildOptions(opt="-O0"), cache=cache)  # the default: stderr
    assert lib.built and "compiling the closed loop" in capsys.readouterr().err


def test_an_export_killed_half_way_leaves_nothing_the_next_one_refuses(tmp_path, monkeypatch, capsys):
    """Files are listed as sblf's before they are written: after an interrupted export the directory is
    still ours (no --force needed) and the next export removes what it does not write."""
    _need_cc()
    cg_export = importlib.import_module("sblf_tools.codegen.exporting")  # the package re-exports the function export

    out = tmp_path / "gen"
    assert _run(capsys, ["codegen", "--law", "sblf-ideal", "--quiet", "--out", str(out)])[0] == 0
    real = cg_export.copy_atomic

    def interrupted(data, dst):
        if dst.name == "manifest.json":
            raise KeyboardInterrupt
        real(data, dst)

    monkeypatch.setattr(cg_export, "copy_atomic", interrupted)
    code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", "--parametric", "--quiet", "--out", str(out)])
    assert code == 130 and (out / "p.txt").is_file()
    monkeypatch.setattr(cg_export, "copy_atomic", real)
    code, err = _run(capsys, ["codegen", "--law", "sblf-ideal", "--quiet", "--out", str(out)])
    assert code == 0, err
    assert not (out / "p.txt").exists()
