"""The pieces of a run: breakpoints, segments and output samples.

A run is integrated piecewise between the times where an input or a reference
is not smooth (robot.md: "integrate piecewise across the times where an input
or the reference is not smooth instead of stepping through them").  Within a
segment ``[ta, tb]`` every time-dependent input is evaluated from inside the
segment: at ``t < tb`` as given (right-continuous), at ``t = tb`` by its left
limit (one unit in the last place before ``tb``), so a step at ``tb`` does not
leak into the step that ends there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segment:
    """``[ta, tb]`` and the sample times it produces (``t_keep``) and integrates to."""

    index: int
    ta: float
    tb: float
    t_keep: np.ndarray
    last: bool

    @property
    def t_eval(self) -> np.ndarray:
        """The output grid of the integrator: the kept samples and ``tb`` (the next start)."""
        if self.t_keep.size and self.t_keep[-1] == self.tb:
            return self.t_keep
        return np.r_[self.t_keep, self.tb]

    def inside(self, t: float) -> float:
        """The time at which piecewise inputs are evaluated for ``t`` in this segment."""
        return t if t < self.tb else math.nextafter(self.tb, -math.inf)

    @property
    def midpoint(self) -> float:
        return 0.5 * (self.ta + self.tb)


def sample_times(duration: float, dt: float) -> np.ndarray:
    """``0, dt, 2 dt, ...`` up to the duration, and the duration itself."""
    n = int(math.floor(duration / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    if t[-1] < duration - 1e-12:
        t = np.r_[t, duration]
    return t


def n_samples(duration: float, dt: float) -> int:
    return int(math.floor(duration / dt + 1e-9)) + 1


def segments(duration: float, dt: float, breakpoints: Iterable[float]) -> list[Segment]:
    """The segments between ``0``, the breakpoints inside ``(0, duration)`` and ``duration``.

    Equal arguments give the same (read-only) segments, made once per process.
    """
    key = (float(duration), float(dt), tuple(sorted({float(b) for b in breakpoints})))
    hit = _SEGMENTS.get(key)
    if hit is None:
        if len(_SEGMENTS) >= 64:
            _SEGMENTS.pop(next(iter(_SEGMENTS)))
        hit = _SEGMENTS[key] = _segments(*key)
        for seg in hit:
            seg.t_keep.setflags(write=False)
    return list(hit)


_SEGMENTS: dict[tuple[float, float, tuple[float, ...]], list[Segment]] = {}


def _segments(duration: float, dt: float, breakpoints: Iterable[float]) -> list[Segment]:
    cuts = sorted({0.0, float(duration)} | {float(b) for b in breakpoints
                                            if 0.0 < float(b) < duration})
    t_samples = sample_times(duration, dt)
    out = []
    for i in range(len(cuts) - 1):
        ta, tb = cuts[i], cuts[i + 1]
        last = i == len(cuts) - 2
        mask = (t_samples >= ta - 1e-12) & ((t_samples < tb - 1e-12) | last)
        out.append(Segment(i, ta, tb, np.clip(t_samples[mask], ta, tb), last))
    return out
