"""On-disk cache of derived models and compiled functions.

The cache lives in ``$CLOSEDCHAIN_CACHE`` or, by default,
``~/.cache/closedchain``; deleting it is always safe.  Entries are written
atomically (temporary file, then :func:`os.replace`), so a crash never leaves a
half-written entry behind.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import closedchain

_CACHE_FORMAT = "2"


def cache_dir() -> Path | None:
    """The cache folder (created on demand), or None where it cannot be used.

    ``CLOSEDCHAIN_CACHE`` overrides the default ``~/.cache/closedchain``.  A
    folder that cannot be created or written (a read-only home, a path that is
    a file) disables the cache for this process instead of failing: everything
    is then derived and compiled afresh, in a temporary folder.
    """
    global _unusable
    if _unusable:
        return None
    root = os.environ.get("CLOSEDCHAIN_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "closedchain"
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(f"cannot write {path}")
    except OSError:
        _unusable = True
        return None
    return path


_unusable = False


def env_flag(name: str) -> bool:
    """An environment variable read as a boolean: unset, empty, ``0``, ``false``, ``no``
    and ``off`` (any case) are False; anything else is True."""
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no", "off")


def cache_enabled() -> bool:
    """False when ``CLOSEDCHAIN_NO_CACHE`` is true (a cold build every time)."""
    return not env_flag("CLOSEDCHAIN_NO_CACHE")


_process_dir: Path | None = None


def work_dir() -> Path:
    """Where compiled code goes: the cache if usable, else one temporary folder for this
    process (removed at exit)."""
    global _process_dir
    root = cache_dir() if cache_enabled() else None
    if root is not None:
        return root
    if _process_dir is None or not _process_dir.is_dir():
        import atexit
        import shutil

        _process_dir = Path(tempfile.mkdtemp(prefix="closedchain-"))
        atexit.register(shutil.rmtree, _process_dir, True)
    return _process_dir


def remove_stale_builds(root: Path, age_s: float = 3600.0) -> None:
    """Remove the temporary build folders of killed builds (``tmp*``, older than
    ``age_s``) from the cache folder ``root``."""
    import shutil
    import time

    now = time.time()
    try:
        for entry in root.glob("tmp*"):
            if entry.is_dir() and now - entry.stat().st_mtime > age_s:
                shutil.rmtree(entry, ignore_errors=True)
    except OSError:
        pass


def out_folder(value: str | os.PathLike[str]) -> Path:
    """``--out``: a folder name, not empty and not an existing file (else one
    :class:`~closedchain.errors.ScenarioError` naming it)."""
    from closedchain.errors import ScenarioError

    if not str(value).strip():
        raise ScenarioError("--out '': give the name of a folder for the results")
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {out}: exists and is not a folder")
    return out


#: the largest input file (parameter or scenario file) read: 1 MiB
MAX_INPUT_BYTES = 1 << 20


def read_input(path: str | os.PathLike, what: str) -> bytes:
    """The bytes of a user's input file, at most :data:`MAX_INPUT_BYTES`.

    Raises OSError for a missing or unreadable file and ValueError (naming the file and
    ``what`` it should be) for one that is not a regular file or is too big: reading
    ``/dev/zero`` or a huge file must end with a message, not a full memory.
    """
    p = Path(path)
    if p.exists() and not p.is_file() and not p.is_dir():
        raise ValueError(f"{p}: not a regular file (a {what} is a small text file)")
    with open(p, "rb") as fh:
        data = fh.read(MAX_INPUT_BYTES + 1)
    if len(data) > MAX_INPUT_BYTES:
        raise ValueError(f"{p}: more than {MAX_INPUT_BYTES // 1024} KiB, too big for a "
                         f"{what}")
    return data


def note(message: str) -> None:
    """One line to stderr about something closedchain did for the user (a rebuilt cache
    entry, a fallback)."""
    import sys

    print(f"closedchain: note: {message}", file=sys.stderr)


def source_fingerprint(*modules: str) -> str:
    """A hash of the package version and of the named modules' source files.

    The modules are located, not imported (so a warm start does not pay for
    importing sympy just to compute the cache key).
    """
    import importlib.util

    h = hashlib.sha256(f"{closedchain.__version__}/{_CACHE_FORMAT}".encode())
    for name in modules:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.origin:
            h.update(Path(spec.origin).read_bytes())
    return h.hexdigest()[:20]


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` atomically (same-folder temp file + rename).

    An OSError names ``path`` (not the hidden temporary file).
    """
    path = Path(path)
    try:
        _write_atomic(path, data)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None


def _write_atomic(path: Path, data: bytes | str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    tmp = write_temp(path, lambda fh: fh.write(raw))
    try:
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_temp(path: Path, write: Callable[[Any], Any], *, binary: bool = True,
               sync: bool = False) -> Path:
    """``write(file)`` into a new hidden temporary file beside ``path`` and return its
    name (to be moved over ``path``); removed again where writing fails.

    The name is fresh and opened with ``O_EXCL`` and mode 0o666, so the umask applies as
    for a plain ``open()`` (nothing reads or changes the process's umask).  ``sync``:
    flushed to the disk before it is returned.
    """
    path = Path(path)
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")) as fh:
            write(fh)
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


_HEADER = "closedchain-cache sha256="


def cached_text(name: str, key: str, build: Callable[[], str]) -> tuple[str, bool]:
    """Return ``(text, hit)`` for the cache entry ``name-key``, building it on a miss.

    An entry carries the SHA-256 of its text in its first line; one that is truncated,
    emptied, not text or from another format is built again (with a note), never fatal.
    """
    root = cache_dir() if cache_enabled() else None
    if root is None:
        return build(), False
    path = root / f"{name}-{key}.txt"
    if path.exists():
        text = _read_entry(path)
        if text is not None:
            return text, True
        note(f"the cache entry {path} is damaged; it is built again")
    text = build()
    store_text(name, key, text)
    return text, False


def _read_entry(path: Path) -> str | None:
    """The text of a cache entry whose checksum holds, else None."""
    try:
        raw = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    head, sep, text = raw.partition("\n")
    if not sep or not head.startswith(_HEADER):
        return None
    if hashlib.sha256(text.encode()).hexdigest() != head[len(_HEADER):].strip():
        return None
    return text


def store_text(name: str, key: str, text: str) -> None:
    """Write a cache entry (checksum first line); a cache that cannot be written is not an
    error."""
    root = cache_dir() if cache_enabled() else None
    if root is None:
        return
    digest = hashlib.sha256(text.encode()).hexdigest()
    try:
        write_atomic(root / f"{name}-{key}.txt", f"{_HEADER}{digest}\n{text}")
    except OSError:
        pass
