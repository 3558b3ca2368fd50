"""On-disk cache of derived models and compiled functions.

The cache lives in ``$CLOSEDCHAIN_CACHE`` or, by default,
``~/.cache/closedchain``; deleting it is always safe.  Entries are written
atomically (temporary file, then :func:`os.replace`), so a crash never leaves a
half-written entry behind.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import closedchain

_CACHE_FORMAT = "1"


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


def cache_enabled() -> bool:
    """False when ``CLOSEDCHAIN_NO_CACHE`` is set (a cold build every time)."""
    return not os.environ.get("CLOSEDCHAIN_NO_CACHE")


def work_dir() -> Path:
    """Where compiled code goes: the cache if usable, else a temporary folder."""
    root = cache_dir() if cache_enabled() else None
    return root if root is not None else Path(tempfile.mkdtemp(prefix="closedchain-"))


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
    """Write ``data`` to ``path`` atomically (same-folder temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def cached_text(name: str, key: str, build: Callable[[], str]) -> tuple[str, bool]:
    """Return ``(text, hit)`` for the cache entry ``name-key``, building it on a miss."""
    root = cache_dir() if cache_enabled() else None
    if root is None:
        return build(), False
    path = root / f"{name}-{key}.txt"
    if path.exists():
        try:
            return path.read_text(), True
        except OSError:
            pass
    text = build()
    store_text(name, key, text)
    return text, False


def store_text(name: str, key: str, text: str) -> None:
    """Write a cache entry; a cache that cannot be written is not an error."""
    root = cache_dir() if cache_enabled() else None
    if root is None:
        return
    try:
        write_atomic(root / f"{name}-{key}.txt", text)
    except OSError:
        pass
