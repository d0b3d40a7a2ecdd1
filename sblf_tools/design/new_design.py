"""A commented starting declaration that runs as written (what ``sblf new-design NAME`` writes)."""

from __future__ import annotations

import re
from pathlib import Path

from ..util.atomic import write_text_atomic
from ..util.errors import UsageError

__all__ = ["write_new_design", "TEMPLATE"]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,63}$")
TEMPLATE = Path(__file__).with_name("templates") / "design.py.in"


def write_new_design(name: str, out_dir="designs", force: bool = False) -> Path:
    """Write DIR/NAME.py from the template; an existing file is refused unless ``force``."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise UsageError(f"NAME = {name!r} is not valid; valid: a letter, then up to 63 letters, digits, '-' or '_'")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file; valid: a directory (created if missing)")
    path = out / f"{name}.py"
    if path.exists() and not force:
        raise UsageError(f"{path} exists; valid: another NAME, another --out, or --force to replace it")
    text = TEMPLATE.read_text(encoding="utf-8").replace("@NAME@", name).replace("@FILE@", path.as_posix())
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, text)
    return path


