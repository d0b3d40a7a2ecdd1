"""Atomic writers: every file sblf_tools writes goes through a temporary file beside it (``.NAME.PID.tmp``) and
one rename, so that a reader (or a run killed half-way) sees the old file or the new one, whole."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from typing import IO, Iterator

import numpy as np

from .jsonio import dumps_strict

__all__ = ["temp_name", "atomic_open", "write_text_atomic", "write_bytes_atomic", "write_json_atomic",
           "save_npz_atomic", "copy_atomic"]


def temp_name(path: str | os.PathLike) -> Path:
    """The temporary file beside ``path`` that this process writes before the rename."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def _published(path: str | os.PathLike) -> Iterator[Path]:
    """The temporary file to write; renamed to ``path`` when the block ends without an exception, removed if
    it raises."""
    tmp = temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """``open(path, mode)`` that publishes the file by rename when the block ends without an exception (the
    temporary file is removed if it raises)."""
    with _published(path) as tmp, open(tmp, mode, **kwargs) as fh:
        yield fh


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path``."""
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_json_atomic(path: str | os.PathLike, payload: dict) -> None:
    """Write strict JSON (no NaN/Infinity: :func:`~sblf_tools.util.jsonio.dumps_strict`) to ``path``."""
    write_text_atomic(path, dumps_strict(payload))


def save_npz_atomic(path: str | os.PathLike, arrays: dict) -> None:
    """``np.savez_compressed`` (numpy stamps its zip members with a fixed date, so the same arrays give the same
    bytes)."""
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def copy_atomic(data: bytes | Path, dst: str | os.PathLike) -> None:
    """Copy the file ``data`` (keeping its mode: an executable stays one) or write the bytes ``data`` to ``dst``."""
    if isinstance(data, Path):
        with _published(dst) as tmp:
            shutil.copy2(data, tmp)
    else:
        write_bytes_atomic(dst, data)
