"""Hash-keyed build cache for generated C libraries: location, keys, locking, atomic publish, info, clear.

Layout under the cache root (``$SBLF_CACHE_DIR``, else ``$XDG_CACHE_HOME/sblf_tools``, else
``~/.cache/sblf_tools``)::

    lib-<key24>/                        a finished build: complete or absent (published by one os.rename)
        manifest.json                   "hash" = the full content key, "files" = name -> sha256
    tmp-<key24>-<pid>-<rand>@<host>/    a build in progress, or the remains of a killed one: never loaded
    locks/<key24>.lock                  fcntl lock serialising the builders of one key

The key is a SHA-256 over everything that changes the built files (the generated C text itself,
compiler identity and flags, CasADi version; see :func:`content_key`), so an entry is never stale:
a different input is a different directory. A lookup re-hashes the files the manifest lists, so a
damaged entry is rebuilt rather than loaded.

A temporary directory names its builder (pid and host), so that every later build can remove the
remains of dead builders of any key (:meth:`BuildCache.remove_stale_tmp`): a directory is stale when
its builder ran on this host, is no longer alive (or is a zombie), and nobody holds its key's lock.
A live builder's directory, or one from another host (whose pids we cannot check), is never touched.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import secrets
import shutil
import socket
from pathlib import Path
from typing import Callable, Iterable, Iterator

from ..util.errors import CacheError
from ..util.outdir import probe_write

try:  # POSIX; elsewhere concurrent builders fall back on rename-race tolerance alone
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "CACHE_ENV",
    "parse_tmp_name",
    "pid_alive",
    "cache_root",
    "content_key",
    "BuildCache",
    "CacheError",
    "file_sha256",
]

CACHE_ENV = "SBLF_CACHE_DIR"
MANIFEST = "manifest.json"
_KEY_CHARS = 24  # directory names carry 96 bits of the key; the manifest holds and is checked on all 256


def cache_root() -> Path:
    """The cache directory: ``$SBLF_CACHE_DIR``, else ``$XDG_CACHE_HOME/sblf_tools``, else ``~/.cache/sblf_tools``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    return _default_root()


def _default_root() -> Path:
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "sblf_tools"


def _host() -> str:
    """This host's name as it may appear in a directory name (after the ``@`` of a temporary build)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", socket.gethostname())[:64] or "localhost"


# tmp-<key24>-<pid>-<rand>[@<host>]: directories of old versions carry no host (they were written here)
_TMP_RE = re.compile(r"^tmp-(?P<key>[^-]+)-(?P<pid>\d+)-(?P<tag>[^@]*)(?:@(?P<host>.+))?$")


def parse_tmp_name(name: str) -> tuple[str, int, str | None] | None:
    """``(key24, pid, host)`` of a temporary build directory's name (host None: an old name), else None."""
    m = _TMP_RE.match(name)
    if m is None:
        return None
    return m["key"], int(m["pid"]), m["host"]


def content_key(parts: Iterable[tuple[str, str | bytes]]) -> str:
    """SHA-256 (hex) over named parts; each part is length-prefixed so no two part lists collide."""
    h = hashlib.sha256()
    for name, value in parts:
        data = value.encode() if isinstance(value, str) else bytes(value)
        label = name.encode()
        h.update(len(label).to_bytes(8, "little") + label + len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def pid_alive(pid: int) -> bool:
    """True if process ``pid`` runs on this host. A zombie (killed, not yet reaped by its parent) is dead:
    it answers kill(pid, 0) but will never finish its build."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        pass
    try:
        with open(f"/proc/{pid}/stat") as fh:  # "pid (comm) S ...": the state follows the last ")"
            return fh.read().rpartition(")")[2].split()[0] != "Z"
    except (OSError, IndexError):  # no /proc (not Linux) or gone meanwhile
        return True


def _dir_size(path: Path) -> int:
    total = 0
    for p in path.rglob("*"):
        with contextlib.suppress(OSError):
            if p.is_file():
                total += p.stat().st_size
    return total


class BuildCache:
    """One cache root. Entries are directories named by the content key; see the module docstring.

    Parameters
    ----------
    root : path, optional
        Cache directory; default :func:`cache_root` (read when the object is created).
    """

    def __init__(self, root: str | os.PathLike | None = None):
        self.root = Path(root).expanduser() if root is not None else cache_root()
        if root is not None:
            self.source = "given"
        else:
            self.source = f"${CACHE_ENV}" if os.environ.get(CACHE_ENV) else "default"
        self._checked = False

    def describe(self) -> str:
        """The root and where it came from, for messages: ``/path ($SBLF_CACHE_DIR)``."""
        return f"{self.root} ({self.source})"

    def _valid(self) -> str:
        return (f"valid: a directory you can write to (set {CACHE_ENV} to one, or unset it for the default "
                f"{_default_root()})")

    def check(self, write: bool = True) -> Path:
        """Refuse a root that cannot serve as the cache, with a one-line :class:`CacheError`.

        A root that is a file or lies below a file is refused always; with ``write=True`` (building,
        clearing) the directory is also created and a file written in it. A missing root is fine for
        reading (an empty cache).
        """
        root = self.root
        if root.exists() and not root.is_dir():
            raise CacheError(f"the build cache {self.describe()} is a file, not a directory; {self._valid()}")
        for parent in root.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise CacheError(f"the build cache {self.describe()} lies below {parent}, which is a file; "
                                     f"{self._valid()}")
                break
        if not write:
            if root.is_dir() and not os.access(root, os.R_OK | os.X_OK):
                raise CacheError(f"the build cache {self.describe()} is not readable; {self._valid()}")
            return root
        if self._checked:
            return root
        try:
            (root / "locks").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"the build cache {self.describe()} cannot be created ({exc.strerror or exc}); "
                             f"{self._valid()}") from None
        try:
            probe_write(root)
        except OSError as exc:
            raise CacheError(f"the build cache {self.describe()} is not writable ({exc.strerror or exc}); "
                             f"{self._valid()}") from None
        self._checked = True
        return root

    # --- paths ---------------------------------------------------------------------------------
    def entry_path(self, key: str) -> Path:
        return self.root / f"lib-{key[:_KEY_CHARS]}"

    def _lock_path(self, key24: str) -> Path:
        return self.root / "locks" / f"{key24}.lock"

    def _ensure_root(self) -> None:
        self.check(write=True)
        (self.root / "locks").mkdir(exist_ok=True)  # `cache clear` by another process may have removed it

    @contextlib.contextmanager
    def _lock(self, key24: str, blocking: bool = True) -> Iterator[bool]:
        """Exclusive lock for one key (yields False if ``blocking=False`` and someone else holds it)."""
        if fcntl is None:  # pragma: no cover
            yield True
            return
        self._ensure_root()
        with open(self._lock_path(key24), "a+") as fh:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
            except BlockingIOError:
                yield False
                return
            try:
                yield True
            finally:
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)

    # --- lookup and build ----------------------------------------------------------------------
    def lookup(self, key: str) -> dict | None:
        """The manifest of the finished entry for ``key`` if it is present and intact, else None.

        Intact: ``manifest.json`` parses, names this full key, and every file it lists exists with
        the recorded SHA-256. Anything else (a damaged or foreign directory) counts as absent.
        """
        path = self.entry_path(key)
        try:
            with open(path / MANIFEST) as fh:
                manifest = json.load(fh)
        except (OSError, ValueError):
            return None
        if not isinstance(manifest, dict) or manifest.get("hash") != key:
            return None
        files = manifest.get("files", {})
        if not isinstance(files, dict) or not files:
            return None
        for name, info in files.items():
            try:
                if file_sha256(path / name) != info.get("sha256"):
                    return None
            except (OSError, AttributeError):
                return None
        return manifest

    def get_or_build(self, key: str, build: Callable[[Path], dict]) -> tuple[Path, dict, bool]:
        """Return ``(entry_dir, manifest, built)`` for ``key``, building it with ``build`` if needed.

        ``build(tmp_dir)`` writes the files into ``tmp_dir`` and returns the manifest (a dict whose
        ``files`` maps file names to ``{"sha256": ...}``); this method adds ``hash`` and publishes
        the directory atomically. Builders of one key are serialised by a file lock, so concurrent
        processes build once and the others load the result; if the lock is unavailable, a lost
        rename race is detected and the winner's entry used.
        """
        manifest = self.lookup(key)
        if manifest is not None:
            return self.entry_path(key), manifest, False
        self._ensure_root()
        key24 = key[:_KEY_CHARS]
        with self._lock(key24):
            manifest = self.lookup(key)  # another process may have finished while we waited
            if manifest is not None:
                return self.entry_path(key), manifest, False
            self.remove_stale_tmp(holding=key24)
            final = self.entry_path(key)
            if final.exists():  # damaged entry (lookup failed): move aside, never load, rebuild
                self._discard(final)
            tmp = self.root / f"tmp-{key24}-{os.getpid()}-{secrets.token_hex(4)}@{_host()}"
            tmp.mkdir()
            try:
                manifest = dict(build(tmp))
                manifest["hash"] = key
                with open(tmp / MANIFEST, "w") as fh:
                    json.dump(manifest, fh, indent=2)
                    fh.write("\n")
                try:
                    os.rename(tmp, final)
                except OSError:
                    # lost a race with a builder that held no lock (no fcntl, or a lock file removed
                    # by `cache clear` meanwhile): use the winner's entry if it is intact
                    winner = self.lookup(key)
                    if winner is None:
                        raise CacheError(f"could not publish the build {tmp} as {final}") from None
                    shutil.rmtree(tmp, ignore_errors=True)
                    return final, winner, False
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        return final, manifest, True

    def _builder_alive(self, name: str) -> bool:
        """Whether the builder a temporary directory names may still be writing it (True when unsure)."""
        parsed = parse_tmp_name(name)
        if parsed is None:
            return True  # not ours to judge
        _, pid, host = parsed
        if host is not None and host != _host():
            return True  # another host's pid cannot be checked from here
        return pid_alive(pid)

    def remove_stale_tmp(self, holding: str | None = None) -> list[str]:
        """Remove the temporary build directories of dead builders, of every key; return their names.

        ``holding`` is the key (24 characters) whose lock the caller holds: its directories left by this
        process itself (an earlier failed attempt) are stale too. Another key's directory is removed only
        if its lock is free as well, so a live builder's directory survives even if its pid looked dead
        (a pid namespace we cannot see into).
        """
        removed = []
        for p in sorted(self.root.glob("tmp-*")):
            parsed = parse_tmp_name(p.name)
            if parsed is None or not p.is_dir():
                continue
            key24, pid, _ = parsed
            if key24 == holding:
                if pid != os.getpid() and self._builder_alive(p.name):
                    continue
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p.name)
                continue
            if pid == os.getpid() or self._builder_alive(p.name):
                continue  # another thread of ours, or a live builder
            with self._lock(key24, blocking=False) as got:
                if got:
                    shutil.rmtree(p, ignore_errors=True)
                    removed.append(p.name)
        return removed

    def _discard(self, path: Path) -> None:
        trash = self.root / f"tmp-{path.name[4:]}-0-trash{secrets.token_hex(4)}"
        try:
            os.rename(path, trash)
        except OSError:
            trash = path
        shutil.rmtree(trash, ignore_errors=True)

    # --- info and clear ------------------------------------------------------------------------
    def entries(self) -> list[dict]:
        """Every directory in the cache: finished entries (with their manifest) and temporary builds.

        Raises :class:`CacheError` if the root is a file or cannot be read (a missing root is empty).
        """
        self.check(write=False)
        if not self.root.is_dir():
            return []
        out = []
        for p in sorted(self.root.iterdir()):
            if not p.is_dir() or p.name == "locks":
                continue
            row = {"path": str(p), "name": p.name, "bytes": _dir_size(p), "mtime": p.stat().st_mtime}
            if p.name.startswith("lib-"):
                try:
                    with open(p / MANIFEST) as fh:
                        manifest = json.load(fh)
                except (OSError, ValueError):
                    manifest = None
                row["kind"] = "entry"
                row["manifest"] = manifest
            elif parse_tmp_name(p.name) is not None:
                _, pid, host = parse_tmp_name(p.name)
                row["kind"] = "building" if self._builder_alive(p.name) else "incomplete"
                row["pid"] = pid
                row["host"] = host
            else:
                row["kind"] = "unknown"
            out.append(row)
        return out

    def clear(self) -> dict:
        """Remove every entry and temporary build not currently locked by a running builder.

        Returns ``{"removed": n, "bytes": b, "skipped": [names in use]}``; raises :class:`CacheError`
        if the root is a file or not writable.
        """
        removed, freed, skipped = 0, 0, []
        rows = self.entries()
        if self.root.is_dir():
            self.check(write=True)
        for row in rows:
            p = Path(row["path"])
            key24 = p.name.split("-")[1] if "-" in p.name else p.name
            if row["kind"] == "building":
                skipped.append(p.name)
                continue
            with self._lock(key24, blocking=False) as got:
                if not got:
                    skipped.append(p.name)
                    continue
                if p.name.startswith("lib-"):
                    self._discard(p)  # rename first: a concurrent lookup sees it whole or not at all
                else:
                    shutil.rmtree(p, ignore_errors=True)
                removed += 1
                freed += row["bytes"]
        locks = self.root / "locks"
        if locks.is_dir():
            for lock in locks.glob("*.lock"):
                with self._lock(lock.stem, blocking=False) as got:
                    if got:
                        with contextlib.suppress(OSError):
                            lock.unlink()
        return {"removed": removed, "bytes": freed, "skipped": skipped, "root": str(self.root)}


