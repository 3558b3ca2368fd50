"""Reference paths and time laws for TCP tracking (paper §4).

A :class:`Path` is a planar curve made of straight :class:`Line` segments and
circular :class:`Arc` segments, parametrised by its arc length ``s``.  A
:class:`QuinticTimeLaw` moves ``s`` from rest to rest, and a :class:`Reference`
combines both into the desired TCP trajectory ``y_ref(t)`` with its first and
second time derivatives, which the tracking controller (paper eqs. 27-29)
needs at every right-hand-side evaluation of the integrator.

Everything is evaluated in closed form (no interpolation, no finite
differences): ``Path.point(s)`` gives the exact position, unit tangent and
curvature vector; the scalar hot path uses :mod:`math` on floats and only
allocates the three 2-vectors it returns.

The built-in scenario S3 (robot.md) is :func:`s3_reference`.

Examples
--------
>>> import math
>>> path = Path((0.0, 0.0), [Line(0.06), Arc(0.04, math.pi / 2), Line(0.06)])
>>> [round(float(v), 12) for v in path.end]
[0.1, 0.1]
>>> ref = Reference(path, QuinticTimeLaw(0.5, 2.5, path.length))
>>> y, dy, ddy = ref(0.0)
>>> [float(v) for v in dy]
[0.0, 0.0]
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from numbers import Real
from typing import Any

import numpy as np

from closedchain.errors import KinematicsError, ScenarioError
from closedchain.model.kinematics import ArmLike, reach_margin

__all__ = [
    "Arc",
    "Line",
    "Path",
    "QuinticTimeLaw",
    "Reference",
    "s3_reference",
    "S3_SEGMENTS",
    "S3_T0",
    "S3_DURATION",
]


@dataclass(frozen=True)
class Line:
    """A straight segment.

    Parameters
    ----------
    length : float
        Length in m, positive.
    heading : float or None
        Direction of the segment in rad against ``e_x``.  ``None`` continues
        the end tangent of the previous segment (for the first segment: the
        path's initial ``heading``, by default ``+x``).  A heading that differs
        from the previous end tangent makes a corner.
    """

    length: float
    heading: float | None = None


@dataclass(frozen=True)
class Arc:
    """A circular arc, tangent-continuous with the previous segment.

    Parameters
    ----------
    radius : float
        Radius in m, positive.
    angle : float
        Turning angle in rad, non-zero; positive turns left
        (counter-clockwise), negative turns right.
    """

    radius: float
    angle: float


Segment = Line | Arc

# S3 "paper" (robot.md): defaults only, every one can be overridden.
S3_SEGMENTS: tuple[Segment, ...] = (Line(0.06), Arc(0.04, math.pi / 2), Line(0.06))
S3_T0 = 0.5
S3_DURATION = 2.5


def _is_number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def _finite(value: Any) -> bool:
    return _is_number(value) and math.isfinite(float(value))


class Path:
    """A planar path of lines and arcs, parametrised by arc length.

    Parameters
    ----------
    start : tuple of float
        Start point ``(x, y)`` in m.
    segments : sequence of Line or Arc
        At least one segment.
    heading : float, optional
        Initial heading in rad, used by the first segment if it is an
        :class:`Arc` or a :class:`Line` without a heading.

    Attributes
    ----------
    length : float
        Total arc length in m.
    end : numpy.ndarray
        End point, shape ``(2,)``.
    segments : tuple
        The segments, as given.
    segment_starts : tuple of float
        Arc length at the start of each segment (``segment_starts[0] == 0``).

    Raises
    ------
    ScenarioError
        For a bad start point or segment (naming the 1-based segment index).
    """

    def __init__(
        self, start: Sequence[float], segments: Sequence[Segment], *, heading: float = 0.0
    ) -> None:
        try:
            xy = np.asarray(start, dtype=float)
        except (TypeError, ValueError):
            xy = None
        if (
            xy is None
            or isinstance(start, str | bytes)
            or xy.shape != (2,)
            or not np.all(np.isfinite(xy))
        ):
            raise ScenarioError(f"path start must be two finite numbers (x, y), got {start!r}")
        if not _finite(heading):
            raise ScenarioError(f"path heading must be a finite number in rad, got {heading!r}")
        segments = tuple(segments)
        if not segments:
            raise ScenarioError("a path needs at least one segment")

        x, y, h = float(xy[0]), float(xy[1]), float(heading)
        s0 = 0.0
        starts: list[float] = []
        # per segment: (x0, y0, cos h0, sin h0, k, cx, cy, rs, h0); k = 0 for a line
        data: list[tuple[float, ...]] = []
        # per joint between segments i-1 and i: does tangent or curvature jump?
        kinks: list[bool] = []
        prev_k = 0.0
        for i, seg in enumerate(segments, start=1):
            if isinstance(seg, Line):
                if not _finite(seg.length) or seg.length <= 0:
                    raise ScenarioError(
                        f"path segment {i}: line length must be a positive number, "
                        f"got {seg.length!r}"
                    )
                if seg.heading is not None and not _finite(seg.heading):
                    raise ScenarioError(
                        f"path segment {i}: line heading must be a finite number or None, "
                        f"got {seg.heading!r}"
                    )
                length = float(seg.length)
                h0 = h if seg.heading is None else float(seg.heading)
                corner = math.remainder(h0 - h, 2.0 * math.pi) != 0.0
                c, sn = math.cos(h0), math.sin(h0)
                data.append((x, y, c, sn, 0.0, 0.0, 0.0, 0.0, h0))
                k = 0.0
                x, y, h = x + length * c, y + length * sn, h0
            elif isinstance(seg, Arc):
                if not _finite(seg.radius) or seg.radius <= 0:
                    raise ScenarioError(
                        f"path segment {i}: arc radius must be a positive number, "
                        f"got {seg.radius!r}"
                    )
                if not _finite(seg.angle) or seg.angle == 0:
                    raise ScenarioError(
                        f"path segment {i}: arc angle must be a non-zero finite number, "
                        f"got {seg.angle!r}"
                    )
                radius, angle = float(seg.radius), float(seg.angle)
                length = radius * abs(angle)
                rs = math.copysign(radius, angle)  # signed radius 1/k
                k = 1.0 / rs
                h0 = h
                corner = False
                c, sn = math.cos(h0), math.sin(h0)
                # centre: start point plus rs times the left normal (-sin h0, cos h0)
                cx, cy = x - rs * sn, y + rs * c
                data.append((x, y, c, sn, k, cx, cy, rs, h0))
                h = h0 + angle
                x, y = cx + rs * math.sin(h), cy - rs * math.cos(h)
            else:
                raise ScenarioError(
                    f"path segment {i}: expected a Line or an Arc, got {type(seg).__name__}"
                )
            if i > 1:
                kinks.append(corner or k != prev_k)
            prev_k = k
            starts.append(s0)
            s0 += length

        self.segments: tuple[Segment, ...] = segments
        self.start: np.ndarray = xy.copy()
        self.heading: float = float(heading)
        self.length: float = s0
        self.end: np.ndarray = np.array([x, y])
        self.end_heading: float = h
        self.segment_starts: tuple[float, ...] = tuple(starts)
        self._starts = starts
        self._data = data
        self._last = len(data) - 1
        # arc lengths of the joints where the tangent or the curvature jumps
        self._kink_s: tuple[float, ...] = tuple(
            starts[j] for j in range(1, len(starts)) if kinks[j - 1]
        )

    # -- construction from the scenario-file format ------------------------------------

    @classmethod
    def from_spec(
        cls,
        start: Sequence[float],
        specs: Sequence[Mapping[str, Any]],
        *,
        heading: float = 0.0,
        where: str = "",
    ) -> Path:
        """Build a path from the scenario-file format.

        Parameters
        ----------
        start : tuple of float
            Start point ``(x, y)`` in m.
        specs : sequence of dict
            One table per segment: ``{"line": L}`` or ``{"line": L, "heading_deg": h}``
            (``L`` in m, ``h`` in degrees), or ``{"arc": r, "angle_deg": a}``
            (``r`` in m, ``a`` in degrees, positive = turning left).
        heading : float, optional
            Initial heading in rad.
        where : str, optional
            Prefix for error messages, e.g. the scenario file's name.

        Returns
        -------
        Path

        Raises
        ------
        ScenarioError
            Naming the 1-based segment index and the key: unknown or missing
            keys, wrong types, non-positive length or radius, zero angle.

        Examples
        --------
        >>> p = Path.from_spec((0, 0), [{"line": 1.0}, {"arc": 1.0, "angle_deg": 90}])
        >>> round(p.length, 6)
        2.570796
        """
        prefix = f"{where}: " if where else ""
        if isinstance(specs, str | bytes | Mapping) or not isinstance(specs, Sequence):
            raise ScenarioError(f"{prefix}path must be a list of segment tables, got {specs!r}")
        if not specs:
            raise ScenarioError(f"{prefix}path must have at least one segment")
        segments: list[Segment] = []
        for i, spec in enumerate(specs, start=1):
            here = f"{prefix}path segment {i}"
            if not isinstance(spec, Mapping):
                raise ScenarioError(
                    f"{here}: expected a table like {{line = 0.06}} or "
                    f"{{arc = 0.04, angle_deg = 90}}, got {spec!r}"
                )
            kinds = [key for key in ("line", "arc") if key in spec]
            if len(kinds) != 1:
                raise ScenarioError(
                    f"{here}: needs exactly one of the keys 'line' or 'arc', got "
                    f"{sorted(map(str, spec))}"
                )
            kind = kinds[0]
            allowed = {"line": {"line", "heading_deg"}, "arc": {"arc", "angle_deg"}}[kind]
            for key in spec:
                if key not in allowed:
                    raise ScenarioError(
                        f"{here}: unknown key {key!r} for a {kind} "
                        f"(allowed: {', '.join(sorted(allowed))})"
                    )

            def number(key: str, value: Any, here: str = here) -> float:
                if not _finite(value):
                    raise ScenarioError(
                        f"{here}: key {key!r} must be a finite number, got {value!r}"
                    )
                return float(value)

            size = number(kind, spec[kind])
            if size <= 0:
                what = "length" if kind == "line" else "radius"
                raise ScenarioError(
                    f"{here}: key {kind!r} ({what} in m) must be positive, got {spec[kind]!r}"
                )
            if kind == "line":
                if "heading_deg" in spec:
                    h = number("heading_deg", spec["heading_deg"])
                    segments.append(Line(size, math.radians(h)))
                else:
                    segments.append(Line(size))
            else:
                if "angle_deg" not in spec:
                    raise ScenarioError(f"{here}: an arc needs the key 'angle_deg'")
                a = number("angle_deg", spec["angle_deg"])
                if a == 0:
                    raise ScenarioError(f"{here}: key 'angle_deg' must be non-zero, got 0")
                segments.append(Arc(size, math.radians(a)))
        try:
            return cls(start, segments, heading=heading)
        except ScenarioError as exc:
            raise ScenarioError(f"{prefix}{exc}") from None

    # -- evaluation ---------------------------------------------------------------------

    def _index(self, s: float) -> int:
        """0-based index of the segment that owns arc length ``s`` (clipped)."""
        i = bisect_right(self._starts, s) - 1
        return 0 if i < 0 else (self._last if i > self._last else i)

    def _eval(self, s: float) -> tuple[float, float, float, float, float, float]:
        """Position, tangent and curvature vector at ``s`` as six floats (hot path)."""
        if s <= 0.0:
            s = 0.0
        elif s >= self.length:
            s = self.length
        i = bisect_right(self._starts, s) - 1
        if i > self._last:
            i = self._last
        x0, y0, c, sn, k, cx, cy, rs, h0 = self._data[i]
        u = s - self._starts[i]
        if k == 0.0:
            return x0 + u * c, y0 + u * sn, c, sn, 0.0, 0.0
        h = h0 + k * u
        c, sn = math.cos(h), math.sin(h)
        return cx + rs * sn, cy - rs * c, c, sn, -k * sn, k * c

    def point(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position and its exact derivatives with respect to arc length.

        Parameters
        ----------
        s : float
            Arc length in m, clipped to ``[0, length]``.  At a joint the
            segment that starts there is used.

        Returns
        -------
        pos, dpos, ddpos : numpy.ndarray
            ``p(s)``, the unit tangent ``p'(s)`` and ``p''(s)`` (the curvature
            vector: zero on lines, of norm ``1/r`` pointing to the centre on
            arcs), each of shape ``(2,)``.
        """
        x, y, tx, ty, ax, ay = self._eval(float(s))
        return np.array((x, y)), np.array((tx, ty)), np.array((ax, ay))

    def points(self, s: np.ndarray) -> np.ndarray:
        """Positions at many arc lengths at once (vectorised), shape ``(n, 2)``."""
        s = np.clip(np.asarray(s, dtype=float).ravel(), 0.0, self.length)
        idx = np.clip(np.searchsorted(self._starts, s, side="right") - 1, 0, self._last)
        out = np.empty((s.size, 2))
        for i, (x0, y0, c, sn, k, cx, cy, rs, h0) in enumerate(self._data):
            mask = idx == i
            if not mask.any():
                continue
            u = s[mask] - self._starts[i]
            if k == 0.0:
                out[mask, 0] = x0 + u * c
                out[mask, 1] = y0 + u * sn
            else:
                h = h0 + k * u
                out[mask, 0] = cx + rs * np.sin(h)
                out[mask, 1] = cy - rs * np.cos(h)
        return out

    def sample(self, n: int) -> np.ndarray:
        """``n`` points equally spaced in arc length from start to end, shape ``(n, 2)``."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
            raise ValueError(f"sample needs an integer n >= 2, got {n!r}")
        return self.points(np.linspace(0.0, self.length, int(n)))

    def segment_of(self, s: float) -> int:
        """1-based index of the segment at arc length ``s`` (as :meth:`point` uses it)."""
        return self._index(min(max(float(s), 0.0), self.length)) + 1

    def __repr__(self) -> str:
        return (
            f"Path(start=({self.start[0]:.6g}, {self.start[1]:.6g}), "
            f"segments={list(self.segments)!r}, heading={self.heading!r})"
        )


class QuinticTimeLaw:
    """Rest-to-rest quintic time law for the arc length.

    ``s(t) = length * (10 tau^3 - 15 tau^4 + 6 tau^5)`` with
    ``tau = (t - t0) / duration``; before ``t0`` the arc length rests at 0,
    after ``t0 + duration`` at ``length``.  Velocity and acceleration vanish
    at both ends (robot.md, scenario S3).

    Parameters
    ----------
    t0 : float
        Start time in s.
    duration : float
        Duration ``T`` in s, positive.
    length : float
        Arc length travelled in m, non-negative.

    Attributes
    ----------
    breakpoints : tuple of float
        ``(t0, t0 + T)``, where the jerk jumps: a piecewise integrator should
        stop there.
    """

    def __init__(self, t0: float, duration: float, length: float) -> None:
        if not _finite(t0):
            raise ScenarioError(f"time law start t0 must be a finite number in s, got {t0!r}")
        if not _finite(duration) or duration <= 0:
            raise ScenarioError(
                f"time law duration must be a positive number in s, got {duration!r}"
            )
        if not _finite(length) or length < 0:
            raise ScenarioError(
                f"time law length must be a non-negative number in m, got {length!r}"
            )
        self.t0 = float(t0)
        self.duration = float(duration)
        self.length = float(length)
        self.t1 = self.t0 + self.duration
        self.breakpoints: tuple[float, float] = (self.t0, self.t1)
        self._v = self.length / self.duration
        self._a = self.length / (self.duration * self.duration)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """``(s, ds/dt, d2s/dt2)`` at time ``t`` (floats)."""
        tau = (float(t) - self.t0) / self.duration
        if tau <= 0.0:
            return 0.0, 0.0, 0.0
        if tau >= 1.0:
            return self.length, 0.0, 0.0
        w = 1.0 - tau
        tau2 = tau * tau
        s = self.length * tau2 * tau * (10.0 + tau * (6.0 * tau - 15.0))
        ds = self._v * 30.0 * tau2 * w * w
        dds = self._a * 60.0 * tau * w * (1.0 - 2.0 * tau)
        return s, ds, dds

    def shape(self, tau: float) -> float:
        """Normalised arc length ``10 tau^3 - 15 tau^4 + 6 tau^5`` for ``tau`` in [0, 1]."""
        return tau * tau * tau * (10.0 + tau * (6.0 * tau - 15.0))

    def time_at(self, s: float) -> float:
        """The time at which the arc length reaches ``s`` (``0 <= s <= length``)."""
        if self.length == 0.0 or s <= 0.0:
            return self.t0
        if s >= self.length:
            return self.t1
        target = s / self.length
        lo, hi = 0.0, 1.0  # the shape is strictly increasing on (0, 1): bisect
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            if self.shape(mid) < target:
                lo = mid
            else:
                hi = mid
        return self.t0 + self.duration * 0.5 * (lo + hi)

    def __repr__(self) -> str:
        return f"QuinticTimeLaw(t0={self.t0!r}, duration={self.duration!r}, length={self.length!r})"


def quintic_symbolic(t: Any, at: float, t0: float, duration: float) -> tuple[Any, Any, Any]:
    """``(sigma, sigma', sigma'')`` of the normalised quintic ``10 tau^3 - 15 tau^4 + 6 tau^5``
    (``tau = (t - t0) / duration``, resting at 0 before and 1 after) as CasADi expressions
    of ``t``, on the branch that holds at the time ``at``."""
    tau_at = (at - t0) / duration
    if tau_at <= 0.0:
        return 0.0 * t, 0.0 * t, 0.0 * t
    if tau_at >= 1.0:
        return 0.0 * t + 1.0, 0.0 * t, 0.0 * t
    tau = (t - t0) / duration
    w = 1.0 - tau
    return (tau**3 * (10.0 + tau * (6.0 * tau - 15.0)), 30.0 * tau * tau * w * w / duration,
            60.0 * tau * w * (1.0 - 2.0 * tau) / (duration * duration))


class Step:
    """A piecewise-constant reference value: ``before`` until ``t_step``, ``after`` from then
    on (right-continuous); for a relative-degree-0 output such as a prestress."""

    def __init__(self, t_step: float, after: float, before: float = 0.0) -> None:
        self.t_step, self.after, self.before = float(t_step), float(after), float(before)
        self.breakpoints = (self.t_step,)

    def __call__(self, t: float) -> float:
        return self.before if t < self.t_step else self.after

    def symbolic(self, t: Any, at: float) -> Any:
        """The value on the side of the step where ``at`` lies."""
        return 0.0 * t + self(at)


class Reference:
    """A path traversed with a time law: the desired TCP trajectory.

    ``y_ref(t) = p(s(t))``, ``dy_ref = p' s_dot``,
    ``ddy_ref = p'' s_dot^2 + p' s_ddot`` (chain rule).

    Parameters
    ----------
    path : Path
    law : QuinticTimeLaw
        Its ``length`` must not exceed ``path.length`` (a shorter one stops
        part-way along the path).

    Attributes
    ----------
    breakpoints : tuple of float
        Sorted times where the reference is not smooth: the time law's start
        and end, and the times at which ``s(t)`` passes a joint of the path
        where the tangent or the curvature jumps (there ``ddy_ref`` jumps).
    """

    def __init__(self, path: Path, law: QuinticTimeLaw) -> None:
        if law.length > path.length * (1.0 + 1e-12) + 1e-15:
            raise ScenarioError(
                f"time law length {law.length:.9g} m exceeds the path length {path.length:.9g} m"
            )
        self.path = path
        self.law = law
        times = set(law.breakpoints)
        for s_j in path._kink_s:
            if 0.0 < s_j < law.length:
                times.add(law.time_at(s_j))
        self.breakpoints: tuple[float, ...] = tuple(sorted(times))
        self._eval = path._eval

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(y_ref, dy_ref, ddy_ref)`` at time ``t``, each of shape ``(2,)``."""
        s, ds, dds = self.law(t)
        x, y, tx, ty, ax, ay = self._eval(s)
        ds2 = ds * ds
        return (
            np.array((x, y)),
            np.array((tx * ds, ty * ds)),
            np.array((ax * ds2 + tx * dds, ay * ds2 + ty * dds)),
        )

    def symbolic(self, t: Any, at: float) -> tuple[Any, Any, Any]:
        """``(y_ref, dy_ref, ddy_ref)`` as CasADi expressions of the symbol ``t``, on the
        path piece and time-law branch that hold at the time ``at`` (for the compiled
        integrator; the same formulas as :meth:`__call__`)."""
        from closedchain.simulation.compiled import N_PATH_THETA, _path_expr, path_theta

        theta = path_theta(self, at)
        assert theta.size == N_PATH_THETA
        return _path_expr(t, theta)

    def positions(self, times: np.ndarray) -> np.ndarray:
        """``y_ref`` at many times at once (vectorised), shape ``(n, 2)``."""
        law = self.law
        tau = np.clip((np.asarray(times, dtype=float).ravel() - law.t0) / law.duration, 0.0, 1.0)
        s = law.length * tau**3 * (10.0 + tau * (6.0 * tau - 15.0))
        return self.path.points(s)

    def check_workspace(
        self, arms: Sequence[ArmLike], *, n: int = 2001, margin: float = 0.0
    ) -> None:
        """Check that every arm can reach every sampled point of the path.

        Samples ``n`` points equally spaced in arc length plus every joint and
        requires ``reach_margin(arm, p) > margin`` for each arm.

        Parameters
        ----------
        arms : sequence of arm-like
            Objects with ``base``, ``lengths`` and ``elbow``.
        n : int, optional
            Number of equally spaced samples (at least 2).
        margin : float, optional
            Required distance in m to the workspace boundary.

        Raises
        ------
        KinematicsError
            At the first point along the path that some arm cannot reach,
            naming the arm (1-based), the arc length ``s``, the segment
            (1-based) and the point.  The error carries them as attributes
            ``arm``, ``s``, ``segment``, ``point`` and ``reach_margin``.
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
            raise ValueError(f"check_workspace needs an integer n >= 2, got {n!r}")
        path = self.path
        s = np.union1d(np.linspace(0.0, path.length, int(n)), path.segment_starts)
        pts = path.points(s)
        first: tuple[int, int, float] | None = None  # (sample index, arm index, margin)
        for a, arm in enumerate(arms):  # reach_margin at every sample at once
            l1, l2 = arm.lengths
            rho = np.hypot(pts[:, 0] - arm.base[0], pts[:, 1] - arm.base[1])
            margins = np.minimum(l1 + l2 - rho, rho - abs(l1 - l2))
            bad = np.flatnonzero(~(margins > margin))
            if bad.size and (first is None or bad[0] < first[0]):
                first = (int(bad[0]), a, float(margins[bad[0]]))
        if first is None:
            return
        j, a, _ = first
        m = reach_margin(arms[a], pts[j])
        arm = arms[a]
        sj = float(s[j])
        seg = path.segment_of(sj)
        kind = type(path.segments[seg - 1]).__name__.lower()
        x, y = float(pts[j, 0]), float(pts[j, 1])
        l1, l2 = arm.lengths
        err = KinematicsError(
            f"reference path leaves the workspace of arm {a + 1} (base "
            f"({arm.base[0]:.6g}, {arm.base[1]:.6g}), lengths ({l1:.6g}, {l2:.6g})): "
            f"at s = {sj:.6g} m along the path, in segment {seg} ({kind}), the point "
            f"({x:.6g}, {y:.6g}) has reach margin {m:.3g} m, which must exceed {margin:.3g} m"
        )
        err.arm = a + 1
        err.s = sj
        err.segment = seg
        err.point = np.array((x, y))
        err.reach_margin = m
        raise err

    def __repr__(self) -> str:
        return f"Reference({self.path!r}, {self.law!r})"


def s3_reference(
    start: Sequence[float],
    *,
    segments: Sequence[Segment] = S3_SEGMENTS,
    t0: float = S3_T0,
    duration: float = S3_DURATION,
) -> Reference:
    """The reference of scenario S3 ``paper`` (robot.md, paper §4).

    From ``start`` (the target start point ``P_s``): 0.06 m along ``+x``, a
    90° arc of radius 0.04 m turning left, 0.06 m along ``+y``; the arc length
    follows the quintic law from ``t0 = 0.5`` s over ``duration = 2.5`` s.

    Parameters
    ----------
    start : tuple of float
        ``P_s`` in m.
    segments, t0, duration : optional
        Override the defaults.

    Returns
    -------
    Reference
    """
    path = Path(start, segments)
    return Reference(path, QuinticTimeLaw(t0, duration, path.length))
