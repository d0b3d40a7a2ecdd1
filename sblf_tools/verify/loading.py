"""Claims files: loading, default set (derivations/), selection by id pattern."""

from __future__ import annotations

import fnmatch
import importlib.util
import traceback
import zlib
from pathlib import Path
from typing import Sequence

from .claims import Claim, TrajectoryClaim, _safe
from .context import Context
from .domains import ClaimError, ClaimsFileError

__all__ = ["load_claims_file", "default_claims_dir", "default_claim_files", "select_claims"]


def default_claims_dir() -> Path:
    """``derivations/`` next to the package (editable installs)."""
    import sblf_tools

    return Path(sblf_tools.__file__).resolve().parent.parent / "derivations"


def default_claim_files() -> list[Path]:
    d = default_claims_dir()
    if not d.is_dir():
        raise ClaimsFileError(f"default claims directory not found: {d} (install with `pip install -e .`)")
    order = ["step1.py", "step2.py", "adaptive.py", "bounds.py", "theorem.py"]
    files = [d / f for f in order if (d / f).exists()]
    files += sorted(p for p in d.glob("*.py") if p.name not in order and not p.name.startswith("_"))
    return files


def load_claims_file(path, ctx: Context) -> list:
    """Import ``path`` as a module and collect its claims (``claims(ctx)`` or ``CLAIMS``)."""
    path = Path(path)
    if not path.is_file():
        raise ClaimsFileError(f"claims file not found: {path}")
    name = f"sblf_claims_{_safe(path.stem)}_{zlib.crc32(str(path.resolve()).encode())}"
    spec = importlib.util.spec_from_file_location(name, str(path))
    if spec is None or spec.loader is None:
        raise ClaimsFileError(f"claims file {path}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    try:
        source = path.read_text()
        compile(source, str(path), "exec")
    except SyntaxError as exc:
        raise ClaimsFileError(f"claims file {path}: syntax error at line {exc.lineno}: {exc.msg}") from None
    try:
        spec.loader.exec_module(module)
    except ClaimError as exc:
        raise ClaimsFileError(f"claims file {path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001
        raise ClaimsFileError(f"claims file {path}: import failed: {type(exc).__name__}: {exc}{_where(exc, path)}") from None
    if hasattr(module, "claims") and callable(module.claims):
        try:
            items = module.claims(ctx)
        except ClaimError as exc:
            raise ClaimsFileError(f"claims file {path}: {exc}") from None
        except Exception as exc:  # noqa: BLE001
            raise ClaimsFileError(
                f"claims file {path}: claims(ctx) failed: {type(exc).__name__}: {exc}{_where(exc, path)}"
            ) from None
    elif hasattr(module, "CLAIMS"):
        items = module.CLAIMS
    else:
        raise ClaimsFileError(f"claims file {path}: defines neither claims(ctx) nor CLAIMS")
    out = []
    for i, c in enumerate(list(items or [])):
        if not isinstance(c, (Claim, TrajectoryClaim)):
            raise ClaimsFileError(f"claims file {path}: item {i} is a {type(c).__name__}, not a verify.Claim")
        c.source = c.source or display_path(path)
        out.append(c)
    if not out:
        raise ClaimsFileError(f"claims file {path}: no claims")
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
            raise ClaimError(f"claim '{c.id}' ({c.variant}) is defined twice ({seen[key]} and {c.source})")
        seen[key] = c.source
    if not patterns:
        return list(claims)
    pats = [p.strip() for p in patterns.split(",") if p.strip()]
    out = [c for c in claims if any(fnmatch.fnmatchcase(c.id, p) or fnmatch.fnmatchcase(f"{c.id}:{c.variant}", p) for p in pats)]
    if not out:
        ids = ", ".join(sorted({c.id for c in claims}))
        raise ClaimError(f"--claims {patterns!r} matches no claim; ids: {ids}")
    return out


def display_path(path) -> str:
    """``path`` relative to the project root when it lies inside it (committed outputs hold no absolute
    paths), else as given."""
    root = Path(__file__).resolve().parents[2]  # sblf_tools/verify/loading.py -> project root
    try:
        return Path(path).resolve().relative_to(root).as_posix()
    except ValueError:
        return str(path)
