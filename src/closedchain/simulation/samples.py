"""The outputs at the samples, computed in bulk on first use.

After the integration only the states are known.  The drive at every sample
(inputs, or the reference vector ``w``), the constraint forces ``x2 = r11 +
f1 u`` (paper eq. 25), the tracked outputs, the health, the residuals ``c``
and the declared outputs come from the closed loop's compiled functions
evaluated over all samples in one compiled loop (``<name>_bulk``), each group the
first time it is asked for: a run whose user reads only the states (or only
the TCP, a declared output) pays for nothing else.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from functools import cached_property
from typing import Any

import numpy as np

from closedchain.simulation.closed_loop import ClosedLoop, state_function

#: samples per mapped call (bounds the temporary memory of one call)
BULK_CHUNK = 200_000


class Samples:
    """Lazily evaluated outputs of one run at its samples ``t`` (states ``x``)."""

    def __init__(self, cl: ClosedLoop, t: np.ndarray, x: np.ndarray, segment: np.ndarray,
                 thetas: dict[int, np.ndarray], compiled_drive: Any,
                 drive_at: Callable[[float], np.ndarray], segs: Any = None) -> None:
        self.cl = cl
        self.t = t
        self.x = x
        self.segment = segment
        self.thetas = thetas
        self.compiled_drive = compiled_drive
        self.drive_at = drive_at
        self.segs = None if segs is None else {sg.index: sg for sg in segs}

    @cached_property
    def drives(self) -> np.ndarray:
        """The drive (inputs or reference vector) at every sample, right-continuous."""
        n, size = self.t.size, self.cl.drive_size
        out = np.empty((n, size))
        done = np.zeros(n, bool)
        drive = self.compiled_drive
        if drive is not None and self.thetas:
            done = np.isin(self.segment, list(self.thetas))
            for k, theta in self.thetas.items():
                idx = np.flatnonzero(self.segment == k)
                if not idx.size:
                    continue
                fn = drive.function(self.segs[k])[0] if self.segs is not None else None
                thetas = np.repeat(np.asarray(theta, float)[:, None], idx.size, axis=1)
                out[idx] = drive.values(self.t[idx], thetas, fn)
        for j in np.flatnonzero(~done):
            out[j] = self.drive_at(float(self.t[j]))
        return out

    def _mapped(self, name: str, args: list[np.ndarray | None]) -> np.ndarray:
        """``name`` at every sample in compiled calls (``None``: the closed loop's bound
        values: parameters, gains)."""
        fun = self.cl.compiled[name]
        fixed = dict(self.cl.fixed) if not name.startswith("cc_state_") else {
            1: self.cl.feedback.system.p_value}
        n = self.t.size
        parts = []
        for a in range(0, n, BULK_CHUNK):
            b = min(a + BULK_CHUNK, n)
            parts.append(fun.many([None if v is None else v[a:b] for v in args], fixed))
        return parts[0] if len(parts) == 1 else np.vstack(parts)

    def _split(self, values: np.ndarray, layout: dict[str, int]) -> dict[str, np.ndarray]:
        pieces, pos = {}, 0
        for key, size in layout.items():
            pieces[key] = values[:, pos: pos + size]
            pos += size
        return pieces

    @cached_property
    def state(self) -> _StateOutputs:
        """``c`` and the declared outputs (functions of the state alone), each computed
        when first read."""
        return _StateOutputs(self)

    @cached_property
    def driven(self) -> dict[str, np.ndarray]:
        """Inputs, constraint forces, tracked outputs and health (they need the drive)."""
        cl = self.cl
        if not self.t.size:
            return {k: np.zeros((0, v)) for k, v in cl.drive_layout.items()}
        fixed = [None] * len(cl.fixed)
        values = self._mapped("cc_drive_out", [self.x, self.drives, *fixed])
        return self._split(values, dict(cl.drive_layout))

    @cached_property
    def references(self) -> np.ndarray | None:
        """``y_ref`` of every tracked output at every sample (from the reference vector)."""
        law = self.cl.tracking
        if law is None:
            return None
        starts = np.cumsum([0, *(rho + 1 for rho in law.relative_degrees)])[:-1]
        return self.drives[:, starts]

    @property
    def declared(self) -> Mapping[str, np.ndarray]:
        return _Declared(self.state, self.cl.declared)


class _StateOutputs(Mapping[str, np.ndarray]):
    """The state outputs of a run by name, each mapped over the samples on first read."""

    def __init__(self, samples: Samples) -> None:
        self._samples = samples
        self._layout = dict(samples.cl.state_layout)
        self._values: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._values:
            if key not in self._layout:
                raise KeyError(key)
            s = self._samples
            if not s.t.size:
                self._values[key] = np.zeros((0, self._layout[key]))
            else:
                self._values[key] = s._mapped(state_function(key), [s.x, None])
        return self._values[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._layout)

    def __len__(self) -> int:
        return len(self._layout)


class _Declared(Mapping[str, np.ndarray]):
    """The declared outputs (the state outputs but ``c``), lazily."""

    def __init__(self, state: _StateOutputs, names: tuple[str, ...]) -> None:
        self._state, self._names = state, names

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._names:
            raise KeyError(key)
        return self._state[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)
