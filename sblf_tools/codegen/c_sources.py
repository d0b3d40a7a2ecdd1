"""The hand-written C (rollout, its header part, the standalone program, the Makefile), kept as real C files
(``*.in`` beside this module, ``string.Template`` placeholders ``$name``) and loaded here."""

from __future__ import annotations

from pathlib import Path
from string import Template

__all__ = []


_HERE = Path(__file__).resolve().parent


def _read(name: str) -> str:
    return (_HERE / name).read_text()


ROLLOUT_H = Template(_read("rollout.h.in"))  # the prototypes and constants appended to the generated header
ROLLOUT_C = Template(_read("rollout.c.in"))  # sblf_rollout, sblf_eval_monitor: the fixed-step loop in C
SIM_C = Template(_read("sim.c.in"))  # the standalone closed-loop program sblf_sim
MAKEFILE = _read("Makefile.in")  # str.format placeholders {cc}, {cflags}, ...


def insert_before_extern_c_end(text: str, block: str) -> str:
    """Insert ``block`` before the file's closing ``#ifdef __cplusplus } #endif`` (or append)."""
    marker = "#ifdef __cplusplus\n} /* extern \"C\" */\n#endif"
    pos = text.rfind(marker)
    if pos < 0:
        return text + block
    return text[:pos] + block + "\n" + text[pos:]
