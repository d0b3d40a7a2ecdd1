"""Claims files: loading, default set (derivations/), selection by id pattern, display paths.

A claims file that cannot be used ends the command with one line (exit 2) naming the file, what it did or
returned and what is valid, before any verification work: missing, a directory, not UTF-8, a syntax error, an
exception or ``sys.exit`` at import or inside ``claims(ctx)``, no ``claims``/``CLAIMS``, a result that is not a
list of claims, an item that is not a claim, an id defined twice.
"""

from __future__ import annotations

import fnmatch
import importlib.util
import os
import traceback
import types
import zlib
from pathlib import Path
from typing import Sequence

from ..util.errors import ClaimError, ClaimsFileError
from .chains import Chain
from .claims import Claim, TrajectoryClaim, safe_identifier
from .context import Context

__all__ = ["load_claims_file", "default_claims_dir", "default_claim_files", "select_claims", "display_path",
           "one_line"]

VALID_FILE = "a UTF-8 Python file defining claims(ctx) -> list of verify.Claim / verify.TrajectoryClaim, or CLAIMS = [...]"
VALID_ITEMS = "a list (or tuple) of verify.Claim / verify.TrajectoryClaim objects"


def default_claims_dir() -> Path:
    """``derivations/`` next to the package (editable installs)."""
    return Path(__file__).resolve().parents[2] / "derivations"  # sblf_tools/verify/loading.py -> project root


def default_claim_files() -> list[Path]:
    d = default_claims_dir()
    if not d.is_dir():
        raise ClaimsFileError(f"default claims directory not found: {d} (install with `pip install -e .`)")
    order = ["step1.py", "step2.py", "adaptive.py", "bounds.py", "theorem.py"]
    files = [d / f for f in order if (d / f).exists()]
    files += sorted(p for p in d.glob("*.py") if p.name not in order and not p.name.startswith("_"))
    return files


def one_line(text, limit: int = 300) -> str:
    """``text`` on one line (whitespace runs collapsed), cut at ``limit`` characters."""
    s = " ".join(str(text).split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _a(noun: str) -> str:
    return ("an " if noun[:1].lower() in "aeiou" else "a ") + noun


def _describe(value) -> str:
    """What a claims file returned, for an error message: ``None``, or its type and a short repr."""
    if value is None:
        return "None"
    return f"{_a(type(value).__name__)} ({one_line(repr(value), 60)})"


def _read_source(path: Path, shown: str) -> str:
    if not path.exists():
        raise ClaimsFileError(f"claims file {shown} not found; valid: {VALID_FILE}")
    if path.is_dir():
        raise ClaimsFileError(f"claims file {shown} is a directory; valid: {VALID_FILE}")
    if not path.is_file():
        raise ClaimsFileError(f"claims file {shown} is not a regular file; valid: {VALID_FILE}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ClaimsFileError(f"claims file {shown} cannot be read ({exc.strerror or exc}); valid: {VALID_FILE}") from None
    try:
        source = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ClaimsFileError(f"claims file {shown} is not UTF-8 text (byte {exc.start}); valid: {VALID_FILE}") from None
    try:
        compile(source, str(path), "exec")
    except SyntaxError as exc:
        raise ClaimsFileError(f"claims file {shown}: syntax error at line {exc.lineno}: {one_line(exc.msg)}; "
                              f"valid: {VALID_FILE}") from None
    except ValueError as exc:  # e.g. null bytes
        raise ClaimsFileError(f"claims file {shown} cannot be compiled ({one_line(exc)}); valid: {VALID_FILE}") from None
    return source


def _failure(shown: str, path: Path, what: str, exc: BaseException) -> ClaimsFileError:
    if isinstance(exc, SystemExit):
        return ClaimsFileError(f"claims file {shown}: {what} called sys.exit({exc.code!r}){_where(exc, path)}; valid: "
                               f"{VALID_FILE}, without exiting")
    if isinstance(exc, ClaimError):
        return ClaimsFileError(f"claims file {shown}: {one_line(exc)}")
    return ClaimsFileError(f"claims file {shown}: {what} failed: {type(exc).__name__}: {one_line(exc)}"
                           f"{_where(exc, path)}")


def load_claims_file(path, ctx: Context) -> list:
    """Import ``path`` as a module and collect its claims (``claims(ctx)`` or ``CLAIMS``).

    Every way a file can fail raises :class:`ClaimsFileError` with one line naming the file (as given).
    """
    shown = str(path)
    path = Path(path)
    _read_source(path, shown)
    name = f"sblf_claims_{safe_identifier(path.stem)}_{zlib.crc32(str(path.resolve()).encode())}"
    spec = importlib.util.spec_from_file_location(name, str(path))
    if spec is None or spec.loader is None:
        raise ClaimsFileError(f"claims file {shown} cannot be imported as a Python module; valid: {VALID_FILE}")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - any failure of the user's file is reported, not raised
        raise _failure(shown, path, "import", exc) from None
    fn = getattr(module, "claims", None)
    if fn is not None:
        if not callable(fn):
            raise ClaimsFileError(f"claims file {shown}: claims is {_describe(fn)}, not a function; valid: "
                                  f"def claims(ctx): return [...] (or a module-level CLAIMS list)")
        try:
            items = fn(ctx)
        except (Exception, SystemExit) as exc:  # noqa: BLE001
            raise _failure(shown, path, "claims(ctx)", exc) from None
        what = "claims(ctx) returned"
    elif hasattr(module, "CLAIMS"):
        items, what = module.CLAIMS, "CLAIMS is"
    else:
        raise ClaimsFileError(f"claims file {shown} defines neither claims(ctx) nor CLAIMS; valid: {VALID_FILE}")
    if isinstance(items, types.GeneratorType):
        try:
            items = list(items)
        except (Exception, SystemExit) as exc:  # noqa: BLE001
            raise _failure(shown, path, "claims(ctx)", exc) from None
    if not isinstance(items, (list, tuple)):
        raise ClaimsFileError(f"claims file {shown}: {what} {_describe(items)}; valid: {VALID_ITEMS}")
    out, seen = [], {}
    for i, c in enumerate(items):
        if not isinstance(c, (Claim, TrajectoryClaim, Chain)):
            raise ClaimsFileError(f"claims file {shown}: item {i} of {what.split()[0]} is {_describe(c)}, not a claim; "
                                  f"valid: {VALID_ITEMS}")
        key = (c.id, c.variant)
        if key in seen:
            raise ClaimsFileError(f"claims file {shown}: claim '{c.id}' ({c.variant}) is defined twice (items {seen[key]} "
                                  f"and {i}); valid: one claim per id and variant")
        seen[key] = i
        c.source = c.source or display_path(path)
        out.append(c)
    if not out:
        raise ClaimsFileError(f"claims file {shown}: {what} {_a('empty ' + type(items).__name__)}; valid: {VALID_ITEMS}, "
                              f"at least one")
    return out


def _where(exc: BaseException, path: Path) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    lines = [f for f in tb if Path(f.filename).resolve() == path.resolve()]
    return f" (line {lines[-1].lineno})" if lines else ""


def select_claims(claims: Sequence, patterns: str | None) -> list:
    """Claims whose id (or 'id:variant') matches one of the comma-separated fnmatch patterns."""
    seen = {}
    for c in claims:
        key = (c.id, c.variant)
        if key in seen:
            raise ClaimError(f"claim '{c.id}' ({c.variant}) is defined twice ({seen[key]} and {c.source}); valid: "
                             f"one claim per id and variant over all claims files")
        seen[key] = c.source
    if patterns is None:
        return list(claims)
    pats = [p.strip() for p in patterns.split(",") if p.strip()]
    if not pats:
        raise ClaimError(f"--claims {patterns!r} holds no pattern; valid: comma-separated id patterns, e.g. "
                         f"'eq13,eq2*' or 'eq19:corrected'")
    picked = {(c.id, c.variant) for c in claims
              if any(fnmatch.fnmatchcase(c.id, p) or fnmatch.fnmatchcase(f"{c.id}:{c.variant}", p) for p in pats)}
    if not picked:
        ids = ", ".join(sorted({c.id for c in claims}))
        raise ClaimError(f"--claims {patterns!r} matches no claim; ids: {one_line(ids, 400)}")
    # a selected chain brings its links (and theirs): it is decided from them
    by_key = {(c.id, c.variant): c for c in claims}
    todo = [k for k in picked if isinstance(by_key[k], Chain)]
    while todo:
        for lk in by_key[todo.pop()].links:
            key = (lk.id, lk.variant)
            if key in by_key and key not in picked:
                picked.add(key)
                if isinstance(by_key[key], Chain):
                    todo.append(key)
    return [c for c in claims if (c.id, c.variant) in picked]


def project_root() -> Path:
    return Path(__file__).resolve().parents[2]  # sblf_tools/verify/loading.py -> project root


def display_path(path) -> str:
    """How outputs name a claims file: never an absolute path.

    A file of the default set (``derivations/``) is named relative to the project root (the same whatever the
    working directory, so that the committed report regenerates byte for byte); any other file relative to the
    working directory when it lies below it, else by its file name.
    """
    p = Path(path).resolve()
    try:
        return p.relative_to(default_claims_dir().parent).as_posix() if p.parent == default_claims_dir() else \
            p.relative_to(Path(os.getcwd()).resolve()).as_posix()
    except ValueError:
        return p.name


def find_claims_file(recorded: str) -> Path:
    """The file a display path names: below the working directory, else below the project root (recheck)."""
    for base in (Path(os.getcwd()), project_root()):
        candidate = base / recorded
        if candidate.is_file():
            return candidate
    return Path(recorded)
