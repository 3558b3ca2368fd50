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


def cache_dir() -> Path:
    """The cache folder (created on demand); ``CLOSEDCHAIN_CACHE`` overrides it."""
    root = os.environ.get("CLOSEDCHAIN_CACHE")
    path = Path(root) if root else Path.home() / ".cache" / "closedchain"
    path.mkdir(parents=True, exist_ok=True)
    return path


def cache_enabled() -> bool:
    """False when ``CLOSEDCHAIN_NO_CACHE`` is set (a cold build every time)."""
    return not os.environ.get("CLOSEDCHAIN_NO_CACHE")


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
    if not cache_enabled():
        return build(), False
    path = cache_dir() / f"{name}-{key}.txt"
    if path.exists():
        try:
            return path.read_text(), True
        except OSError:
            pass
    text = build()
    try:
        write_atomic(path, text)
    except OSError:
        pass  # a read-only cache is not an error: we just rebuild next time
    return text, False
