"""Closed loops built once per process: an in-memory cache in front of the disk cache.

A run's closed loop (the algorithm at the start, the feedback, the tracking law,
the compiled library loaded) depends on the model's structure and values, the
poles, the controller and whether the Jacobian is needed -- not on the run's
duration, tolerances or reference values.  Repeated ``simulate`` calls with
equal arguments reuse it; the first call of a process builds it (reading the
disk cache as before).  At most :data:`LIMIT` closed loops are kept (least
recently used first out).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

#: closed loops kept per process
LIMIT = 16

_LOOPS: OrderedDict[Hashable, Any] = OrderedDict()


def cached_closed_loop(key: Hashable, build: Callable[[], Any]) -> tuple[Any, bool]:
    """``(closed_loop, reused)``: the one built before under ``key``, or ``build()``.

    A key that names objects by ``id`` must have them kept alive by the closed loop
    itself (its mechanism, its tracking specification), so that an id is not reused.
    """
    hit = _LOOPS.get(key)
    if hit is not None:
        _LOOPS.move_to_end(key)
        return hit, True
    cl = build()
    _LOOPS[key] = cl
    while len(_LOOPS) > LIMIT:
        _LOOPS.popitem(last=False)
    return cl, False


def clear() -> None:
    """Forget every closed loop built in this process (the disk cache stays)."""
    _LOOPS.clear()
