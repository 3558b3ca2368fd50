"""Tests of closedchain.simulation.reference against analytic and independent values."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from closedchain.errors import KinematicsError, ScenarioError
from closedchain.simulation.reference import (
    Arc,
    Line,
    Path,
    QuinticTimeLaw,
    Reference,
    s3_reference,
)

# S3 (robot.md): P_s = home + (-0.06, -0.05), home = centroid of the bases
HOME = np.array([0.3, 0.3 * math.sqrt(3.0) / 3.0])
P_S = HOME + np.array([-0.06, -0.05])
S3_LENGTH = 0.12 + 0.04 * math.pi / 2.0


@dataclass(frozen=True)
class Arm:
    base: tuple[float, float]
    lengths: tuple[float, float]
    elbow: int = 1


DEFAULT_ARMS = [
    Arm((0.0, 0.0), (0.25, 0.35)),
    Arm((0.6, 0.0), (0.25, 0.35)),
    Arm((0.3, 0.3 * math.sqrt(3.0)), (0.25, 0.35)),
]


def cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


@pytest.fixture
def s3_path() -> Path:
    return s3_reference(tuple(P_S)).path


def interior_s(path: Path, n: int = 7, pad: float = 1e-4) -> list[float]:
    """Arc lengths strictly inside each segment, away from the joints."""
    ends = [*path.segment_starts, path.length]
    out = []
    for a, b in zip(ends[:-1], ends[1:], strict=True):
        out.extend(np.linspace(a + pad, b - pad, n).tolist())
    return out


# -- path geometry -------------------------------------------------------------------------


def test_s3_end_point_and_length(s3_path: Path) -> None:
    expected_end = P_S + np.array([0.06 + 0.04, 0.04 + 0.06])
    np.testing.assert_allclose(s3_path.end, expected_end, rtol=0, atol=1e-15)
    np.testing.assert_allclose(s3_path.point(s3_path.length)[0], expected_end, atol=1e-15)
    np.testing.assert_allclose(s3_path.point(0.0)[0], P_S, atol=1e-16)
    assert s3_path.length == pytest.approx(S3_LENGTH, rel=1e-15)
    assert s3_path.segment_starts == pytest.approx((0.0, 0.06, 0.06 + 0.02 * math.pi))
    # end tangent +y, end curvature zero
    _, d, dd = s3_path.point(s3_path.length)
    np.testing.assert_allclose(d, [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(dd, [0.0, 0.0], atol=0)


def test_s3_points_analytic(s3_path: Path) -> None:
    centre = P_S + np.array([0.06, 0.04])
    for s in np.linspace(0.0, 0.06, 11):  # first line along +x
        np.testing.assert_allclose(s3_path.point(s)[0], P_S + [s, 0.0], atol=1e-15)
    for phi in np.linspace(0.0, math.pi / 2, 13):  # arc: angle phi from the start of the arc
        p = s3_path.point(0.06 + 0.04 * phi)[0]
        np.testing.assert_allclose(
            p, centre + 0.04 * np.array([math.sin(phi), -math.cos(phi)]), atol=1e-15
        )
    for u in np.linspace(0.0, 0.06, 11):  # last line along +y
        p = s3_path.point(0.06 + 0.02 * math.pi + u)[0]
        np.testing.assert_allclose(p, P_S + [0.10, 0.04 + u], atol=1e-15)


def test_point_is_clipped(s3_path: Path) -> None:
    for s, where in ((-1.0, 0.0), (-1e-9, 0.0), (1.0, s3_path.length)):
        for got, exp in zip(s3_path.point(s), s3_path.point(where), strict=True):
            np.testing.assert_array_equal(got, exp)


def test_continuity_at_joints(s3_path: Path) -> None:
    eps = 1e-12
    for s_j in s3_path.segment_starts[1:]:
        left = s3_path.point(s_j - eps)
        right = s3_path.point(s_j)
        np.testing.assert_allclose(left[0], right[0], atol=1e-11)  # position
        np.testing.assert_allclose(left[1], right[1], atol=1e-9)  # tangent


def test_unit_speed_and_curvature(s3_path: Path) -> None:
    r = 0.04
    arc_lo, arc_hi = 0.06, 0.06 + r * math.pi / 2
    for s in np.linspace(0.0, s3_path.length, 1001):
        _, d, dd = s3_path.point(s)
        assert np.hypot(*d) == pytest.approx(1.0, abs=1e-15)
        assert abs(float(d @ dd)) < 1e-12  # p'' normal to p'
        kappa = cross(d, dd)  # signed curvature (|p'| = 1)
        if arc_lo < s < arc_hi:
            assert kappa == pytest.approx(1.0 / r, rel=1e-14)
        elif s < arc_lo or s > arc_hi:
            assert kappa == 0.0
            np.testing.assert_array_equal(dd, [0.0, 0.0])


def test_derivatives_vs_finite_differences() -> None:
    path = Path(
        (0.1, -0.2),
        [Line(0.05), Arc(0.03, 2.0), Line(0.04), Arc(0.05, -1.2), Line(0.02, heading=0.3)],
        heading=0.4,
    )
    h = 1e-6
    for s in interior_s(path):
        p, d, dd = path.point(s)
        pp, dp_, ddp = path.point(s + h)
        pm, dm, ddm = path.point(s - h)
        np.testing.assert_allclose(d, (pp - pm) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(dd, (dp_ - dm) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(dd, (pp - 2 * p + pm) / h**2, atol=2e-4)


def test_right_turn_and_headings() -> None:
    r = 0.5
    path = Path((1.0, 2.0), [Arc(r, -math.pi / 2)])
    np.testing.assert_allclose(path.end, [1.0 + r, 2.0 - r], atol=1e-15)
    _, d, dd = path.point(path.length / 2)
    assert cross(d, dd) == pytest.approx(-1.0 / r)
    np.testing.assert_allclose(path.point(path.length)[1], [0.0, -1.0], atol=1e-15)
    # initial heading +y, then a line continuing it, then a corner to -x
    path = Path((0.0, 0.0), [Line(1.0), Line(2.0, heading=math.pi)], heading=math.pi / 2)
    np.testing.assert_allclose(path.end, [-2.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(path.point(0.5)[1], [0.0, 1.0], atol=1e-16)
    np.testing.assert_allclose(path.point(1.0)[1], [-1.0, 0.0], atol=1e-15)  # next segment
    # a full circle returns to its start
    circle = Path((0.3, 0.4), [Arc(0.2, 2 * math.pi)])
    np.testing.assert_allclose(circle.end, [0.3, 0.4], atol=1e-15)
    assert circle.length == pytest.approx(0.4 * math.pi)


def test_sample(s3_path: Path) -> None:
    pts = s3_path.sample(51)
    assert pts.shape == (51, 2)
    for s, p in zip(np.linspace(0.0, s3_path.length, 51), pts, strict=True):
        np.testing.assert_allclose(p, s3_path.point(s)[0], atol=1e-15)
    # equal spacing in arc length: chords never exceed the arc length step
    step = s3_path.length / 50
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert np.all(chords <= step * (1 + 1e-12))
    assert np.all(chords >= step * math.sin(step / 0.08) / (step / 0.08) * (1 - 1e-12))
    with pytest.raises(ValueError):
        s3_path.sample(1)


# -- quintic time law ----------------------------------------------------------------------


def test_quintic_law_analytic() -> None:
    t0, T, L = 0.5, 2.5, 0.3
    law = QuinticTimeLaw(t0, T, L)
    assert law.breakpoints == (0.5, 3.0)
    assert law(t0) == (0.0, 0.0, 0.0)
    s, ds, dds = law(t0 + T)
    assert s == pytest.approx(L, rel=1e-15) and ds == 0.0 and dds == 0.0
    s, ds, dds = law(t0 + T / 2)
    assert s == pytest.approx(L / 2, rel=1e-15)
    assert ds == pytest.approx(15.0 / 8.0 * L / T, rel=1e-15)
    assert dds == pytest.approx(0.0, abs=1e-15)
    # velocity and acceleration vanish when approaching both ends
    for t in (t0 + 1e-9, t0 + T - 1e-9):
        _, ds, dds = law(t)
        assert abs(ds) < 1e-15 and abs(dds) < 1e-7
    # rest outside
    assert law(-10.0) == (0.0, 0.0, 0.0)
    assert law(t0 - 1e-12) == (0.0, 0.0, 0.0)
    assert law(100.0) == (L, 0.0, 0.0)
    # peak acceleration 10/sqrt(3) L/T^2 at tau = 1/2 - sqrt(3)/6
    tau = 0.5 - math.sqrt(3) / 6
    assert law(t0 + tau * T)[2] == pytest.approx(10 / math.sqrt(3) * L / T**2, rel=1e-13)


def test_quintic_law_derivatives_vs_finite_differences() -> None:
    law = QuinticTimeLaw(0.2, 1.3, 0.7)
    h = 1e-6
    for t in np.linspace(0.2 + 1e-3, 1.5 - 1e-3, 25):
        s, ds, dds = law(t)
        sp, dsp, _ = law(t + h)
        sm, dsm, _ = law(t - h)
        assert ds == pytest.approx((sp - sm) / (2 * h), abs=1e-9)
        assert dds == pytest.approx((dsp - dsm) / (2 * h), abs=1e-8)


def test_quintic_law_time_at() -> None:
    law = QuinticTimeLaw(0.5, 2.5, 2.0)
    for s in (0.0, 0.1, 1.0, 1.7, 2.0):
        assert law(law.time_at(s))[0] == pytest.approx(s, abs=1e-14)
    assert law.time_at(1.0) == pytest.approx(0.5 + 1.25, abs=1e-14)


@pytest.mark.parametrize(
    "args", [(0.0, 0.0, 1.0), (0.0, -1.0, 1.0), (0.0, 1.0, -0.1), (math.nan, 1.0, 1.0)]
)
def test_quintic_law_rejects(args: tuple[float, float, float]) -> None:
    with pytest.raises(ScenarioError):
        QuinticTimeLaw(*args)


# -- reference -----------------------------------------------------------------------------


def test_reference_rest_before_and_after() -> None:
    ref = s3_reference(tuple(P_S))
    for t in (0.0, 0.25, 0.5):
        y, dy, ddy = ref(t)
        np.testing.assert_allclose(y, P_S, atol=1e-16)
        np.testing.assert_array_equal(dy, [0.0, 0.0])
        np.testing.assert_array_equal(ddy, [0.0, 0.0])
    for t in (3.0, 3.5, 4.0):
        y, dy, ddy = ref(t)
        np.testing.assert_allclose(y, P_S + [0.1, 0.1], atol=1e-15)
        np.testing.assert_array_equal(dy, [0.0, 0.0])
        np.testing.assert_array_equal(ddy, [0.0, 0.0])
    # midway in time: arc length L/2 lies on the arc, the speed is 15/8 L/T
    y, dy, _ = ref(1.75)
    centre = P_S + np.array([0.06, 0.04])
    assert np.linalg.norm(y - centre) == pytest.approx(0.04, rel=1e-13)
    assert np.linalg.norm(dy) == pytest.approx(15 / 8 * S3_LENGTH / 2.5, rel=1e-14)


def test_reference_derivatives_vs_finite_differences() -> None:
    ref = s3_reference(tuple(P_S))
    bps = ref.breakpoints
    h, h2 = 1e-5, 1e-4
    for t in np.linspace(0.0, 4.0, 161):
        if min(abs(t - b) for b in bps) < 1e-3:
            continue
        y, dy, ddy = ref(t)
        yp, dyp, _ = ref(t + h)
        ym, dym, _ = ref(t - h)
        np.testing.assert_allclose(dy, (yp - ym) / (2 * h), atol=1e-9)
        np.testing.assert_allclose(ddy, (dyp - dym) / (2 * h), atol=1e-9)
        y2p, y2m = ref(t + h2)[0], ref(t - h2)[0]
        np.testing.assert_allclose(ddy, (y2p - 2 * y + y2m) / h2**2, atol=1e-6)


def test_reference_breakpoints() -> None:
    ref = s3_reference(tuple(P_S))
    law = ref.law
    assert law.breakpoints == (0.5, 3.0)
    bps = ref.breakpoints
    assert len(bps) == 4 and bps[0] == 0.5 and bps[-1] == 3.0
    assert list(bps) == sorted(bps)
    # the inner ones are where s(t) passes the joints line/arc and arc/line
    assert law(bps[1])[0] == pytest.approx(0.06, abs=1e-14)
    assert law(bps[2])[0] == pytest.approx(0.06 + 0.02 * math.pi, abs=1e-14)
    # the curvature (hence ddy) jumps there: compare both sides
    for tb in bps[1:3]:
        jump = np.linalg.norm(ref(tb + 1e-9)[2] - ref(tb - 1e-9)[2])
        assert jump > 1e-3
    # a straight path has no joints where the reference is not smooth
    straight = Path((0.0, 0.0), [Line(0.1), Line(0.2)])
    ref2 = Reference(straight, QuinticTimeLaw(1.0, 2.0, straight.length))
    assert ref2.breakpoints == (1.0, 3.0)


def test_reference_positions_vectorised() -> None:
    ref = s3_reference(tuple(P_S))
    ts = np.linspace(-0.5, 4.5, 301)
    got = ref.positions(ts)
    for t, p in zip(ts, got, strict=True):
        np.testing.assert_allclose(p, ref(t)[0], atol=1e-15)


def test_reference_rejects_law_longer_than_path() -> None:
    path = Path((0.0, 0.0), [Line(0.1)])
    with pytest.raises(ScenarioError, match="exceeds the path length"):
        Reference(path, QuinticTimeLaw(0.0, 1.0, 0.2))


# -- workspace check -----------------------------------------------------------------------


def test_check_workspace_passes_for_s3_and_default_robot() -> None:
    s3_reference(tuple(P_S)).check_workspace(DEFAULT_ARMS)
    s3_reference(tuple(P_S)).check_workspace(DEFAULT_ARMS, margin=0.05)


# A small arm at the origin reaches the annulus 0.05 < rho < 0.15.
SMALL = Arm((0.0, 0.0), (0.10, 0.05))
BIG = Arm((0.05, 0.0), (0.5, 0.5))


def _small_arm_path(last: float) -> Path:
    # from (0.1, 0): 0.02 along +x, quarter circle r = 0.02 to (0.14, 0.02), then +y
    return Path((0.1, 0.0), [Line(0.02), Arc(0.02, math.pi / 2), Line(last)])


def test_check_workspace_raises_on_last_segment() -> None:
    path = _small_arm_path(0.05)
    ref = Reference(path, QuinticTimeLaw(0.0, 1.0, path.length))
    n = 2001
    with pytest.raises(KinematicsError) as info:
        ref.check_workspace([BIG, SMALL], n=n)
    err = info.value
    assert err.arm == 2 and err.segment == 3
    # the boundary rho = 0.15 is crossed at x = 0.14, y = sqrt(0.15^2 - 0.14^2)
    y_exit = math.sqrt(0.15**2 - 0.14**2)
    s_exit = 0.02 + 0.01 * math.pi + (y_exit - 0.02)
    assert s_exit <= err.s <= s_exit + path.length / (n - 1) + 1e-15
    np.testing.assert_allclose(err.point, path.point(err.s)[0], atol=1e-15)
    msg = str(err)
    assert "arm 2" in msg and "segment 3" in msg and f"s = {err.s:.6g}" in msg
    assert f"({err.point[0]:.6g}, {err.point[1]:.6g})" in msg


def test_check_workspace_passes_inside_and_honours_margin() -> None:
    path = _small_arm_path(0.02)  # ends at (0.14, 0.04): rho = 0.1456 < 0.15
    ref = Reference(path, QuinticTimeLaw(0.0, 1.0, path.length))
    ref.check_workspace([SMALL, BIG])
    # the closest approach to the outer circle is at the end: margin 0.15 - 0.1456
    end_margin = 0.15 - math.hypot(0.14, 0.04)
    ref.check_workspace([SMALL], margin=end_margin * 0.99)
    with pytest.raises(KinematicsError) as info:
        ref.check_workspace([SMALL], margin=end_margin * 1.01)
    assert info.value.arm == 1 and info.value.segment == 3


def test_check_workspace_raises_on_arc_inner_boundary() -> None:
    # from (0.1, 0) heading +y: 0.01 up, then a left half circle of radius 0.05 around
    # (0.05, 0.01) that passes (0, 0.01), inside the small arm's inner circle rho = 0.05
    path = Path((0.1, 0.0), [Line(0.01), Arc(0.05, math.pi)], heading=math.pi / 2)
    ref = Reference(path, QuinticTimeLaw(0.0, 1.0, path.length))
    with pytest.raises(KinematicsError) as info:
        ref.check_workspace([SMALL])
    assert info.value.segment == 2 and info.value.arm == 1
    assert math.hypot(*info.value.point) <= 0.05


# -- scenario-file format ------------------------------------------------------------------


def test_from_spec_matches_constructor() -> None:
    spec = [
        {"line": 0.06},
        {"arc": 0.04, "angle_deg": 90},
        {"line": 0.06},
        {"line": 0.01, "heading_deg": 180},
        {"arc": 0.02, "angle_deg": -45.0},
    ]
    got = Path.from_spec(tuple(P_S), spec)
    exp = Path(
        tuple(P_S),
        [
            Line(0.06),
            Arc(0.04, math.pi / 2),
            Line(0.06),
            Line(0.01, math.pi),
            Arc(0.02, -math.pi / 4),
        ],
    )
    assert got.length == pytest.approx(exp.length, rel=1e-15)
    for s in np.linspace(0.0, exp.length, 97):
        for a, b in zip(got.point(s), exp.point(s), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-15)
    np.testing.assert_allclose(
        Path.from_spec(tuple(P_S), spec[:3]).end, P_S + [0.1, 0.1], atol=1e-15
    )


@pytest.mark.parametrize(
    ("specs", "fragments"),
    [
        ([{"line": 0.1}, {"lne": 0.1}], ["segment 2", "'line' or 'arc'"]),
        ([{"line": 0.1, "angle_deg": 5}], ["segment 1", "'angle_deg'"]),
        ([{"arc": 0.1, "angle_deg": 90, "radius": 1}], ["segment 1", "'radius'"]),
        ([{"line": 0.1, "arc": 0.1}], ["segment 1", "'line' or 'arc'"]),
        ([{"line": 0.0}], ["segment 1", "'line'", "positive"]),
        ([{"line": 0.1}, {"line": -0.1}], ["segment 2", "'line'", "positive"]),
        ([{"arc": -0.04, "angle_deg": 90}], ["segment 1", "'arc'", "positive"]),
        ([{"line": 1}, {"line": 1}, {"arc": 0.04, "angle_deg": 0}], ["segment 3", "'angle_deg'"]),
        ([{"arc": 0.04}], ["segment 1", "'angle_deg'"]),
        ([{"line": "0.06"}], ["segment 1", "'line'", "number"]),
        ([{"line": True}], ["segment 1", "'line'", "number"]),
        ([{"line": math.inf}], ["segment 1", "'line'", "number"]),
        ([{"arc": 0.04, "angle_deg": "90"}], ["segment 1", "'angle_deg'", "number"]),
        ([{"line": 0.1, "heading_deg": None}], ["segment 1", "'heading_deg'", "number"]),
        ([{"line": 0.1}, 0.06], ["segment 2", "table"]),
        ([], ["at least one segment"]),
        ({"line": 0.06}, ["list"]),
    ],
)
def test_from_spec_errors(specs: object, fragments: list[str]) -> None:
    with pytest.raises(ScenarioError) as info:
        Path.from_spec((0.0, 0.0), specs, where="scen.toml")  # type: ignore[arg-type]
    msg = str(info.value)
    assert msg.startswith("scen.toml: ")
    for fragment in fragments:
        assert fragment in msg


@pytest.mark.parametrize(
    ("start", "segments", "fragment"),
    [
        ((0.0,), [Line(1.0)], "start"),
        ((0.0, math.nan), [Line(1.0)], "start"),
        ("ab", [Line(1.0)], "start"),
        ((0.0, 0.0), [], "at least one segment"),
        ((0.0, 0.0), [Line(1.0), Line(-1.0)], "segment 2"),
        ((0.0, 0.0), [Arc(1.0, 0.0)], "segment 1"),
        ((0.0, 0.0), [Arc(0.0, 1.0)], "segment 1"),
        ((0.0, 0.0), [Line(1.0, math.inf)], "segment 1"),
        ((0.0, 0.0), [(1.0, 2.0)], "segment 1"),
    ],
)
def test_path_rejects(start: object, segments: list, fragment: str) -> None:
    with pytest.raises(ScenarioError, match=fragment):
        Path(start, segments)  # type: ignore[arg-type]
